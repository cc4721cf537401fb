//! The messages. A [`Frame`](crate::Frame) is a [`Header`] (common fields + one [`Body`]) and
//! named numeric arrays; which arrays a body comes with is listed on each variant.

use serde::{Deserialize, Serialize};

use crate::error::ErrorCode;

/// Fields every message carries. For namespace-level messages (hello, create, batched step)
/// `world` is empty and the body names the worlds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Header {
    /// Protocol version of the sender (also in the frame prefix).
    pub v: u16,
    pub world: String,
    /// Episode id: incremented by every reset of the world (0 before the first).
    pub episode: u64,
    /// Step index within the episode.
    pub step: u64,
    pub body: Body,
}

/// How a world is driven.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Actions arrive in step requests on the control key (learners).
    #[default]
    Centralized,
    /// Each obstacle's action arrives on its own key; the world steps when all have arrived
    /// or the deadline passed.
    Lockstep,
    /// Each obstacle's action arrives on its own key; the world steps at a fixed rate, the
    /// latest action wins.
    Realtime,
}

/// One world within a batched request.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldRef {
    pub world: String,
    pub episode: u64,
    /// The step index the actions answer (the world's current step).
    pub step: u64,
}

/// What one world's step produced, as [`step_reply::outcomes`](crate::step_reply::outcomes)
/// decodes it from a step reply's arrays (its observation rows and rewards stay in the reply's
/// arrays). Not itself a wire type: the reply carries these values as arrays.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WorldOutcome {
    pub episode: u64,
    /// Step index after the step.
    pub step: u64,
    pub terminated: bool,
    pub truncated: bool,
    pub info: StepInfo,
}

/// Per-step diagnostics of one world.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepInfo {
    /// Obstacles whose move was stopped by contact.
    pub blocked: Vec<u32>,
    pub agent_agent_overlaps: u32,
    pub agent_obstacle_overlaps: u32,
    /// Agents that arrived in this step.
    pub arrived: Vec<u32>,
    /// Present when the episode ended in this step.
    pub episode: Option<EpisodeSummary>,
    /// FNV-1a hash of the exact (f64) world state after the step: two runs are bit-identical
    /// when their hashes are.
    pub state_hash: u64,
}

/// An episode that ended in a step: `index` is the world's position in the step request.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FinishedEpisode {
    pub index: u32,
    pub summary: EpisodeSummary,
}

/// Metrics of a finished episode.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EpisodeSummary {
    pub seed: u64,
    pub success_rate: f64,
    pub spl: f64,
    pub pct_speed: f64,
    pub agent_collisions: u64,
    pub agent_obstacle_collisions: u64,
    pub obstacle_collisions: u64,
    pub obstacle_travel: f64,
    pub steps: u32,
    /// Decentralized modes: per obstacle, the steps at which it had no action of its own (its
    /// worker missed the lockstep deadline, or answered after the realtime tick). Empty for
    /// centralized worlds.
    pub defaulted: Vec<u32>,
}

/// Element type of an array.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DType {
    F32,
    U8,
    U32,
    U64,
}

impl DType {
    pub fn size(self) -> usize {
        match self {
            DType::F32 | DType::U32 => 4,
            DType::U64 => 8,
            DType::U8 => 1,
        }
    }
}

/// Shape, type and bounds of observations or actions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpaceSpec {
    /// Rows per world (one per obstacle online; one offline, for the obstacle whose turn it is).
    pub rows: u32,
    /// Values per row.
    pub width: u32,
    pub dtype: DType,
    /// Per-value bounds; `None` (JSON null) when unbounded (JSON has no infinities).
    pub low: Option<f32>,
    pub high: Option<f32>,
    /// Discrete actions: number of choices (the row holds the index as f32). `None`: continuous.
    pub discrete: Option<u32>,
}

/// What a world looks like to a learner.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Spec {
    pub scenario: String,
    pub mode: Mode,
    pub agents: u32,
    pub obstacles: u32,
    pub observation: SpaceSpec,
    pub action: SpaceSpec,
    pub max_steps: u32,
    pub time_step: f64,
    pub communication_radius: f64,
    /// Padded list sizes of the online observation (see the server's observation layout).
    pub max_observed_agents: u32,
    pub max_observed_obstacles: u32,
    /// World bounds [x min, y min, x max, y max] (m), for renderers.
    pub bounds: [f64; 4],
    /// The offline scenario's design grid; `None` (null) online.
    pub grid: Option<GridSpec>,
    /// Online `scale`: copies ("tiles") of the base arena side by side along x, each with its
    /// own agents (`agents / scale` of them, contiguous ids) and obstacles (`obstacles / scale`,
    /// contiguous ids). Absent: 1 (and a spec with scale 1 is encoded as before it existed).
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub scale: u32,
    /// Size [width, height] (m) of one tile when `scale` > 1: tile t spans
    /// x ∈ [bounds[0] + t·width, bounds[0] + (t+1)·width]. Absent with scale 1 (the tile is
    /// `bounds`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tile: Option<[f64; 2]>,
}

fn one() -> u32 {
    1
}

fn is_one(v: &u32) -> bool {
    *v == 1
}

/// What the daemon spent on a world's episode, by part, in µs (totals over the episode; the
/// per-step cost is a total divided by `steps`). Sent with the episode's summary on
/// `…/episode`; absent from peers that do not measure.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EpisodeTiming {
    /// Steps of the episode.
    pub steps: u32,
    /// Building the world at the reset that began the episode (placement).
    pub reset_us: f64,
    /// The scenario's steps (actuators, planning, integration, contacts, rewards).
    pub simulation_us: f64,
    /// Building observations: centralized, the observation rows after the reset and every step;
    /// decentralized, every obstacle's observation message (row, neighbours, listeners) after
    /// the reset and every step but the last (one set per step).
    pub observations_us: f64,
    /// Encoding and putting the world's publications (decentralized observations and states;
    /// not the replies to requests), up to this message.
    pub publications_us: f64,
    /// Publications put, up to this message.
    pub publications: u64,
}

/// The offline scenario's design phase: the observation is `planes × height × width` values
/// (plane-major, then rows of the grid), and design turn `k` moves obstacle
/// `turn_order[k mod turn_order.len()]`, for `turns` turns in all.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridSpec {
    pub width: u32,
    pub height: u32,
    /// Observation planes: 0 obstacles, 1 agent starts, 2 goals, 3 the obstacle whose turn it
    /// is, then per agent i its start (4 + 2i) and its goal (5 + 2i): 4 + 2 × agents.
    pub planes: u32,
    /// Edge length of a cell (m).
    pub cell_size: f64,
    pub rounds: u32,
    /// Design turns of an episode (`rounds × obstacles`); the navigation follows the last.
    pub turns: u32,
    /// Obstacle moved by each turn of a round.
    pub turn_order: Vec<u32>,
    /// Whether plane `4 + 2 × agents`, the last, holds each cell's corridor contacts: how many
    /// agents' start-goal corridors meet it (`planes` counts it). Absent: false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub corridor_plane: bool,
}

/// Why an action was rejected or replaced (decentralized mode), published on `…/events`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case", deny_unknown_fields)]
pub enum Event {
    Rejected { obstacle: u32, code: ErrorCode, message: String },
    TimedOut { obstacles: Vec<u32>, default_action: String },
}

/// Every message. Arrays that come with a body are named in its doc.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Body {
    /// Version and capability handshake (namespace ctl).
    Hello {
        client: String,
        capabilities: Vec<String>,
    },
    HelloReply {
        daemon: String,
        capabilities: Vec<String>,
        namespace: String,
        worlds: Vec<String>,
        /// The largest request the daemon takes (`--max-request-bytes`): clients refuse a larger
        /// one before sending it, with the daemon's own `limit_exceeded` message. Absent from
        /// daemons before it (0: unknown).
        #[serde(default)]
        max_request_bytes: u64,
    },
    /// Create a world (namespace ctl). `config` is TOML text as for `envopt --config`.
    Create {
        world: String,
        scenario: String,
        #[serde(default)]
        config: Option<String>,
        /// `None`: the daemon's default mode.
        #[serde(default)]
        mode: Option<Mode>,
        /// Lockstep deadline (ms) before the default action is applied.
        #[serde(default)]
        deadline_ms: Option<u64>,
        /// Realtime step period (ms).
        #[serde(default)]
        period_ms: Option<u64>,
        /// The lease holder: the world lives while a liveliness token
        /// `envopt/<ns>/owner/<owner>/<session>` exists (see `keys::owner_token`), and is
        /// closed a grace period after the last one is gone. `None`: no lease, the world
        /// lives until it is closed.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        owner: Option<String>,
    },
    Created {
        spec: Spec,
    },
    /// Start an episode (world ctl). Reply: `ResetReply` with array `observations`.
    Reset {
        seed: u64,
    },
    /// Arrays: `observations` f32 [rows, width].
    ResetReply {
        spec: Spec,
    },
    /// Step worlds (world ctl: one; namespace ctl: many, batched). Arrays: `actions` f32
    /// [Σ action rows, action width], worlds in the order listed.
    Step {
        worlds: Vec<WorldRef>,
    },
    /// The listed worlds' outcomes, as arrays in the order of the request (see
    /// [`step_reply`](crate::step_reply)); `finished` lists the episodes that ended.
    StepReply {
        finished: Vec<FinishedEpisode>,
    },
    Spec {},
    SpecReply {
        spec: Spec,
    },
    Close {},
    Closed {},
    /// List the namespace's worlds.
    List {},
    ListReply {
        worlds: Vec<String>,
    },
    Error {
        code: ErrorCode,
        message: String,
    },
    /// One obstacle's local observation (decentralized). Arrays: `observation` f32 [width],
    /// `neighbours` u32 [max observed obstacles]: the ids of the obstacles in the observation's
    /// obstacle slots, in slot order, `u32::MAX` in empty slots (what a worker needs to combine
    /// its neighbours' messages; empty offline); `listeners` u32 [n]: the inverse relation, the
    /// ids of the obstacles whose `neighbours` list this one, ascending, no padding (the workers
    /// it sends its round messages to, on `…/msg/<listener>/<obstacle>/<layer>`; empty offline).
    Observation {
        obstacle: u32,
    },
    /// One obstacle's action for step `header.step` (decentralized). Arrays: `action` f32 [width].
    Action {
        obstacle: u32,
    },
    /// One obstacle's hidden state for communication round `layer` (1..K−1) of the decision at
    /// `header.step`, put by its worker once per listener `i` on `…/msg/<i>/<obstacle>/<layer>`
    /// (receiver, sender, round), for the workers whose observations list it (K-layer GNN
    /// without a central process; the daemon only routes it). Arrays: `hidden` f32 [hidden
    /// width], `position` f32 [2] (the obstacle's centre, as in its observation).
    Message {
        obstacle: u32,
        layer: u32,
    },
    /// A finished episode, and what the daemon spent on it (absent: not measured).
    Episode {
        summary: EpisodeSummary,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        timing: Option<EpisodeTiming>,
    },
    /// Full world state. Arrays: `agents` f32 [n, 7] (x, y, vx, vy, radius, goal x, goal y),
    /// `obstacles` f32 [m, 6] (x, y, vx, vy, half width, half height).
    State {},
    Event(Event),
    /// A recorded episode: a file written by `envopt serve --record`, read by `envopt replay`
    /// (never sent on the wire). `config` is the world's whole scenario config as TOML; the header
    /// carries the world and episode. Arrays: `actions` f32 [steps, rows, width], every action
    /// the world applied (defaults included), and `state_hash` u64 [steps], the world's state
    /// hash after each.
    Recording {
        scenario: String,
        config: String,
        seed: u64,
        mode: Mode,
        namespace: String,
    },
}

impl Body {
    /// The `kind` tag, for logs and errors.
    pub fn kind(&self) -> &'static str {
        match self {
            Body::Hello { .. } => "hello",
            Body::HelloReply { .. } => "hello_reply",
            Body::Create { .. } => "create",
            Body::Created { .. } => "created",
            Body::Reset { .. } => "reset",
            Body::ResetReply { .. } => "reset_reply",
            Body::Step { .. } => "step",
            Body::StepReply { .. } => "step_reply",
            Body::Spec {} => "spec",
            Body::SpecReply { .. } => "spec_reply",
            Body::Close {} => "close",
            Body::Closed {} => "closed",
            Body::List {} => "list",
            Body::ListReply { .. } => "list_reply",
            Body::Error { .. } => "error",
            Body::Observation { .. } => "observation",
            Body::Action { .. } => "action",
            Body::Message { .. } => "message",
            Body::Episode { .. } => "episode",
            Body::State {} => "state",
            Body::Event(_) => "event",
            Body::Recording { .. } => "recording",
        }
    }
}
