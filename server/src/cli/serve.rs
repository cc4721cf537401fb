//! `envopt serve`: the daemon's flags, its limits among them, turned into a [`ServeConfig`](crate::service::ServeConfig).

use std::path::PathBuf;

use clap::Args;

use super::error::CliError;
use super::scenario_args::read_config;
use crate::service::Limits;
use crate::sim::SimError;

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
    /// Keep the recordings this daemon writes within this many bytes: the oldest are removed
    /// first, and one that alone would go beyond is dropped (logged and counted). Default: no
    /// bound.
    #[arg(long, value_name = "BYTES", requires = "record")]
    pub record_max_bytes: Option<u64>,
    /// Take a `create` naming an owner only on that owner's key, `envopt/<ns>/owner/<owner>/ctl`.
    /// With the ACL of `python -m envopt.acl`, which lets a certificate query and declare only
    /// its own common name's owner keys, an owner is then its certificate.
    #[arg(long)]
    pub bind_owners: bool,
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
    /// Owner liveliness tokens tracked per namespace (beyond, new ones are ignored and logged).
    #[arg(long, default_value_t = Limits::default().owner_tokens)]
    pub max_owner_tokens: usize,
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
            ("--max-owner-tokens", self.max_owner_tokens as u64),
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
            owner_tokens: self.max_owner_tokens,
        })
    }
}

/// Runs `envopt serve` until SIGINT or SIGTERM.
pub fn run(a: ServeArgs) -> Result<(), CliError> {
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
        record_max_bytes: a.record_max_bytes,
        bind_owners: a.bind_owners,
    };
    crate::service::run_blocking(config).map(|_| ()).map_err(|e| match e {
        crate::service::ServeError::Config(m) => CliError::Input(SimError::config("serve", m)),
        other => CliError::Serve(other.to_string()),
    })
}
