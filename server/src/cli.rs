//! The `envopt` command line: `simulate`, `compare` and `check`.
//!
//! Every bad input ends in one line `error: <field>: <reason>` on stderr and exit code 2; so does
//! an output that cannot be written (a missing directory, a full disk: the message names the
//! file, or stdout). A failed daemon exits 1.
//!
//! A reader that stops reading stdout (`envopt simulate --json | head`) ends the command early,
//! quietly and with exit code 0, as ripgrep does: the output was cut short on purpose, nothing
//! failed. (A C program would die of SIGPIPE, which a shell reports as 141; Rust ignores
//! SIGPIPE, so the write fails with `BrokenPipe` instead, and that is where the run stops.)

use std::fs::File;
use std::io::{BufWriter, ErrorKind, Write};
use std::path::{Path, PathBuf};

use clap::{Args, Parser, Subcommand};
use serde_json::json;

use crate::controllers::{constructive, ControllerKind};
use crate::metrics::{mean_std, EpisodeMetrics};
use crate::runner::{run_episode, JsonlRecorder, Recorder, RunError};
use crate::scenarios::{AnyScenario, ScenarioConfig, ScenarioKind};
use crate::service::Limits;
use crate::sim::SimError;

#[derive(Parser, Debug)]
#[command(name = "envopt", version, about = "Environment optimization for multi-agent navigation")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run episodes of a scenario under one controller and report the metrics.
    Simulate(SimulateArgs),
    /// Run every controller on every scenario and print an SPL / PCTSpeed table.
    Compare(CompareArgs),
    /// Evaluate the completeness conditions of Theorems 1 and 2 for a configuration.
    Check(CheckArgs),
    /// Print the default configuration as TOML (a starting point for --config).
    Defaults,
    /// Run the zenoh daemon (its own router on tcp/127.0.0.1:7447 by default) until SIGINT or SIGTERM.
    Serve(ServeArgs),
    /// Re-simulate an episode recorded by `serve --record` and check every state hash bit for
    /// bit (exit 1 at the first difference, naming the step).
    Replay(ReplayArgs),
}

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// A recording (`<namespace>.<world>.<episode>.eorec` from `serve --record DIR`).
    pub file: PathBuf,
    /// Write the replayed states as JSON Lines (the format of `simulate --trajectory`).
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct ServeArgs {
    /// Scenario defaults (TOML, as for simulate) for worlds created without a config.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Endpoint to listen on (repeatable; tcp/<host>:<port> or tls/<host>:<port>). Default:
    /// the --zenoh-config file's endpoints, else tcp/127.0.0.1:7447.
    #[arg(long)]
    pub listen: Vec<String>,
    /// A zenoh configuration file (JSON5, zenoh's own format) for TLS, access control and
    /// anything else zenoh configures; mode, multicast and shared memory stay the flags'.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Join an existing zenoh network at this endpoint (repeatable) as a peer.
    #[arg(long)]
    pub connect: Vec<String>,
    /// Namespace to serve (repeatable).
    #[arg(long, default_value = "default")]
    pub namespace: Vec<String>,
    /// Mode of worlds created without one: centralized, lockstep or realtime.
    #[arg(long, default_value = "centralized")]
    pub mode: String,
    /// Lockstep deadline in ms before the default action is applied.
    #[arg(long, default_value_t = 500)]
    pub deadline_ms: u64,
    /// Realtime step period in ms.
    #[arg(long, default_value_t = 50)]
    pub period_ms: u64,
    /// Enable multicast scouting.
    #[arg(long)]
    pub multicast: bool,
    /// How long a world outlives its owner's last liveliness token (ms) before it is closed;
    /// an owner that reconnects within it keeps its worlds.
    #[arg(long, default_value_t = 30_000)]
    pub lease_grace_ms: u64,
    /// Do not publish world states after every step.
    #[arg(long)]
    pub no_state: bool,
    /// Never use shared memory: clients on this host then receive large replies through the
    /// socket too (by default zenoh hands them over in /dev/shm).
    #[arg(long)]
    pub no_shared_memory: bool,
    /// Record every finished episode into this folder, one file each (created if missing), for
    /// `envopt replay`.
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    #[command(flatten)]
    pub limits: LimitArgs,
}

/// What one client may ask of the daemon (beyond a limit: a `limit_exceeded` error naming it).
#[derive(Args, Debug, Clone)]
pub struct LimitArgs {
    /// Agents plus obstacles in one world.
    #[arg(long, default_value_t = Limits::default().bodies_per_world)]
    pub max_bodies: usize,
    /// Agents plus obstacles over all worlds of a namespace.
    #[arg(long, default_value_t = Limits::default().bodies_per_namespace)]
    pub max_namespace_bodies: usize,
    /// Worlds per namespace.
    #[arg(long, default_value_t = Limits::default().worlds_per_namespace)]
    pub max_worlds: usize,
    /// Worlds one owner (a client's lease) holds in a namespace.
    #[arg(long, default_value_t = Limits::default().worlds_per_owner)]
    pub max_owner_worlds: usize,
    /// Agents plus obstacles over the worlds of one owner.
    #[arg(long, default_value_t = Limits::default().bodies_per_owner)]
    pub max_owner_bodies: usize,
    /// Realtime worlds per namespace.
    #[arg(long, default_value_t = Limits::default().realtime_worlds)]
    pub max_realtime_worlds: usize,
    /// Ticks per second summed over a namespace's realtime worlds (1000 / period_ms each).
    #[arg(long, default_value_t = Limits::default().tick_rate)]
    pub max_tick_rate: f64,
    /// Longest padded neighbour list of the online observation (max_observed_agents and
    /// max_observed_obstacles).
    #[arg(long, default_value_t = Limits::default().observed_neighbors)]
    pub max_observed: usize,
    /// Bytes of one request.
    #[arg(long, default_value_t = Limits::default().request_bytes)]
    pub max_request_bytes: usize,
    /// Bytes of one decentralized action message.
    #[arg(long, default_value_t = Limits::default().action_bytes)]
    pub max_action_bytes: usize,
    /// Bytes of requests and actions waiting to be handled.
    #[arg(long, default_value_t = Limits::default().queued_bytes)]
    pub max_queued_bytes: usize,
    /// Body-steps (bodies × simulation steps, summed over worlds) one request may simulate.
    #[arg(long, default_value_t = Limits::default().work_per_request)]
    pub max_work: u64,
}

impl LimitArgs {
    fn limits(&self) -> Result<Limits, SimError> {
        let positive = [
            ("--max-bodies", self.max_bodies as u64),
            ("--max-namespace-bodies", self.max_namespace_bodies as u64),
            ("--max-worlds", self.max_worlds as u64),
            ("--max-owner-worlds", self.max_owner_worlds as u64),
            ("--max-owner-bodies", self.max_owner_bodies as u64),
            ("--max-realtime-worlds", self.max_realtime_worlds as u64),
            ("--max-request-bytes", self.max_request_bytes as u64),
            ("--max-action-bytes", self.max_action_bytes as u64),
            ("--max-queued-bytes", self.max_queued_bytes as u64),
            ("--max-work", self.max_work),
        ];
        if let Some((flag, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return Err(SimError::config(*flag, "must be at least 1"));
        }
        if !(self.max_tick_rate.is_finite() && self.max_tick_rate > 0.0) {
            return Err(SimError::config(
                "--max-tick-rate",
                format!("must be a positive number, got {}", self.max_tick_rate),
            ));
        }
        if self.max_request_bytes > envopt_protocol::MAX_FRAME_BYTES {
            return Err(SimError::config(
                "--max-request-bytes",
                format!("must be at most the frame limit, {} bytes", envopt_protocol::MAX_FRAME_BYTES),
            ));
        }
        Ok(Limits {
            bodies_per_world: self.max_bodies,
            bodies_per_namespace: self.max_namespace_bodies,
            worlds_per_namespace: self.max_worlds,
            worlds_per_owner: self.max_owner_worlds,
            bodies_per_owner: self.max_owner_bodies,
            realtime_worlds: self.max_realtime_worlds,
            tick_rate: self.max_tick_rate,
            observed_neighbors: self.max_observed,
            request_bytes: self.max_request_bytes,
            action_bytes: self.max_action_bytes,
            queued_bytes: self.max_queued_bytes,
            work_per_request: self.max_work,
        })
    }
}

/// Options shared by every command that builds a scenario.
#[derive(Args, Debug, Clone)]
pub struct ScenarioArgs {
    /// TOML file with `[online]`, `[offline]` and `[rewards]` tables (defaults otherwise).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Number of obstacles (overrides the config).
    #[arg(long)]
    pub obstacles: Option<usize>,
    /// Number of agents (overrides the config).
    #[arg(long)]
    pub agents: Option<usize>,
    /// Planner threads (results are identical for any value).
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// offline_grid or online_continuous.
    #[arg(long)]
    pub scenario: ScenarioKind,
    #[command(flatten)]
    pub common: ScenarioArgs,
    /// Seed of the first episode; episode e uses seed + e.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 1)]
    pub episodes: u32,
    /// none, random, heuristic, heuristic_paper or constructive.
    #[arg(long, default_value = "none")]
    pub controller: ControllerKind,
    /// Print one JSON object per episode, then one summary object.
    #[arg(long)]
    pub json: bool,
    /// Write every body's positions per step to this file (JSON Lines).
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct CompareArgs {
    #[command(flatten)]
    pub common: ScenarioArgs,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 20)]
    pub episodes: u32,
    /// Print JSON summaries instead of the table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct CheckArgs {
    #[arg(long)]
    pub scenario: ScenarioKind,
    #[command(flatten)]
    pub common: ScenarioArgs,
    /// Seed of the (random) layout checked.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
}

/// A CLI failure: bad input or an unwritable output (exit 2), or a failed daemon (exit 1).
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error("{0}")]
    Input(#[from] SimError),
    /// A file that cannot be read or written: what it is for and its path, then the cause.
    #[error("{0}: {1}")]
    File(String, std::io::Error),
    /// Results cannot be written (a broken pipe on stdout ends [`run`] quietly instead).
    #[error("writing to stdout: {0}")]
    Stdout(std::io::Error),
    #[error("{0}")]
    Run(#[from] RunError),
    #[error("{0}")]
    Serve(String),
    /// A replay that differs from its recording.
    #[error("the replay differs from the recording at {0}")]
    Replay(String),
}

impl CliError {
    pub fn exit_code(&self) -> i32 {
        match self {
            CliError::Input(_) | CliError::File(..) | CliError::Stdout(_) | CliError::Run(_) => 2,
            CliError::Serve(_) | CliError::Replay(_) => 1,
        }
    }
}

/// `--episodes` must ask for at least one episode (a summary of none would print 0 ± 0).
fn check_episodes(episodes: u32) -> Result<(), CliError> {
    if episodes == 0 {
        return Err(SimError::config("--episodes", "must be at least 1, got 0").into());
    }
    Ok(())
}

/// A write to the trajectory file that failed.
fn trajectory_write_error(path: &Path, e: std::io::Error) -> CliError {
    CliError::File(format!("trajectory: cannot write {}", path.display()), e)
}

/// The config file's scenario config, or the defaults without one.
fn read_config(path: Option<&std::path::Path>) -> Result<ScenarioConfig, CliError> {
    match path {
        Some(path) => {
            let text =
                std::fs::read_to_string(path).map_err(|e| CliError::File(format!("config: {}", path.display()), e))?;
            Ok(ScenarioConfig::from_toml(&text)?)
        }
        None => Ok(ScenarioConfig::default()),
    }
}

/// Loads the config file (if any) and applies the command-line overrides.
pub fn load_config(args: &ScenarioArgs, kind: Option<ScenarioKind>) -> Result<ScenarioConfig, CliError> {
    let mut config = read_config(args.config.as_deref())?;
    let overrides = |obstacles: &mut usize, agents: &mut usize, threads: &mut usize| {
        for (field, value) in [(obstacles, args.obstacles), (agents, args.agents), (threads, args.threads)] {
            if let Some(v) = value {
                *field = v;
            }
        }
    };
    if kind != Some(ScenarioKind::OfflineGrid) {
        let c = &mut config.online;
        overrides(&mut c.obstacles, &mut c.agents, &mut c.threads);
    }
    if kind != Some(ScenarioKind::OnlineContinuous) {
        let c = &mut config.offline;
        overrides(&mut c.obstacles, &mut c.agents, &mut c.threads);
    }
    Ok(config)
}

fn metrics_json(m: &EpisodeMetrics) -> serde_json::Value {
    serde_json::to_value(m).expect("metrics serialise")
}

/// Mean ± std of every metric over episodes, as `<field>_mean` / `<field>_std`.
pub fn summary_json(scenario: ScenarioKind, controller: ControllerKind, all: &[EpisodeMetrics]) -> serde_json::Value {
    let mut obj = serde_json::Map::new();
    obj.insert("summary".into(), json!(true));
    obj.insert("scenario".into(), json!(scenario.name()));
    obj.insert("controller".into(), json!(controller.name()));
    obj.insert("episodes".into(), json!(all.len()));
    type Getter = fn(&EpisodeMetrics) -> f64;
    let fields: [(&str, Getter); 8] = [
        ("success_rate", |m| m.success_rate),
        ("spl", |m| m.spl),
        ("pct_speed", |m| m.pct_speed),
        ("agent_collisions", |m| m.agent_collisions as f64),
        ("agent_obstacle_collisions", |m| m.agent_obstacle_collisions as f64),
        ("obstacle_collisions", |m| m.obstacle_collisions as f64),
        ("obstacle_travel", |m| m.obstacle_travel),
        ("steps", |m| m.steps as f64),
    ];
    for (name, get) in fields {
        let values: Vec<f64> = all.iter().map(get).collect();
        let (mean, std) = mean_std(&values);
        obj.insert(format!("{name}_mean"), json!(mean));
        obj.insert(format!("{name}_std"), json!(std));
    }
    serde_json::Value::Object(obj)
}

/// Runs `episodes` episodes; `each` sees every episode's metrics as it ends, and an error it
/// returns ends the run.
fn run_many<'r>(
    kind: ScenarioKind,
    controller: ControllerKind,
    config: &ScenarioConfig,
    seed: u64,
    episodes: u32,
    mut recorder: Option<&mut (dyn Recorder + 'r)>,
    mut each: impl FnMut(u32, u64, &EpisodeMetrics) -> Result<(), CliError>,
) -> Result<Vec<EpisodeMetrics>, CliError> {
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

fn simulate(args: SimulateArgs, out: &mut dyn Write) -> Result<(), CliError> {
    check_episodes(args.episodes)?;
    let config = load_config(&args.common, Some(args.scenario))?;
    let mut file = match &args.trajectory {
        Some(p) => Some(JsonlRecorder::new(BufWriter::new(
            File::create(p).map_err(|e| CliError::File(format!("trajectory: {}", p.display()), e))?,
        ))),
        None => None,
    };
    let json = args.json;
    let all = run_many(
        args.scenario,
        args.controller,
        &config,
        args.seed,
        args.episodes,
        file.as_mut().map(|r| r as &mut dyn Recorder),
        |e, s, m| {
            let line = if json {
                let mut v = metrics_json(m);
                v["episode"] = json!(e);
                v["seed"] = json!(s);
                v.to_string()
            } else {
                format!(
                "episode {e:>3}  seed {s:>6}  success {:.2}  SPL {:.3}  PCTSpeed {:.3}  collisions a-a {} a-o {} blocked {}  travel {:.2} m  steps {}",
                m.success_rate, m.spl, m.pct_speed, m.agent_collisions, m.agent_obstacle_collisions, m.obstacle_collisions, m.obstacle_travel, m.steps
            )
            };
            writeln!(out, "{line}").map_err(CliError::Stdout)
        },
    );
    // Only the recorder writes the trajectory, so its I/O errors are the file's.
    let all = all.map_err(|e| match (e, &args.trajectory) {
        (CliError::Run(RunError::Io(e)), Some(path)) => trajectory_write_error(path, e),
        (e, _) => e,
    })?;
    let summary = summary_json(args.scenario, args.controller, &all);
    if json {
        writeln!(out, "{summary}").map_err(CliError::Stdout)?;
    } else {
        writeln!(out, "{}", table_header())
            .and_then(|_| writeln!(out, "{}", table_row(&summary)))
            .map_err(CliError::Stdout)?;
    }
    Ok(())
}

fn table_header() -> String {
    format!(
        "{:<18} {:<15} {:>8} {:>15} {:>15} {:>8} {:>9} {:>9}",
        "scenario", "controller", "episodes", "SPL", "PCTSpeed", "success", "blocked", "travel m"
    )
}

fn table_row(s: &serde_json::Value) -> String {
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

fn compare(args: CompareArgs, out: &mut dyn Write) -> Result<(), CliError> {
    check_episodes(args.episodes)?;
    let config = load_config(&args.common, None)?;
    let io = CliError::Stdout;
    if !args.json {
        writeln!(out, "{}", table_header()).map_err(io)?;
    }
    for kind in [ScenarioKind::OfflineGrid, ScenarioKind::OnlineContinuous] {
        for controller in ControllerKind::ALL {
            let all = run_many(kind, controller, &config, args.seed, args.episodes, None, |_, _, _| Ok(()))?;
            let summary = summary_json(kind, controller, &all);
            let line = if args.json { summary.to_string() } else { table_row(&summary) };
            writeln!(out, "{line}").map_err(io)?;
        }
    }
    Ok(())
}

fn check(args: CheckArgs, out: &mut dyn Write) -> Result<(), CliError> {
    let config = load_config(&args.common, Some(args.scenario))?;
    let mut scenario = AnyScenario::new(args.scenario, &config)?;
    scenario.as_dyn_mut().reset(args.seed)?;
    let regions = scenario.as_dyn().regions();
    let t1 = regions.theorem1();
    let t2 = regions.theorem2();
    // What the proof's construction achieves on this very layout.
    let construction = match &scenario {
        AnyScenario::Offline(s) => constructive::offline_layout(s).1,
        AnyScenario::Online(s) => constructive::online_targets(s).1,
    };
    let io = CliError::Stdout;
    if args.json {
        let v = json!({
            "scenario": args.scenario.name(),
            "seed": args.seed,
            "theorem1": t1,
            "theorem2": t2,
            "construction": {"displaced": construction.displaced, "placed": construction.placed, "complete": construction.complete()},
        });
        writeln!(out, "{v}").map_err(io)?;
    } else {
        let verdict = |b: bool| if b { "holds" } else { "does not hold" };
        writeln!(
            out,
            "Theorem 1 (offline): free area {:.3} m² vs 2·n·d_max·r̂ = 2·{}·{:.3}·{:.3} = {:.3} m²: {}",
            t1.free_area,
            t1.agents,
            t1.d_max,
            t1.max_radius,
            t1.required_area,
            verdict(t1.holds)
        )
        .map_err(io)?;
        writeln!(
            out,
            "Theorem 2 (online): capacity {:.4} m²/s vs 2·n·r̂·|v̂| = 2·{}·{:.3}·{:.3} = {:.4} m²/s, free space {}: {}",
            t2.capacity,
            t2.agents,
            t2.max_radius,
            t2.max_agent_speed,
            t2.required_capacity,
            if t2.free_space_nonempty { "non-empty" } else { "empty" },
            verdict(t2.holds)
        )
        .map_err(io)?;
        writeln!(
            out,
            "Construction (constructive controller): {} obstacles in the agents' corridors, {} relocated outside them: {}",
            construction.displaced,
            construction.placed,
            if construction.complete() { "every agent has a clear corridor" } else { "incomplete, not enough free space" }
        )
        .map_err(io)?;
    }
    Ok(())
}

fn serve(a: ServeArgs) -> Result<(), CliError> {
    let defaults = read_config(a.config.as_deref())?;
    let default_mode = match a.mode.as_str() {
        "centralized" => envopt_protocol::Mode::Centralized,
        "lockstep" => envopt_protocol::Mode::Lockstep,
        "realtime" => envopt_protocol::Mode::Realtime,
        other => {
            return Err(SimError::config(
                "--mode",
                format!("unknown mode {other:?} (expected centralized, lockstep or realtime)"),
            )
            .into())
        }
    };
    for (name, v) in
        [("--deadline-ms", a.deadline_ms), ("--period-ms", a.period_ms), ("--lease-grace-ms", a.lease_grace_ms)]
    {
        if v == 0 || v > 3_600_000 {
            return Err(SimError::config(name, format!("must lie in 1..=3600000, got {v}")).into());
        }
    }
    let config = crate::service::ServeConfig {
        listen: a.listen,
        zenoh_file: a.zenoh_config,
        connect: a.connect,
        namespaces: a.namespace,
        multicast: a.multicast,
        defaults,
        default_mode,
        deadline: std::time::Duration::from_millis(a.deadline_ms),
        period: std::time::Duration::from_millis(a.period_ms),
        lease_grace: std::time::Duration::from_millis(a.lease_grace_ms),
        publish_state: !a.no_state,
        shared_memory: !a.no_shared_memory,
        limits: a.limits.limits()?,
        record: a.record,
    };
    crate::service::run_blocking(config).map(|_| ()).map_err(|e| match e {
        crate::service::ServeError::Config(m) => CliError::Input(SimError::config("serve", m)),
        other => CliError::Serve(other.to_string()),
    })
}

fn replay(a: ReplayArgs, out: &mut dyn Write) -> Result<(), CliError> {
    let file = |what: &str, p: &std::path::Path, e| CliError::File(format!("{what} {}", p.display()), e);
    let bytes = std::fs::read(&a.file).map_err(|e| file("reading the recording", &a.file, e))?;
    let mut trajectory = match &a.trajectory {
        Some(p) => {
            Some(std::io::BufWriter::new(std::fs::File::create(p).map_err(|e| file("creating the trajectory", p, e))?))
        }
        None => None,
    };
    let sink = trajectory.as_mut().map(|w| w as &mut dyn Write);
    let replayed = crate::replay::replay(&bytes, sink).map_err(|e| match e {
        crate::replay::ReplayError::Unreadable(m) => CliError::Input(SimError::config(a.file.display().to_string(), m)),
        crate::replay::ReplayError::Differs { .. } => CliError::Replay(e.to_string()),
        crate::replay::ReplayError::Io(io) => {
            file("writing the trajectory", a.trajectory.as_deref().unwrap_or(&a.file), io)
        }
    })?;
    writeln!(out, "{}", serde_json::to_string(&replayed).expect("replays serialise")).map_err(CliError::Stdout)
}

/// Runs a parsed command line, writing results to `out`. A broken pipe on `out` ends the
/// command early with `Ok` (see the module doc).
pub fn run(cli: Cli, out: &mut dyn Write) -> Result<(), CliError> {
    let result = match cli.command {
        Command::Simulate(a) => simulate(a, out),
        Command::Compare(a) => compare(a, out),
        Command::Check(a) => check(a, out),
        Command::Serve(a) => serve(a),
        Command::Replay(a) => replay(a, out),
        Command::Defaults => {
            let text = toml::to_string(&ScenarioConfig::default()).expect("defaults serialise");
            out.write_all(text.as_bytes()).map_err(CliError::Stdout)
        }
    };
    match result {
        Err(CliError::Stdout(e)) if e.kind() == ErrorKind::BrokenPipe => Ok(()),
        other => other,
    }
}
