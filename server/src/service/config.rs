//! How the daemon runs ([`ServeConfig`]) and the zenoh configuration it makes of it.

use std::time::Duration;

use crate::scenarios::ScenarioConfig;

use super::decentralized;
use super::limits::Limits;
use super::registry::worlds::DEFAULT_LEASE_GRACE;

/// How the daemon runs.
#[derive(Clone, Debug)]
pub struct ServeConfig {
    /// Endpoints to listen on; empty: the `zenoh_file`'s, else `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// `--zenoh-config FILE`: a zenoh configuration (JSON5, zenoh's own format) that the
    /// flags complete: TLS, access control, further endpoints. See [`zenoh_config`].
    pub zenoh_file: Option<std::path::PathBuf>,
    /// Endpoints of an existing zenoh network to join (peer mode); empty: be the router.
    pub connect: Vec<String>,
    /// Namespaces served (default: `default`).
    pub namespaces: Vec<String>,
    /// Multicast scouting (default: off).
    pub multicast: bool,
    /// Scenario defaults for created worlds.
    pub defaults: ScenarioConfig,
    /// Mode of worlds created without one.
    pub default_mode: envopt_protocol::Mode,
    /// Lockstep deadline (default: 500 ms).
    pub deadline: Duration,
    /// Realtime period (default: 50 ms).
    pub period: Duration,
    /// How long a world outlives the last liveliness token of its owner (default: 30 s).
    pub lease_grace: Duration,
    /// Publish every world's state after every step (default: true).
    pub publish_state: bool,
    /// Let zenoh hand large messages to same-host peers through shared memory (default: true).
    pub shared_memory: bool,
    /// What one client may ask (default: see [`Limits`]).
    pub limits: Limits,
    /// `--record DIR`: one file per finished episode (see [`recording`]).
    pub record: Option<std::path::PathBuf>,
    /// `--record-max-bytes`: the recordings this daemon keeps in `record`, at most (the oldest
    /// are removed first; `None`: no bound).
    pub record_max_bytes: Option<u64>,
    /// `--bind-owners`: a `create` for an owner only on that owner's key (default: false).
    pub bind_owners: bool,
}

impl Default for ServeConfig {
    fn default() -> Self {
        Self {
            listen: vec![DEFAULT_LISTEN.into()],
            zenoh_file: None,
            connect: Vec::new(),
            namespaces: vec!["default".into()],
            multicast: false,
            defaults: ScenarioConfig::default(),
            default_mode: envopt_protocol::Mode::Centralized,
            deadline: decentralized::DEFAULT_DEADLINE,
            period: decentralized::DEFAULT_PERIOD,
            lease_grace: DEFAULT_LEASE_GRACE,
            publish_state: true,
            shared_memory: true,
            limits: Limits::default(),
            record: None,
            record_max_bytes: None,
            bind_owners: false,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
}

pub(super) fn zerr(e: impl std::fmt::Display) -> ServeError {
    ServeError::Zenoh(user_message(&e))
}

/// Where the daemon listens when neither `--listen` nor the zenoh file says.
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

/// The zenoh configuration of the daemon.
///
/// With a `zenoh_file` the file is the base, so TLS, access control, timeouts and anything
/// else zenoh documents are set the way zenoh documents them. Then the daemon sets what it
/// needs whatever the file says: its mode (router, or peer with `--connect`), multicast
/// scouting (`--multicast`), shared memory and the largest message. `--listen` and
/// `--connect` replace the file's endpoints when given; the daemon listens on
/// `tcp/127.0.0.1:7447` only when neither the flags nor the file list any.
pub fn zenoh_config(c: &ServeConfig) -> Result<zenoh::Config, ServeError> {
    for e in &c.listen {
        check_endpoint("--listen", e)?;
    }
    for e in &c.connect {
        check_endpoint("--connect", e)?;
    }
    let mut z = match &c.zenoh_file {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| ServeError::Config(format!("--zenoh-config {}: {}", path.display(), user_message(&e))))?,
        None => zenoh::Config::default(),
    };
    let json = |v: &[String]| serde_json::to_string(v).expect("strings serialise");
    let set = |z: &mut zenoh::Config, k: &str, v: &str| {
        z.insert_json5(k, v).map_err(|e| ServeError::Config(format!("{k}: {}", user_message(&e))))
    };
    set(&mut z, "mode", if c.connect.is_empty() { "\"router\"" } else { "\"peer\"" })?;
    if !c.listen.is_empty() {
        set(&mut z, "listen/endpoints", &json(&c.listen))?;
    } else if !sets_endpoints(&z, "listen/endpoints") {
        set(&mut z, "listen/endpoints", &json(&[DEFAULT_LISTEN.to_string()]))?;
    }
    if !c.connect.is_empty() {
        set(&mut z, "connect/endpoints", &json(&c.connect))?;
    }
    set(&mut z, "scouting/multicast/enabled", if c.multicast { "true" } else { "false" })?;
    set(&mut z, "transport/shared_memory/enabled", if c.shared_memory { "true" } else { "false" })?;
    // zenoh reassembles fragmented messages up to 1 GiB by default; no valid frame is larger
    // than the protocol's limit, so nothing larger is let into the daemon's memory.
    let max_message = envopt_protocol::MAX_FRAME_BYTES.max(c.limits.request_bytes) + (64 << 10);
    set(&mut z, "transport/link/rx/max_message_size", &max_message.to_string())?;
    Ok(z)
}

/// Whether `key` of `z` lists endpoints other than zenoh's defaults (which, for a router, are
/// every interface on port 7447: never listened on unless asked for).
fn sets_endpoints(z: &zenoh::Config, key: &str) -> bool {
    let value =
        |c: &zenoh::Config| c.get_json(key).ok().and_then(|v| serde_json::from_str::<serde_json::Value>(&v).ok());
    fn any(v: &serde_json::Value) -> bool {
        match v {
            serde_json::Value::Array(a) => !a.is_empty(),
            serde_json::Value::Object(m) => m.values().any(any),
            serde_json::Value::String(_) => true,
            _ => false,
        }
    }
    let v = value(z);
    v.as_ref().is_some_and(any) && v != value(&zenoh::Config::default())
}

/// A zenoh error's message without the Rust source location zenoh appends (" at /…/x.rs:12.").
pub fn user_message(e: &dyn std::fmt::Display) -> String {
    let s = e.to_string();
    let cut = s.find(" at /").or_else(|| s.find(" at C:")).filter(|&i| s[i..].contains(".rs:"));
    cut.map_or(s.clone(), |i| s[..i].to_string()).trim_end_matches('.').trim().to_string()
}

/// This build carries zenoh's TCP and TLS transports: endpoints are `tcp/<host>:<port>` or
/// `tls/<host>:<port>`.
fn check_endpoint(field: &str, e: &str) -> Result<(), ServeError> {
    let bad = |why: &str| {
        ServeError::Config(format!(
            "{field} {e:?}: {why} (expected tcp/<host>:<port> or tls/<host>:<port>, e.g. tcp/127.0.0.1:7447)"
        ))
    };
    let addr = e
        .strip_prefix("tcp/")
        .or_else(|| e.strip_prefix("tls/"))
        .ok_or_else(|| bad("only the tcp and tls transports are built in"))?;
    let addr = addr.split(['#', '?']).next().unwrap_or(addr);
    let (host, port) = addr.rsplit_once(':').ok_or_else(|| bad("no port"))?;
    if host.is_empty() || port.parse::<u16>().is_err() {
        return Err(bad("bad host or port"));
    }
    Ok(())
}
