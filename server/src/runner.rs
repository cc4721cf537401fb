//! Runs episodes of a scenario under a controller, optionally recording trajectories.
//!
//! Trajectory files are JSON Lines (one object per line, `type` says which):
//! ```text
//! {"type":"episode","episode":0,"seed":1,"scenario":"online_continuous","controller":"none",
//!  "time_step":1.0,"bounds":[x0,y0,x1,y1],"agent_radius":[..],"agent_starts":[[x,y],..],
//!  "agent_goals":[[x,y],..],"obstacle_half_extents":[[hx,hy],..]}
//! {"type":"frame","episode":0,"step":0,"phase":"navigate","agents":[[x,y],..],"obstacles":[[x,y],..]}
//! ```
//! `step` counts navigation steps; offline design turns are frames with `"phase":"design"`
//! (their `step` is 0). Obstacle positions are rectangle centres. In Python:
//! `[json.loads(l) for l in open(path)]`.

use std::io::Write;

use serde_json::json;

use crate::controllers::Controller;
use crate::metrics::EpisodeSummary;
use crate::scenarios::offline_grid::Phase;
use crate::scenarios::{Action, AnyScenario};
use crate::sim::{SimError, World};

/// Receives every state of an episode.
pub trait Recorder {
    fn begin(&mut self, episode: u32, seed: u64, scenario: &AnyScenario, controller: &str) -> std::io::Result<()>;
    fn frame(&mut self, episode: u32, phase: &str, world: &World) -> std::io::Result<()>;
    /// The episode is over: whatever is buffered must be written now, so that a failed write
    /// surfaces before the episode's results are reported (default: nothing to do).
    fn end(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Writes the JSON Lines trajectory format described in the module docs.
pub struct JsonlRecorder<W: Write> {
    out: W,
}

impl<W: Write> JsonlRecorder<W> {
    pub fn new(out: W) -> Self {
        Self { out }
    }
}

fn points(iter: impl Iterator<Item = crate::sim::Vec2>) -> Vec<[f64; 2]> {
    iter.map(|p| [p.x, p.y]).collect()
}

impl<W: Write> Recorder for JsonlRecorder<W> {
    fn begin(&mut self, episode: u32, seed: u64, scenario: &AnyScenario, controller: &str) -> std::io::Result<()> {
        let s = scenario.as_dyn();
        let w = s.world();
        let (lo, hi) = (w.config.bounds.min(), w.config.bounds.max());
        let header = json!({
            "type": "episode",
            "episode": episode,
            "seed": seed,
            "scenario": s.kind().name(),
            "controller": controller,
            "time_step": w.config.time_step,
            "bounds": [lo.x, lo.y, hi.x, hi.y],
            "agent_radius": w.agents.iter().map(|a| a.radius).collect::<Vec<_>>(),
            "agent_starts": points(w.agents.iter().map(|a| a.start)),
            "agent_goals": points(w.agents.iter().map(|a| a.goal)),
            "obstacle_half_extents": points(w.obstacles.iter().map(|o| o.rect.half_extents)),
        });
        writeln!(self.out, "{header}")
    }

    fn frame(&mut self, episode: u32, phase: &str, world: &World) -> std::io::Result<()> {
        let frame = json!({
            "type": "frame",
            "episode": episode,
            "step": world.step_index,
            "phase": phase,
            "agents": points(world.agents.iter().map(|a| a.position)),
            "obstacles": points(world.obstacles.iter().map(|o| o.rect.center)),
        });
        writeln!(self.out, "{frame}")
    }

    /// A `BufWriter` dropped unflushed would lose the error of its last write (a full disk
    /// would go unnoticed), so every episode ends with a flush.
    fn end(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// Errors of a run: the simulation's, or the recorder's.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The recorder failed (the CLI names the file).
    #[error("recording the trajectory: {0}")]
    Io(#[from] std::io::Error),
}

pub(crate) fn phase_name(s: &AnyScenario) -> &'static str {
    match s {
        AnyScenario::Offline(o) if matches!(o.phase(), Phase::Design { .. }) => "design",
        _ => "navigate",
    }
}

/// Resets `scenario` with `seed` and runs one episode to its end under `controller`; returns
/// its summary, seed included.
pub fn run_episode<'r>(
    scenario: &mut AnyScenario,
    controller: &mut dyn Controller,
    episode: u32,
    seed: u64,
    recorder: Option<&mut (dyn Recorder + 'r)>,
) -> Result<EpisodeSummary, RunError> {
    run_episode_observed(scenario, controller, episode, seed, recorder, &mut |_| {})
}

/// [`run_episode`], calling `after_step` after every step (the CLI's progress line).
pub fn run_episode_observed<'r>(
    scenario: &mut AnyScenario,
    controller: &mut dyn Controller,
    episode: u32,
    seed: u64,
    mut recorder: Option<&mut (dyn Recorder + 'r)>,
    after_step: &mut dyn FnMut(&AnyScenario),
) -> Result<EpisodeSummary, RunError> {
    scenario.as_dyn_mut().reset(seed)?;
    controller.reset(scenario, seed);
    if let Some(r) = recorder.as_deref_mut() {
        r.begin(episode, seed, scenario, controller.kind().name())?;
        r.frame(episode, phase_name(scenario), scenario.as_dyn().world())?;
    }
    while !scenario.as_dyn().done() {
        let action = match scenario {
            AnyScenario::Offline(o) if o.phase() == Phase::Navigate => Action::Wait,
            _ => controller.act(scenario),
        };
        scenario.as_dyn_mut().step(&action)?;
        if let Some(r) = recorder.as_deref_mut() {
            r.frame(episode, phase_name(scenario), scenario.as_dyn().world())?;
        }
        after_step(scenario);
    }
    if let Some(r) = recorder {
        r.end()?;
    }
    Ok(EpisodeSummary { seed, ..scenario.as_dyn().metrics() })
}
