//! Running episodes and summing them up, as `simulate` and `compare` both do: the episode loop,
//! the mean ± std summary and the table.

use serde_json::json;

use super::error::CliError;
use crate::controllers::ControllerKind;
use crate::metrics::{mean_std, metric_fields, EpisodeSummary};
use crate::runner::{run_episode, Recorder};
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

/// Runs `episodes` episodes; `each` sees every episode's metrics as it ends, and an error it
/// returns ends the run.
pub(super) fn run_many<'r>(
    kind: ScenarioKind,
    controller: ControllerKind,
    config: &ScenarioConfig,
    seed: u64,
    episodes: u32,
    mut recorder: Option<&mut (dyn Recorder + 'r)>,
    mut each: impl FnMut(u32, u64, &EpisodeSummary) -> Result<(), CliError>,
) -> Result<Vec<EpisodeSummary>, CliError> {
    let mut scenario = AnyScenario::new(kind, config)?;
    let mut ctrl = controller.build();
    let mut all = Vec::new();
    for e in 0..episodes {
        let s = seed.wrapping_add(e as u64);
        let m = run_episode(&mut scenario, ctrl.as_mut(), e, s, recorder.as_deref_mut())?;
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
