//! The frame format (see `protocol/README.md` for the byte layout):
//!
//! ```text
//! 0   2  magic "EO"
//! 2   2  protocol version, u16 little-endian
//! 4   4  header length H, u32 little-endian
//! 8   H  header: UTF-8 JSON {"v", "world", "episode", "step", "body": {"kind", …}, "arrays": [...]}
//! …      zero padding to a multiple of 8, then each array's bytes (little-endian), each
//!        starting at a multiple of 8; "arrays" lists name, dtype, shape, offset (from byte 0)
//!        and nbytes
//! ```
//!
//! Decoding checks every length and offset before touching the bytes: it never panics, and a
//! bad frame is a typed [`DecodeError`].

use serde::{Deserialize, Serialize};

use crate::error::DecodeError;
use crate::message::{Body, DType, Header};
use crate::PROTOCOL_VERSION;

pub const MAGIC: [u8; 2] = *b"EO";
pub const PREFIX_BYTES: usize = 8;
/// Largest accepted frame (64 MiB: 256 worlds of 18 obstacles are ~0.5 MiB).
pub const MAX_FRAME_BYTES: usize = 64 << 20;
/// Largest accepted JSON header.
pub const MAX_HEADER_BYTES: usize = 1 << 20;
/// Most arrays in one frame.
pub const MAX_ARRAYS: usize = 64;
const ALIGN: usize = 8;

/// A named numeric array (little-endian bytes).
#[derive(Clone, Debug, PartialEq)]
pub struct Array {
    pub name: String,
    pub dtype: DType,
    pub shape: Vec<u32>,
    pub data: Vec<u8>,
}

impl Array {
    pub fn f32(name: &str, shape: &[u32], values: &[f32]) -> Self {
        debug_assert_eq!(shape.iter().map(|&d| d as usize).product::<usize>(), values.len());
        // Fixed-size chunks let the compiler turn this into plain copies.
        let mut data = vec![0u8; values.len() * 4];
        for (chunk, v) in data.chunks_exact_mut(4).zip(values) {
            chunk.copy_from_slice(&v.to_le_bytes());
        }
        Self { name: name.into(), dtype: DType::F32, shape: shape.to_vec(), data }
    }

    pub fn u8(name: &str, shape: &[u32], values: &[u8]) -> Self {
        Self { name: name.into(), dtype: DType::U8, shape: shape.to_vec(), data: values.to_vec() }
    }

    pub fn u32(name: &str, shape: &[u32], values: &[u32]) -> Self {
        debug_assert_eq!(shape.iter().map(|&d| d as usize).product::<usize>(), values.len());
        Self {
            name: name.into(),
            dtype: DType::U32,
            shape: shape.to_vec(),
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.data.len() / self.dtype.size()
    }

    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The values as f32 (fails unless the dtype is f32).
    pub fn to_f32(&self) -> Result<Vec<f32>, DecodeError> {
        if self.dtype != DType::F32 {
            return Err(DecodeError::Array {
                name: self.name.clone(),
                reason: format!("expected f32, got {:?}", self.dtype),
            });
        }
        Ok(self.data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
    }
}

/// A decoded message.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub header: Header,
    pub arrays: Vec<Array>,
}

impl Frame {
    /// A frame of this protocol version.
    pub fn new(world: &str, episode: u64, step: u64, body: Body) -> Self {
        Self { header: Header { v: PROTOCOL_VERSION, world: world.into(), episode, step, body }, arrays: Vec::new() }
    }

    pub fn with(mut self, array: Array) -> Self {
        self.arrays.push(array);
        self
    }

    pub fn array(&self, name: &str) -> Result<&Array, DecodeError> {
        self.arrays.iter().find(|a| a.name == name).ok_or_else(|| DecodeError::MissingArray(name.into()))
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ArrayMeta {
    name: String,
    dtype: DType,
    shape: Vec<u32>,
    offset: u64,
    nbytes: u64,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct WireHeader {
    v: u16,
    world: String,
    episode: u64,
    step: u64,
    body: Body,
    #[serde(default)]
    arrays: Vec<ArrayMeta>,
}

fn align(n: usize) -> usize {
    n.div_ceil(ALIGN) * ALIGN
}

/// The layout of one array in a frame being written: its bytes are supplied afterwards, in
/// order, through a [`FrameWriter`].
#[derive(Clone, Debug)]
pub struct ArrayLayout<'a> {
    pub name: &'a str,
    pub dtype: DType,
    pub shape: Vec<u32>,
}

impl<'a> ArrayLayout<'a> {
    pub fn new(name: &'a str, dtype: DType, shape: &[u32]) -> Self {
        Self { name, dtype, shape: shape.to_vec() }
    }

    fn nbytes(&self) -> usize {
        self.shape.iter().map(|&d| d as usize).product::<usize>() * self.dtype.size()
    }
}

/// Writes a frame straight into its final buffer: the header (with every array's offset) first,
/// then each array's values as the caller supplies them, so that bulk data is copied once, from
/// wherever it lives into the bytes that go on the wire.
///
/// Arrays are filled in the order of their layouts; [`end_array`](Self::end_array) moves to the following
/// one. Whatever the caller writes, the result is a well-formed frame: ending an array zero-fills
/// it to its declared size, or drops the bytes beyond it (tests check that writers supply
/// exactly what they declare).
pub struct FrameWriter {
    out: Vec<u8>,
    /// (start, nbytes) of every array.
    slots: Vec<(usize, usize)>,
    /// The array being written, `slots.len()` once all are.
    current: usize,
}

impl FrameWriter {
    /// Starts a frame of `header` whose arrays have these layouts. Array offsets depend on the
    /// header's length, which depends on the offsets' digits: the header up to the array list is
    /// serialised once, then the (small) list is iterated until stable. The bytes are those of
    /// serialising the wire header struct (same keys, same order, no spaces).
    pub fn new(header: &Header, layouts: &[ArrayLayout]) -> Self {
        let h = header;
        let mut head = format!("{{\"v\":{},\"world\":", h.v).into_bytes();
        serde_json::to_writer(&mut head, &h.world).expect("strings serialise");
        head.extend_from_slice(format!(",\"episode\":{},\"step\":{},\"body\":", h.episode, h.step).as_bytes());
        serde_json::to_writer(&mut head, &h.body).expect("bodies serialise");
        head.extend_from_slice(b",\"arrays\":");
        let mut header_len_guess = head.len() + 3;
        loop {
            let mut offset = align(PREFIX_BYTES + header_len_guess);
            let mut slots = Vec::with_capacity(layouts.len());
            let metas: Vec<ArrayMeta> = layouts
                .iter()
                .map(|a| {
                    let nbytes = a.nbytes();
                    let m = ArrayMeta {
                        name: a.name.to_string(),
                        dtype: a.dtype,
                        shape: a.shape.clone(),
                        offset: offset as u64,
                        nbytes: nbytes as u64,
                    };
                    slots.push((offset, nbytes));
                    offset = align(offset + nbytes);
                    m
                })
                .collect();
            let tail = serde_json::to_vec(&metas).expect("array lists serialise");
            let header_len = head.len() + tail.len() + 1;
            if header_len != header_len_guess {
                header_len_guess = header_len;
                continue;
            }
            let end = slots.last().map_or(PREFIX_BYTES + header_len, |&(o, n)| o + n);
            let mut out = Vec::with_capacity(end);
            out.extend_from_slice(&MAGIC);
            out.extend_from_slice(&h.v.to_le_bytes());
            out.extend_from_slice(&(header_len as u32).to_le_bytes());
            out.extend_from_slice(&head);
            out.extend_from_slice(&tail);
            out.push(b'}');
            let mut w = Self { out, slots, current: 0 };
            w.open();
            return w;
        }
    }

    /// Pads up to the current array's offset.
    fn open(&mut self) {
        if let Some(&(start, _)) = self.slots.get(self.current) {
            self.out.resize(start, 0);
        }
    }

    /// Appends raw little-endian bytes to the current array.
    pub fn bytes(&mut self, data: &[u8]) -> &mut Self {
        self.out.extend_from_slice(data);
        self
    }

    /// Appends f32 values (little-endian) to the current array.
    pub fn f32s(&mut self, values: &[f32]) -> &mut Self {
        let at = self.out.len();
        self.out.resize(at + values.len() * 4, 0);
        // Fixed-size chunks let the compiler turn this into plain copies.
        for (chunk, v) in self.out[at..].chunks_exact_mut(4).zip(values) {
            chunk.copy_from_slice(&v.to_le_bytes());
        }
        self
    }

    /// Appends one u32 (little-endian) to the current array.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.bytes(&v.to_le_bytes())
    }

    /// Appends one u64 (little-endian) to the current array.
    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.bytes(&v.to_le_bytes())
    }

    /// Appends one byte to the current array.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.bytes(&[v])
    }

    /// Completes the current array (zero-filled or cut to its size) and moves to the next.
    pub fn end_array(&mut self) -> &mut Self {
        if let Some(&(start, n)) = self.slots.get(self.current) {
            self.out.resize(start + n, 0);
            self.current += 1;
            self.open();
        }
        self
    }

    /// The frame's bytes; arrays not written are zero.
    pub fn finish(mut self) -> Vec<u8> {
        while self.current < self.slots.len() {
            self.end_array();
        }
        self.out
    }
}

/// Encodes a frame (its arrays are copied once, into the result).
pub fn encode(frame: &Frame) -> Vec<u8> {
    let layouts: Vec<ArrayLayout> =
        frame.arrays.iter().map(|a| ArrayLayout { name: &a.name, dtype: a.dtype, shape: a.shape.clone() }).collect();
    let mut w = FrameWriter::new(&frame.header, &layouts);
    for a in &frame.arrays {
        w.bytes(&a.data).end_array();
    }
    w.finish()
}

/// Whether an encoded frame is within the limits a decoder accepts (a reply that is not
/// should be replaced by an error).
pub fn within_limits(bytes: &[u8]) -> bool {
    bytes.len() <= MAX_FRAME_BYTES
        && bytes.len() >= PREFIX_BYTES
        && u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]) as usize <= MAX_HEADER_BYTES
}

/// Decodes a frame; a version other than [`PROTOCOL_VERSION`] is a
/// [`DecodeError::VersionMismatch`] naming both versions.
pub fn decode(bytes: &[u8]) -> Result<Frame, DecodeError> {
    if bytes.len() < PREFIX_BYTES {
        return Err(DecodeError::TooShort(bytes.len()));
    }
    if bytes.len() > MAX_FRAME_BYTES {
        return Err(DecodeError::TooLarge(bytes.len()));
    }
    let magic = [bytes[0], bytes[1]];
    if magic != MAGIC {
        return Err(DecodeError::BadMagic(magic));
    }
    let version = u16::from_le_bytes([bytes[2], bytes[3]]);
    if version != PROTOCOL_VERSION {
        return Err(DecodeError::VersionMismatch { peer: version, ours: PROTOCOL_VERSION });
    }
    let header_len = u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]) as usize;
    let available = bytes.len() - PREFIX_BYTES;
    if header_len > available || header_len > MAX_HEADER_BYTES {
        return Err(DecodeError::HeaderOutOfBounds { declared: header_len, available });
    }
    let header_end = PREFIX_BYTES + header_len;
    let wire: WireHeader =
        serde_json::from_slice(&bytes[PREFIX_BYTES..header_end]).map_err(|e| DecodeError::Header(e.to_string()))?;
    if wire.v != version {
        return Err(DecodeError::Header(format!("header version {} differs from prefix version {version}", wire.v)));
    }
    let mut arrays = Vec::with_capacity(wire.arrays.len().min(64));
    if wire.arrays.len() > MAX_ARRAYS {
        let reason = format!("{} arrays, more than the {MAX_ARRAYS} allowed", wire.arrays.len());
        return Err(DecodeError::Array { name: String::new(), reason });
    }
    // Arrays lie in order, without overlap, each 8-aligned: the bytes copied never exceed the
    // frame's, whatever the header claims.
    let mut cursor = header_end as u64;
    for m in wire.arrays {
        let bad = |reason: String| DecodeError::Array { name: m.name.clone(), reason };
        let elements = m
            .shape
            .iter()
            .try_fold(1u64, |acc, &d| acc.checked_mul(d as u64))
            .ok_or_else(|| bad("shape overflows".into()))?;
        let expect = elements.checked_mul(m.dtype.size() as u64).ok_or_else(|| bad("shape overflows".into()))?;
        if expect != m.nbytes {
            return Err(bad(format!(
                "shape {:?} of {:?} needs {expect} bytes, header says {}",
                m.shape, m.dtype, m.nbytes
            )));
        }
        let end = m.offset.checked_add(m.nbytes).ok_or_else(|| bad("offset overflows".into()))?;
        if m.offset < cursor || end > bytes.len() as u64 {
            return Err(bad(format!(
                "bytes {}..{end} overlap earlier data or lie outside the frame's data ({cursor}..{})",
                m.offset,
                bytes.len()
            )));
        }
        if m.offset % ALIGN as u64 != 0 {
            return Err(bad(format!("offset {} is not a multiple of {ALIGN}", m.offset)));
        }
        if arrays.iter().any(|a: &Array| a.name == m.name) {
            return Err(bad("listed twice".into()));
        }
        cursor = end;
        let data = bytes[m.offset as usize..end as usize].to_vec();
        arrays.push(Array { name: m.name, dtype: m.dtype, shape: m.shape, data });
    }
    let header = Header { v: wire.v, world: wire.world, episode: wire.episode, step: wire.step, body: wire.body };
    Ok(Frame { header, arrays })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::{EpisodeSummary, FinishedEpisode};

    /// The single-pass header equals serialising the whole wire header, also when the array
    /// offsets gain a digit between passes.
    #[test]
    fn encode_matches_the_wire_header_serialisation() {
        for (worlds, values) in [(0usize, 0usize), (1, 3), (7, 100), (40, 2_000), (300, 40_000)] {
            let finished = (0..worlds)
                .map(|k| FinishedEpisode {
                    index: k as u32,
                    summary: EpisodeSummary { seed: k as u64, ..Default::default() },
                })
                .collect();
            let frame = Frame::new("w\"é\\", 2, 9, Body::StepReply { finished })
                .with(Array::f32("observations", &[values as u32], &vec![0.5; values]))
                .with(Array::u8("mask", &[5], &[1, 2, 3, 4, 5]));
            let bytes = encode(&frame);
            let len = u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]) as usize;
            let parsed: WireHeader = serde_json::from_slice(&bytes[PREFIX_BYTES..PREFIX_BYTES + len]).unwrap();
            assert_eq!(serde_json::to_vec(&parsed).unwrap(), &bytes[PREFIX_BYTES..PREFIX_BYTES + len]);
            assert_eq!(decode(&bytes).unwrap(), frame);
        }
    }

    /// A writer given too few or too many bytes for an array still produces a well-formed frame
    /// of the declared layout.
    #[test]
    fn writer_keeps_the_declared_layout() {
        let header = Frame::new("w", 0, 0, Body::List {}).header;
        let layouts = [ArrayLayout::new("a", DType::F32, &[3]), ArrayLayout::new("b", DType::U8, &[2])];
        let mut w = FrameWriter::new(&header, &layouts);
        w.f32s(&[1.0]).end_array().bytes(&[7, 8, 9, 10]);
        let bytes = w.finish();
        let f = decode(&bytes).unwrap();
        assert_eq!(bytes, encode(&f), "nothing beyond the declared arrays");
        assert_eq!(f.array("a").unwrap().to_f32().unwrap(), [1.0, 0.0, 0.0]);
        assert_eq!(f.array("b").unwrap().data, [7, 8]);
    }
}
