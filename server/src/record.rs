//! Recorded episodes: what `envopt serve --record DIR` writes, one file per finished episode, and
//! what `envopt replay FILE` re-simulates.
//!
//! A recording is one frame of the wire format (`protocol/README.md`), body `recording`: the
//! scenario, its whole config as TOML, the seed, the mode and the namespace, with the world and
//! episode in the header. Its arrays are every action the world applied, defaults included
//! (`actions` f32 [steps, rows, width]), and the state hash after each (`state_hash` u64
//! [steps]). The actions are the f32 values as they arrived, so the replay applies exactly what
//! the daemon applied; Python reads a recording with `envopt.protocol.decode`.

use std::io::Write;
use std::path::{Path, PathBuf};

use envopt_protocol::{decode, encode, Array, Body, DType, Frame, Mode};

use crate::runner::{JsonlRecorder, Recorder};
use crate::scenarios::{ScenarioConfig, ScenarioKind};
use crate::service::world_entry::{Recording, RequestError, WorldEntry};

/// File name extension of recordings.
pub const EXTENSION: &str = "eorec";

/// The file of a finished episode of `e` (the entry's current episode).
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

/// Where [`frame`] goes in `dir`: `<namespace>.<world>.<episode, 6 digits>.eorec`.
pub fn path(dir: &Path, namespace: &str, world: &str, episode: u64) -> PathBuf {
    dir.join(format!("{namespace}.{world}.{episode:06}.{EXTENSION}"))
}

/// Why a replay stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Not a recording, or one this build cannot run (exit status 2).
    #[error("{0}")]
    Unreadable(String),
    /// The re-simulation differs from the recording (exit status 1).
    #[error("step {step}: {what}")]
    Differs { step: usize, what: String },
    #[error("writing the trajectory: {0}")]
    Io(#[from] std::io::Error),
}

/// What a replay found.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Replayed {
    pub world: String,
    pub episode: u64,
    pub scenario: String,
    pub seed: u64,
    pub mode: Mode,
    pub steps: usize,
    /// The state hash after the last step, 16 hex digits.
    pub final_hash: String,
    pub spl: f64,
    pub pct_speed: f64,
    pub success_rate: f64,
}

/// Re-simulates the recording in `bytes` and checks every state hash; `trajectory` receives the
/// states as `simulate --trajectory` writes them.
pub fn replay(bytes: &[u8], trajectory: Option<&mut dyn Write>) -> Result<Replayed, ReplayError> {
    let unreadable = |what: String| ReplayError::Unreadable(what);
    let f = decode(bytes).map_err(|e| unreadable(format!("not a recording: {e}")))?;
    let Body::Recording { scenario, config, seed, mode, .. } = &f.header.body else {
        return Err(unreadable(format!("not a recording: a {} message", f.header.body.kind())));
    };
    let kind: ScenarioKind =
        scenario.parse().map_err(|e: crate::sim::SimError| unreadable(format!("scenario {scenario:?}: {e}")))?;
    let config = ScenarioConfig::from_toml(config).map_err(|e| unreadable(format!("the recorded config: {e}")))?;
    let actions = f.array("actions").and_then(|a| a.to_f32().map(|v| (a.shape.clone(), v)));
    let (shape, actions) = actions.map_err(|e| unreadable(e.to_string()))?;
    let hashes = f.array("state_hash").map_err(|e| unreadable(e.to_string()))?;
    if hashes.dtype != DType::U64 || shape.len() != 3 || hashes.shape != [shape[0]] {
        return Err(unreadable(format!("arrays of shapes {shape:?} and {:?} do not make a recording", hashes.shape)));
    }
    let hashes: Vec<u64> =
        hashes.data.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes"))).collect();
    let refused = |e: RequestError| unreadable(format!("the recorded world cannot be rebuilt: {}", e.message));
    let mut e = WorldEntry::new(&f.header.world, kind, &config, Mode::Centralized).map_err(refused)?;
    let expected = (e.spec.action.rows, e.spec.action.width);
    if (shape[1], shape[2]) != expected {
        return Err(unreadable(format!(
            "actions of {}×{} per step; the world takes {}×{}",
            shape[1], shape[2], expected.0, expected.1
        )));
    }
    e.reset(*seed).map_err(refused)?;
    let mut rec = trajectory.map(JsonlRecorder::new);
    if let Some(r) = rec.as_mut() {
        r.begin(f.header.episode as u32, *seed, &e.scenario, "replay")?;
        r.frame(f.header.episode as u32, "navigate", e.scenario.as_dyn().world())?;
    }
    let block = (shape[1] * shape[2]) as usize;
    let mut last = 0u64;
    for (step, (values, &hash)) in actions.chunks_exact(block.max(1)).zip(&hashes).enumerate() {
        let differs = |what: String| ReplayError::Differs { step, what };
        let checked = e
            .parse_actions(values)
            .map_err(|err| differs(format!("the recorded action is refused: {}", err.message)))?;
        let s = e.apply(&checked).map_err(|err| differs(format!("the world refused to step: {}", err.message)))?;
        if s.info.state_hash != hash {
            return Err(differs(format!("state hash {:016x}, the recording says {hash:016x}", s.info.state_hash)));
        }
        last = hash;
        if let Some(r) = rec.as_mut() {
            r.frame(f.header.episode as u32, "navigate", e.scenario.as_dyn().world())?;
        }
    }
    if let Some(r) = rec.as_mut() {
        r.end()?;
    }
    if !e.scenario.as_dyn().done() {
        return Err(ReplayError::Differs {
            step: hashes.len(),
            what: "the recording ends, the episode does not".into(),
        });
    }
    let m = e.scenario.as_dyn().metrics();
    Ok(Replayed {
        world: f.header.world.clone(),
        episode: f.header.episode,
        scenario: scenario.clone(),
        seed: *seed,
        mode: *mode,
        steps: hashes.len(),
        final_hash: format!("{last:016x}"),
        spl: m.spl,
        pct_speed: m.pct_speed,
        success_rate: m.success_rate,
    })
}

/// Writes a recording's file (creating nothing but the file).
pub fn write(dir: &Path, namespace: &str, e: &WorldEntry, r: &Recording) -> std::io::Result<PathBuf> {
    let p = path(dir, namespace, &e.id, e.episode);
    std::fs::write(&p, encode(&frame(namespace, e, r)))?;
    Ok(p)
}
