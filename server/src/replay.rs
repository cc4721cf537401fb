//! `envopt replay FILE`: re-simulates an episode recorded by `envopt serve --record DIR` (the
//! format is in [`crate::service::recording`]) and checks every state hash bit for bit.

use std::io::Write;

use envopt_protocol::{decode, Body, DType, Mode};

use crate::runner::{JsonlRecorder, Recorder};
use crate::scenarios::{ScenarioConfig, ScenarioKind};
use crate::service::world_entry::{RequestError, WorldEntry};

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
