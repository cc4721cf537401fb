//! Recorded episodes: what `envopt serve --record DIR` writes, one file per finished episode
//! (replayed by [`crate::replay`]).
//!
//! A recording is one frame of the wire format (`protocol/README.md`), body `recording`: the
//! scenario, its whole config as TOML, the seed, the mode and the namespace, with the world and
//! episode in the header. Its arrays are every action the world applied, defaults included
//! (`actions` f32 [steps, rows, width]), and the state hash after each (`state_hash` u64
//! [steps]). The actions are the f32 values as they arrived, so the replay applies exactly what
//! the daemon applied; Python reads a recording with `envopt.protocol.decode`.

use std::path::PathBuf;

use envopt_protocol::{Array, Body, DType, Frame};

use super::world_entry::{Recording, WorldEntry};

/// File name extension of recordings.
pub const EXTENSION: &str = "eorec";

/// The recording of a finished episode of `e` (the entry's current episode), as one frame.
pub fn frame(namespace: &str, e: &WorldEntry, r: &Recording) -> Frame {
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
    Frame::new(&e.id, e.episode, steps as u64, body)
        .with(Array::f32("actions", &[steps, rows, width], &r.actions))
        .with(Array { name: "state_hash".into(), dtype: DType::U64, shape: vec![steps], data: hashes })
}

/// The file name of [`frame`] in the `--record` folder:
/// `<namespace>.<world>.<episode, 6 digits>.eorec`.
pub fn file_name(namespace: &str, world: &str, episode: u64) -> PathBuf {
    PathBuf::from(format!("{namespace}.{world}.{episode:06}.{EXTENSION}"))
}
