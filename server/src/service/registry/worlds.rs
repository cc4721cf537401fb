//! The worlds of one namespace ([`Registry`]), the defaults they are created with, and the
//! names of closed worlds, whose successors continue their episode ids.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use envopt_protocol::{ErrorCode, Mode};

use crate::scenarios::ScenarioConfig;
use crate::service::decentralized::{DEFAULT_DEADLINE, DEFAULT_PERIOD};
use crate::service::limits::Limits;
use crate::service::recording;
use crate::service::request::RequestError;
use crate::service::world_entry::{RecordingPiece, WorldEntry};

/// How long a world outlives its owner's last token by default: three times zenoh's
/// transport lease (10 s), after which zenoh has declared a silent link dead.
pub const DEFAULT_LEASE_GRACE: Duration = Duration::from_secs(30);

/// How worlds are created, unless a create request says otherwise.
#[derive(Clone, Debug)]
pub struct WorldDefaults {
    /// Scenario parameters of worlds created without a config of their own.
    pub scenario: ScenarioConfig,
    pub mode: Mode,
    pub deadline: Duration,
    pub period: Duration,
}

impl Default for WorldDefaults {
    fn default() -> Self {
        Self {
            scenario: ScenarioConfig::default(),
            mode: Mode::Centralized,
            deadline: DEFAULT_DEADLINE,
            period: DEFAULT_PERIOD,
        }
    }
}

/// Episode ids of closed world names: a re-created name continues above them, so that messages
/// meant for the closed world are stale for its successor. At most `capacity` names are kept;
/// a forgotten name's episodes are folded into `floor`, which every new name starts above, so
/// ids stay monotonic per name with bounded memory.
#[derive(Debug, Default)]
pub(super) struct Retired {
    pub(super) last_episode: BTreeMap<String, u64>,
    /// Names in the order they were closed (oldest first), for pruning.
    pub(super) order: VecDeque<String>,
    pub(super) floor: u64,
    /// Names closed because their owner's lease ran out (the owner, the grace, when), kept
    /// as long as the name: a request on one gets `lease_expired` rather than `world_not_found`.
    pub(super) leases: BTreeMap<String, (String, std::time::Duration, std::time::Instant)>,
}

/// Moves the world's ready recording pieces into `out`, as (file name, piece).
fn take_pieces(namespace: &str, e: &mut WorldEntry, out: &mut Vec<(std::path::PathBuf, recording::Piece)>) {
    for p in std::mem::take(&mut e.recording_pieces) {
        let (episode, piece) = match p {
            RecordingPiece::Chunk { episode, chunk, last } => (
                episode,
                recording::Piece::Chunk { frame: Box::new(recording::frame(namespace, e, episode, &chunk)), last },
            ),
            RecordingPiece::Abort { episode } => (episode, recording::Piece::Abort),
        };
        out.push((recording::file_name(namespace, &e.id, episode), piece));
    }
}

impl Retired {
    pub(super) fn insert(&mut self, world: &str, episode: u64, capacity: usize) {
        if self.last_episode.insert(world.to_string(), episode).is_none() {
            self.order.push_back(world.to_string());
        }
        while self.order.len() > capacity {
            if let Some(old) = self.order.pop_front() {
                if let Some(e) = self.last_episode.remove(&old) {
                    self.floor = self.floor.max(e);
                }
                self.leases.remove(&old);
            }
        }
    }

    /// The episode id a (re-)created world starts from; forgets the name.
    pub(super) fn take(&mut self, world: &str) -> u64 {
        self.leases.remove(world);
        match self.last_episode.remove(world) {
            Some(e) => {
                self.order.retain(|w| w != world);
                e.max(self.floor)
            }
            None => self.floor,
        }
    }
}

pub struct Registry {
    pub namespace: String,
    pub worlds: BTreeMap<String, WorldEntry>,
    pub defaults: WorldDefaults,
    pub limits: Limits,
    /// Publish the full state after every step (`serve --no-state` turns it off).
    pub publish_state: bool,
    /// Whether anybody subscribes to a state key of the namespace now (kept by the daemon;
    /// without subscribers the state frames are not even built).
    pub state_wanted: bool,
    /// Agents plus obstacles over all worlds, against `limits.bodies_per_namespace`.
    pub(super) bodies: usize,
    pub(super) retired: Retired,
    /// Set by the daemon when it stops: a long offline navigation in flight gives up.
    pub cancel: Arc<AtomicBool>,
    /// `serve --record`: worlds record their episodes.
    pub record: bool,
    /// Pieces of recordings, (file name, piece), for the daemon to write.
    pub recordings: Vec<(std::path::PathBuf, recording::Piece)>,
    /// Bytes of actions a world gathers before it hands a chunk over (tests make it small).
    pub record_chunk_bytes: usize,
    /// How long a world outlives its owner's last token (see [`Registry::update_leases`]).
    pub lease_grace: Duration,
    /// `--bind-owners`: a `create` for an owner is taken only on that owner's control key
    /// (`envopt/<ns>/owner/<owner>/ctl`), which an ACL binds to a certificate.
    pub bind_owners: bool,
    /// Owners with at least one live token, as last told by [`Registry::update_leases`].
    pub(super) owners_present: BTreeSet<String>,
    /// Worlds closed because their lease ran out, since the daemon started.
    pub expired: u64,
}

impl Registry {
    pub fn new(namespace: &str, defaults: WorldDefaults, limits: Limits) -> Self {
        Self {
            namespace: namespace.into(),
            worlds: BTreeMap::new(),
            defaults,
            limits,
            publish_state: true,
            state_wanted: true,
            bodies: 0,
            retired: Retired::default(),
            cancel: Arc::default(),
            record: false,
            recordings: Vec::new(),
            record_chunk_bytes: recording::CHUNK_BYTES,
            lease_grace: DEFAULT_LEASE_GRACE,
            bind_owners: false,
            owners_present: BTreeSet::new(),
            expired: 0,
        }
    }

    /// Closes a world: its bodies are given back and its name is remembered.
    pub(super) fn close_world(&mut self, w: &str) -> Option<WorldEntry> {
        let mut e = self.worlds.remove(w)?;
        e.abort_recording();
        take_pieces(&self.namespace, &mut e, &mut self.recordings);
        self.bodies -= e.bodies();
        self.retired.insert(w, e.episode, self.limits.worlds_per_namespace);
        Some(e)
    }

    /// Takes the pieces of the world's recordings that are ready.
    pub(super) fn collect_recording(&mut self, world: &str) {
        if let Some(e) = self.worlds.get_mut(world) {
            take_pieces(&self.namespace, e, &mut self.recordings);
        }
    }

    /// Closed world names remembered (at most `limits.worlds_per_namespace`).
    pub fn retired_names(&self) -> usize {
        self.retired.last_episode.len()
    }

    pub(super) fn not_found(&self, world: &str) -> RequestError {
        if let Some((owner, grace, when)) = self.retired.leases.get(world) {
            return RequestError::new(
                ErrorCode::LeaseExpired,
                format!(
                    "world {world:?} in namespace {:?} was closed {:.1} s ago: its owner {owner:?} held no liveliness \
                     token for the lease grace of {} ms (a learner paused longer than that loses its worlds; \
                     raise envopt serve --lease-grace-ms)",
                    self.namespace,
                    when.elapsed().as_secs_f64(),
                    grace.as_millis()
                ),
            );
        }
        RequestError::new(ErrorCode::WorldNotFound, format!("no world {world:?} in namespace {:?}", self.namespace))
    }

    pub(super) fn entry(&mut self, world: &str) -> Result<&mut WorldEntry, RequestError> {
        let e = self.not_found(world);
        self.worlds.get_mut(world).ok_or(e)
    }
}
