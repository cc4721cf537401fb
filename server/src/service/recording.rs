//! Recorded episodes: what `envopt serve --record DIR` writes, one file per finished episode
//! (replayed by [`crate::replay`]).
//!
//! A recording file is the 8 bytes [`FILE_MAGIC`], then frames of the wire format
//! (`protocol/README.md`), each after its length (u32, little-endian). Every frame has the body
//! `recording`: the scenario, its whole config as TOML, the seed, the mode and the namespace,
//! with the world, the episode and the chunk's first step in the header. Its arrays are the
//! actions the world applied in that chunk of steps, defaults included (`actions` f32 [steps,
//! rows, width]), and the state hash after each (`state_hash` u64 [steps]). The actions are
//! the f32 values as they arrived, so the replay applies exactly what the daemon applied.
//!
//! Streamed, so that neither the daemon's memory nor one frame bounds a recording's length:
//! a world hands over a chunk every [`CHUNK_BYTES`] of actions, and the [`Writer`] appends it to
//! `<name>.partial`, which is renamed to `<name>` only once the episode has ended and the file
//! is synced. A recording that cannot be completed (a write fails, the disk is full, it would go
//! beyond `--record-max-bytes`, its world is reset or closed mid-episode) is removed: the folder
//! holds complete recordings only. Files of one frame without the magic (before streaming) are
//! still read. Python: `envopt.protocol.read_recording(path)`.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use envopt_protocol::{decode, encode, Array, Body, DType, Frame, MAX_FRAME_BYTES};

use super::world_entry::{Recording, WorldEntry};

/// File name extension of recordings.
pub const EXTENSION: &str = "eorec";
/// What a streamed recording file starts with.
pub const FILE_MAGIC: [u8; 8] = *b"EOREC\x02\r\n";
/// Bytes of actions a world gathers before it hands a chunk to the writer (1 MiB: a step of
/// 10 obstacles takes 80 bytes, one of 10 000 obstacles 80 KB).
pub const CHUNK_BYTES: usize = 1 << 20;
/// Suffix of a recording being written.
pub const PARTIAL: &str = "partial";

/// What a world hands over for its recording.
#[derive(Clone, Debug, PartialEq)]
pub enum Piece {
    /// A chunk of steps; `last` when the episode ended with it.
    Chunk { frame: Box<Frame>, last: bool },
    /// The episode will not end (its world was reset or closed): drop what was written.
    Abort,
}

/// One chunk of `e`'s episode `episode`, as a frame (its header's step: the chunk's first).
pub fn frame(namespace: &str, e: &WorldEntry, episode: u64, r: &Recording) -> Frame {
    let (rows, width) = (e.spec.action.rows, e.spec.action.width);
    let steps = r.hashes.len() as u32;
    let config = toml::to_string(&e.config).expect("configs serialise");
    let hashes: Vec<u8> = r.hashes.iter().flat_map(|h| h.to_le_bytes()).collect();
    let body = Body::Recording {
        scenario: e.kind.name().into(),
        config,
        seed: r.seed,
        mode: e.mode,
        namespace: namespace.into(),
    };
    Frame::new(&e.id, episode, r.first_step, body)
        .with(Array::f32("actions", &[steps, rows, width], &r.actions))
        .with(Array { name: "state_hash".into(), dtype: DType::U64, shape: vec![steps], data: hashes })
}

/// The file name of an episode's recording in the `--record` folder:
/// `<namespace>.<world>.<episode, 6 digits>.eorec`.
pub fn file_name(namespace: &str, world: &str, episode: u64) -> PathBuf {
    PathBuf::from(format!("{namespace}.{world}.{episode:06}.{EXTENSION}"))
}

/// A whole recording file of `frames` (tests and tools).
pub fn container(frames: &[Frame]) -> Vec<u8> {
    let mut out = FILE_MAGIC.to_vec();
    for f in frames {
        let bytes = encode(f);
        out.extend_from_slice(&(bytes.len() as u32).to_le_bytes());
        out.extend_from_slice(&bytes);
    }
    out
}

/// Reads a recording's frames one at a time (a streamed file of any length, or a single frame
/// as written before streaming). Errors are what makes the file unreadable.
pub struct Frames<R> {
    reader: R,
    /// The one frame of an old file, until it is taken.
    single: Option<Vec<u8>>,
    streamed: bool,
}

impl<R: Read> Frames<R> {
    pub fn new(mut reader: R) -> Result<Self, String> {
        let mut magic = [0u8; 8];
        let got = read_up_to(&mut reader, &mut magic).map_err(|e| format!("reading: {e}"))?;
        if got == 8 && magic == FILE_MAGIC {
            return Ok(Self { reader, single: None, streamed: true });
        }
        // An old single-frame file: all of it is the frame (at most the frame limit).
        let mut bytes = magic[..got].to_vec();
        reader
            .by_ref()
            .take(MAX_FRAME_BYTES as u64 + 1 - got as u64)
            .read_to_end(&mut bytes)
            .map_err(|e| format!("reading: {e}"))?;
        Ok(Self { reader, single: Some(bytes), streamed: false })
    }
}

impl<R: Read> Iterator for Frames<R> {
    type Item = Result<Frame, String>;

    fn next(&mut self) -> Option<Self::Item> {
        if !self.streamed {
            return self.single.take().map(|b| decode(&b).map_err(|e| format!("not a recording: {e}")));
        }
        let mut len = [0u8; 4];
        match read_up_to(&mut self.reader, &mut len) {
            Ok(0) => return None,
            Ok(4) => {}
            Ok(n) => return Some(Err(format!("a chunk's length is cut short ({n} of 4 bytes)"))),
            Err(e) => return Some(Err(format!("reading: {e}"))),
        }
        let len = u32::from_le_bytes(len) as usize;
        if len > MAX_FRAME_BYTES {
            self.streamed = false; // stop after this
            return Some(Err(format!("a chunk of {len} bytes, beyond the frame limit {MAX_FRAME_BYTES}")));
        }
        let mut bytes = vec![0u8; len];
        match read_up_to(&mut self.reader, &mut bytes) {
            Ok(n) if n == len => Some(decode(&bytes).map_err(|e| format!("a chunk: {e}"))),
            Ok(n) => Some(Err(format!("a chunk is cut short ({n} of {len} bytes)"))),
            Err(e) => Some(Err(format!("reading: {e}"))),
        }
    }
}

/// Reads until `buf` is full or the input ends; the bytes read.
fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// What became of a piece the [`Writer`] was given.
#[derive(Debug, PartialEq)]
pub enum Outcome {
    /// Appended to its partial file (or ignored: the recording was dropped before).
    Pending,
    /// The recording is complete, at this path.
    Recorded(PathBuf),
    /// The recording was dropped and its partial file removed, for this reason.
    Dropped(String),
    /// An abort of a recording in progress (its partial file removed).
    Aborted,
}

/// Writes the pieces of every recording in progress into one folder, keeping the folder's
/// recordings within `max_bytes` (those this writer wrote: the oldest are removed first).
pub struct Writer {
    dir: PathBuf,
    max_bytes: Option<u64>,
    /// Recordings in progress: their bytes so far.
    open: BTreeMap<PathBuf, u64>,
    open_bytes: u64,
    /// Recordings dropped mid-episode: their later pieces are ignored.
    dropped: BTreeSet<PathBuf>,
    /// Complete recordings this writer wrote, oldest first, with their sizes.
    done: VecDeque<(PathBuf, u64)>,
    done_bytes: u64,
    /// Complete recordings removed to stay within `max_bytes`.
    pub rotated: u64,
}

impl Writer {
    pub fn new(dir: PathBuf, max_bytes: Option<u64>) -> Self {
        Self {
            dir,
            max_bytes,
            open: BTreeMap::new(),
            open_bytes: 0,
            dropped: BTreeSet::new(),
            done: VecDeque::new(),
            done_bytes: 0,
            rotated: 0,
        }
    }

    fn partial(&self, name: &Path) -> PathBuf {
        let mut p = self.dir.join(name).into_os_string();
        p.push(".");
        p.push(PARTIAL);
        PathBuf::from(p)
    }

    /// Bytes of the recordings in the folder that this writer wrote, complete or not.
    pub fn bytes(&self) -> u64 {
        self.done_bytes + self.open_bytes
    }

    /// Takes one piece of the recording `name`.
    pub fn piece(&mut self, name: &Path, piece: Piece) -> Outcome {
        match piece {
            Piece::Abort => {
                self.dropped.remove(name);
                if self.forget(name) {
                    Outcome::Aborted
                } else {
                    Outcome::Pending
                }
            }
            Piece::Chunk { frame, last } => {
                if self.dropped.contains(name) {
                    if last {
                        self.dropped.remove(name);
                    }
                    return Outcome::Pending;
                }
                match self.append(name, &encode(&frame), last) {
                    Ok(Some(path)) => Outcome::Recorded(path),
                    Ok(None) => Outcome::Pending,
                    Err(why) => {
                        self.forget(name);
                        if !last {
                            self.dropped.insert(name.to_path_buf());
                        }
                        Outcome::Dropped(why)
                    }
                }
            }
        }
    }

    fn append(&mut self, name: &Path, bytes: &[u8], last: bool) -> Result<Option<PathBuf>, String> {
        let fresh = !self.open.contains_key(name);
        let need = bytes.len() as u64 + 4 + if fresh { FILE_MAGIC.len() as u64 } else { 0 };
        if let Some(max) = self.max_bytes {
            while self.bytes() + need > max {
                let Some((old, size)) = self.done.pop_front() else { break };
                let _ = std::fs::remove_file(&old);
                self.done_bytes -= size;
                self.rotated += 1;
                tracing::info!(path = %old.display(), bytes = size, "recording rotated out (--record-max-bytes)");
            }
            if self.bytes() + need > max {
                return Err(format!(
                    "the recordings in progress would take {} bytes, beyond --record-max-bytes = {max}",
                    self.bytes() + need
                ));
            }
        }
        let partial = self.partial(name);
        let write = || -> std::io::Result<()> {
            let mut f = std::fs::OpenOptions::new().create(true).append(true).open(&partial)?;
            if fresh {
                f.set_len(0)?;
                f.write_all(&FILE_MAGIC)?;
            }
            f.write_all(&(bytes.len() as u32).to_le_bytes())?;
            f.write_all(bytes)?;
            if last {
                f.sync_all()?;
            }
            Ok(())
        };
        *self.open.entry(name.to_path_buf()).or_insert(0) += need;
        self.open_bytes += need;
        write().map_err(|e| format!("writing {}: {e}", partial.display()))?;
        if !last {
            return Ok(None);
        }
        let path = self.dir.join(name);
        std::fs::rename(&partial, &path).map_err(|e| format!("renaming {}: {e}", partial.display()))?;
        let size = self.open.remove(name).unwrap_or(0);
        self.open_bytes -= size;
        self.done.push_back((path.clone(), size));
        self.done_bytes += size;
        Ok(Some(path))
    }

    /// Removes the partial file of `name`, if one is being written; whether there was one.
    fn forget(&mut self, name: &Path) -> bool {
        let Some(size) = self.open.remove(name) else { return false };
        self.open_bytes -= size;
        let _ = std::fs::remove_file(self.partial(name));
        true
    }
}

impl Drop for Writer {
    /// Recordings still in progress when the daemon stops are removed: none can end.
    fn drop(&mut self) {
        let names: Vec<PathBuf> = self.open.keys().cloned().collect();
        for n in names {
            self.forget(&n);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk(world: &str, episode: u64, first_step: u64, bytes: usize) -> Frame {
        let body = Body::Recording {
            scenario: "online_continuous".into(),
            config: String::new(),
            seed: 0,
            mode: envopt_protocol::Mode::Centralized,
            namespace: "ns".into(),
        };
        Frame::new(world, episode, first_step, body).with(Array::u8("pad", &[bytes as u32], &vec![7; bytes]))
    }

    fn piece(w: &mut Writer, episode: u64, first: u64, bytes: usize, last: bool) -> Outcome {
        w.piece(
            &file_name("ns", "w", episode),
            Piece::Chunk { frame: Box::new(chunk("w", episode, first, bytes)), last },
        )
    }

    fn listing(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> =
            std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        names.sort();
        names
    }

    fn fresh_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("envopt-rec-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_recording_is_a_partial_file_until_its_last_chunk_and_reads_back_whole() {
        let dir = fresh_dir("whole");
        let mut w = Writer::new(dir.clone(), None);
        assert_eq!(piece(&mut w, 1, 0, 1000, false), Outcome::Pending);
        assert_eq!(listing(&dir), ["ns.w.000001.eorec.partial"]);
        let Outcome::Recorded(path) = piece(&mut w, 1, 10, 1000, true) else { panic!() };
        assert_eq!(listing(&dir), ["ns.w.000001.eorec"]);
        let frames: Vec<Frame> =
            Frames::new(std::fs::File::open(&path).unwrap()).unwrap().map(Result::unwrap).collect();
        assert_eq!(frames.iter().map(|f| f.header.step).collect::<Vec<_>>(), [0, 10]);
        assert_eq!(w.bytes(), std::fs::metadata(&path).unwrap().len());
        // An abort removes what was written; so does the writer's end.
        piece(&mut w, 2, 0, 1000, false);
        assert_eq!(w.piece(&file_name("ns", "w", 2), Piece::Abort), Outcome::Aborted);
        piece(&mut w, 3, 0, 1000, false);
        drop(w);
        assert_eq!(listing(&dir), ["ns.w.000001.eorec"]);
    }

    #[test]
    fn beyond_the_byte_limit_the_oldest_go_first_and_one_too_large_is_dropped() {
        let dir = fresh_dir("limit");
        let mut w = Writer::new(dir.clone(), Some(5000));
        for e in 1..=4 {
            assert!(matches!(piece(&mut w, e, 0, 1500, true), Outcome::Recorded(_)));
        }
        assert_eq!(listing(&dir), ["ns.w.000003.eorec", "ns.w.000004.eorec"], "the oldest were rotated out");
        assert_eq!(w.rotated, 2);
        assert!(w.bytes() <= 5000);
        // One that alone goes beyond: dropped (its chunks after that ignored), the others kept.
        assert_eq!(piece(&mut w, 5, 0, 2000, false), Outcome::Pending);
        assert!(
            matches!(piece(&mut w, 5, 1, 4000, false), Outcome::Dropped(m) if m.contains("--record-max-bytes = 5000"))
        );
        assert_eq!(piece(&mut w, 5, 2, 10, true), Outcome::Pending);
        assert!(!listing(&dir).iter().any(|n| n.contains("000005")), "{:?}", listing(&dir));
    }

    #[test]
    fn a_full_disk_leaves_complete_recordings_only() {
        // A 64 KiB tmpfs (needs root, as the network-namespace tests do).
        let dir = fresh_dir("full");
        let mounted = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=64k", "tmpfs"])
            .arg(&dir)
            .status()
            .is_ok_and(|s| s.success());
        assert!(mounted, "mounting a tmpfs at {} failed (run as root)", dir.display());
        let mut w = Writer::new(dir.clone(), None);
        let mut recorded = 0;
        let mut dropped = 0;
        for e in 1..=8 {
            for k in 0..3 {
                match piece(&mut w, e, k, 6000, k == 2) {
                    Outcome::Recorded(p) => {
                        recorded += 1;
                        let n = Frames::new(std::fs::File::open(p).unwrap()).unwrap().filter(Result::is_ok).count();
                        assert_eq!(n, 3);
                    }
                    Outcome::Dropped(m) => {
                        assert!(m.contains("No space left"), "{m}");
                        dropped += 1;
                    }
                    _ => {}
                }
            }
        }
        let names = listing(&dir);
        drop(w);
        let _ = std::process::Command::new("umount").arg(&dir).status();
        assert!(recorded >= 2 && dropped >= 1, "recorded {recorded}, dropped {dropped}");
        assert_eq!(names.len(), recorded, "only complete recordings are left: {names:?}");
        assert!(names.iter().all(|n| n.ends_with(".eorec")), "{names:?}");
    }
}
