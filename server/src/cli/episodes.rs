//! Running episodes and summing them up, as `simulate` and `compare` both do: the episode loop,
//! the mean ± std summary and the table.

use serde_json::json;

use super::error::CliError;
use crate::controllers::ControllerKind;
use crate::metrics::{mean_std, metric_fields, EpisodeSummary};
use crate::runner::{run_episode_observed, Recorder};
use crate::scenarios::{AnyScenario, ScenarioConfig, ScenarioKind};
use crate::sim::SimError;

/// `--episodes` must ask for at least one episode (a summary of none would print 0 ± 0).
pub(super) fn check_episodes(episodes: u32) -> Result<(), CliError> {
    if episodes == 0 {
        return Err(SimError::config("--episodes", "must be at least 1, got 0").into());
    }
    Ok(())
}

/// One episode's `--json` line: its summary without `defaulted`, which only decentralized
/// worlds of the daemon fill (the lines have never carried it).
pub(super) fn metrics_json(m: &EpisodeSummary) -> serde_json::Value {
    let mut v = serde_json::to_value(m).expect("metrics serialise");
    if let Some(fields) = v.as_object_mut() {
        fields.remove("defaulted");
    }
    v
}

/// Mean ± std of every metric over episodes, as `<field>_mean` / `<field>_std` (every field of
/// the summary but the seed and `defaulted`: [`metric_fields`]).
pub fn summary_json(scenario: ScenarioKind, controller: ControllerKind, all: &[EpisodeSummary]) -> serde_json::Value {
    let mut obj = serde_json::Map::new();
    obj.insert("summary".into(), json!(true));
    obj.insert("scenario".into(), json!(scenario.name()));
    obj.insert("controller".into(), json!(controller.name()));
    obj.insert("episodes".into(), json!(all.len()));
    let per_episode: Vec<Vec<(String, f64)>> = all.iter().map(metric_fields).collect();
    for (k, (name, _)) in metric_fields(&EpisodeSummary::default()).into_iter().enumerate() {
        let values: Vec<f64> = per_episode.iter().map(|fields| fields[k].1).collect();
        let (mean, std) = mean_std(&values);
        obj.insert(format!("{name}_mean"), json!(mean));
        obj.insert(format!("{name}_std"), json!(std));
    }
    serde_json::Value::Object(obj)
}

/// Body-steps (agents plus obstacles, times simulation steps) an offline navigation may take,
/// as the daemon's `--max-work` bounds the navigation run inside one request; beyond it the
/// command refuses the config before running and says how to raise the bound.
pub(super) fn check_work(kind: ScenarioKind, config: &ScenarioConfig, max_work: u64) -> Result<(), CliError> {
    if max_work == 0 {
        return Err(SimError::config("--max-work", "must be at least 1").into());
    }
    if kind != ScenarioKind::OfflineGrid {
        return Ok(());
    }
    let c = &config.offline;
    let work = (c.agents.saturating_add(c.obstacles) as u64).saturating_mul(u64::from(c.max_steps.max(1)));
    if work > max_work {
        return Err(SimError::config(
            "--max-work",
            format!(
                "the offline navigation may take (agents + obstacles) × max_steps = {} × {} = {work} body-steps, \
                 beyond --max-work = {max_work} (about a second per 4 000 000 here); raise it with --max-work {work}",
                c.agents + c.obstacles,
                c.max_steps
            ),
        )
        .into());
    }
    Ok(())
}

/// Says on stderr, about once a second, how far a long episode got (nothing for episodes that
/// end within a second).
pub(super) struct Progress {
    started: std::time::Instant,
    last: std::time::Instant,
    steps: u64,
    /// Seconds between lines.
    pub(super) every: f64,
}

impl Progress {
    pub(super) fn new() -> Self {
        let now = std::time::Instant::now();
        Self { started: now, last: now, steps: 0, every: 1.0 }
    }

    fn restart(&mut self) {
        *self = Self { every: self.every, ..Self::new() };
    }

    fn after_step(&mut self, episode: u32, scenario: &AnyScenario, max: u32) {
        self.steps += 1;
        // The clock is read every 1 024 steps only: an episode's own steps cost microseconds.
        if self.steps % 1024 != 0 || self.last.elapsed().as_secs_f64() < self.every {
            return;
        }
        self.last = std::time::Instant::now();
        let phase = crate::runner::phase_name(scenario);
        let step = scenario.as_dyn().world().step_index;
        eprintln!(
            "envopt: episode {episode}, {phase} step {step} of at most {max} ({:.0} %), {:.1} s",
            100.0 * f64::from(step) / f64::from(max.max(1)),
            self.started.elapsed().as_secs_f64()
        );
    }
}

/// Runs `episodes` episodes; `each` sees every episode's metrics as it ends, and an error it
/// returns ends the run. `progress` (if any) prints how far a long episode got.
#[allow(clippy::too_many_arguments)]
pub(super) fn run_many<'r>(
    kind: ScenarioKind,
    controller: ControllerKind,
    config: &ScenarioConfig,
    seed: u64,
    episodes: u32,
    mut recorder: Option<&mut (dyn Recorder + 'r)>,
    mut progress: Option<&mut Progress>,
    mut each: impl FnMut(u32, u64, &EpisodeSummary) -> Result<(), CliError>,
) -> Result<Vec<EpisodeSummary>, CliError> {
    let mut scenario = AnyScenario::new(kind, config)?;
    let mut ctrl = controller.build();
    let mut all = Vec::new();
    for e in 0..episodes {
        let s = seed.wrapping_add(e as u64);
        if let Some(p) = progress.as_deref_mut() {
            p.restart();
        }
        let max = match kind {
            ScenarioKind::OfflineGrid => config.offline.max_steps,
            ScenarioKind::OnlineContinuous => config.online.max_steps,
        };
        let mut after = |sc: &AnyScenario| {
            if let Some(p) = progress.as_deref_mut() {
                p.after_step(e, sc, max);
            }
        };
        let m = run_episode_observed(&mut scenario, ctrl.as_mut(), e, s, recorder.as_deref_mut(), &mut after)?;
        each(e, s, &m)?;
        all.push(m);
    }
    Ok(all)
}

pub(super) fn table_header() -> String {
    format!(
        "{:<18} {:<15} {:>8} {:>15} {:>15} {:>8} {:>9} {:>9}",
        "scenario", "controller", "episodes", "SPL", "PCTSpeed", "success", "blocked", "travel m"
    )
}

pub(super) fn table_row(s: &serde_json::Value) -> String {
    let f = |k: &str| s[k].as_f64().unwrap_or(f64::NAN);
    format!(
        "{:<18} {:<15} {:>8} {:>15} {:>15} {:>8.2} {:>9.1} {:>9.2}",
        s["scenario"].as_str().unwrap_or(""),
        s["controller"].as_str().unwrap_or(""),
        s["episodes"],
        format!("{:.3} ± {:.3}", f("spl_mean"), f("spl_std")),
        format!("{:.3} ± {:.3}", f("pct_speed_mean"), f("pct_speed_std")),
        f("success_rate_mean"),
        f("obstacle_collisions_mean"),
        f("obstacle_travel_mean"),
    )
}
