//! `envopt replay FILE`: re-simulates an episode recorded by `envopt serve --record DIR` (the
//! format is in [`crate::service::recording`]) and checks every state hash bit for bit.

use std::io::{Read, Write};

use envopt_protocol::{Body, DType, Mode};

use crate::runner::{JsonlRecorder, Recorder};
use crate::scenarios::{ScenarioConfig, ScenarioKind};
use crate::service::recording::Frames;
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
    replay_from(bytes, trajectory)
}

/// [`replay`] of a recording read from `reader` chunk by chunk (see
/// [`recording`](crate::service::recording)): memory is bounded by one chunk, whatever the
/// recording's length.
pub fn replay_from(reader: impl Read, trajectory: Option<&mut dyn Write>) -> Result<Replayed, ReplayError> {
    let unreadable = |what: String| ReplayError::Unreadable(what);
    let mut frames = Frames::new(reader).map_err(unreadable)?;
    let f = match frames.next() {
        Some(f) => f.map_err(unreadable)?,
        None => return Err(unreadable("not a recording: no chunk".into())),
    };
    let Body::Recording { scenario, config, seed, mode, namespace } = &f.header.body else {
        return Err(unreadable(format!("not a recording: a {} message", f.header.body.kind())));
    };
    let (scenario, config_text, seed, mode, namespace) =
        (scenario.clone(), config.clone(), *seed, *mode, namespace.clone());
    let kind: ScenarioKind =
        scenario.parse().map_err(|e: crate::sim::SimError| unreadable(format!("scenario {scenario:?}: {e}")))?;
    let config =
        ScenarioConfig::from_toml(&config_text).map_err(|e| unreadable(format!("the recorded config: {e}")))?;
    let refused = |e: RequestError| unreadable(format!("the recorded world cannot be rebuilt: {}", e.message));
    let (world, episode) = (f.header.world.clone(), f.header.episode);
    let mut e = WorldEntry::new(&world, kind, &config, Mode::Centralized).map_err(refused)?;
    e.reset(seed).map_err(refused)?;
    let mut rec = trajectory.map(JsonlRecorder::new);
    if let Some(r) = rec.as_mut() {
        r.begin(episode as u32, seed, &e.scenario, "replay")?;
        r.frame(episode as u32, "navigate", e.scenario.as_dyn().world())?;
    }
    let mut step = 0usize;
    let mut last = 0u64;
    let mut chunk = Some(f);
    while let Some(f) = chunk.take() {
        let same = matches!(&f.header.body, Body::Recording { scenario: s, config: c, seed: k, mode: m, namespace: n }
            if *s == scenario && *c == config_text && *k == seed && *m == mode && *n == namespace);
        if !same || f.header.world != world || f.header.episode != episode || f.header.step != step as u64 {
            return Err(unreadable(format!(
                "the chunk at step {step} is not of this recording (world {:?}, episode {}, first step {})",
                f.header.world, f.header.episode, f.header.step
            )));
        }
        let actions = f.array("actions").and_then(|a| a.to_f32().map(|v| (a.shape.clone(), v)));
        let (shape, actions) = actions.map_err(|e| unreadable(e.to_string()))?;
        let hashes = f.array("state_hash").map_err(|e| unreadable(e.to_string()))?;
        if hashes.dtype != DType::U64 || shape.len() != 3 || hashes.shape != [shape[0]] {
            return Err(unreadable(format!(
                "arrays of shapes {shape:?} and {:?} do not make a recording",
                hashes.shape
            )));
        }
        let expected = (e.spec.action.rows, e.spec.action.width);
        if (shape[1], shape[2]) != expected {
            return Err(unreadable(format!(
                "actions of {}×{} per step; the world takes {}×{}",
                shape[1], shape[2], expected.0, expected.1
            )));
        }
        let hashes: Vec<u64> =
            hashes.data.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes"))).collect();
        let block = (shape[1] * shape[2]) as usize;
        for (values, &hash) in actions.chunks_exact(block.max(1)).zip(&hashes) {
            let differs = |what: String| ReplayError::Differs { step, what };
            if e.scenario.as_dyn().done() {
                return Err(differs("the episode ended, the recording goes on".into()));
            }
            let checked = e
                .parse_actions(values)
                .map_err(|err| differs(format!("the recorded action is refused: {}", err.message)))?;
            let s = e.apply(&checked).map_err(|err| differs(format!("the world refused to step: {}", err.message)))?;
            if s.info.state_hash != hash {
                return Err(differs(format!("state hash {:016x}, the recording says {hash:016x}", s.info.state_hash)));
            }
            last = hash;
            step += 1;
            if let Some(r) = rec.as_mut() {
                r.frame(episode as u32, "navigate", e.scenario.as_dyn().world())?;
            }
        }
        chunk = frames.next().transpose().map_err(unreadable)?;
    }
    if let Some(r) = rec.as_mut() {
        r.end()?;
    }
    if !e.scenario.as_dyn().done() {
        return Err(ReplayError::Differs { step, what: "the recording ends, the episode does not".into() });
    }
    let m = e.scenario.as_dyn().metrics();
    Ok(Replayed {
        world,
        episode,
        scenario,
        seed,
        mode,
        steps: step,
        final_hash: format!("{last:016x}"),
        spl: m.spl,
        pct_speed: m.pct_speed,
        success_rate: m.success_rate,
    })
}
