//! What every layer of the daemon speaks: where a request arrived, a typed failure, and a
//! message to publish. Nothing here knows about worlds or zenoh.

use envopt_protocol::{decode, encode, Body, DecodeError, ErrorCode, Frame};

use crate::sim::SimError;

/// Where a request arrived: the namespace's control key or one world's.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Scope {
    Namespace,
    World(String),
    /// The namespace's requests sent on `envopt/<ns>/owner/<owner>/ctl`: as `owner`.
    Owner(String),
}

impl Scope {
    /// The world id of a world-scoped request, or "" (the header's `world` of namespace replies).
    pub fn world(&self) -> &str {
        match self {
            Scope::World(w) => w,
            Scope::Namespace | Scope::Owner(_) => "",
        }
    }
}

/// A message to publish after replying.
#[derive(Clone, Debug, PartialEq)]
pub struct Publication {
    pub key: String,
    pub frame: Frame,
    /// Monitoring data (state, realtime observations) may be dropped under congestion; the rest
    /// may not.
    pub droppable: bool,
    /// The episode meter its encoding and put are added to (observations and states), or, for
    /// an episode summary, whose totals it carries (see [`timing`](super::timing)).
    pub meter: Option<super::timing::Meter>,
}

/// A reply, encoded: its bytes, and what the daemon logs and counts about it.
#[derive(Clone, Debug, PartialEq)]
pub struct Reply {
    pub world: String,
    pub episode: u64,
    pub step: u64,
    /// Set for error replies.
    pub error: Option<RequestError>,
    pub bytes: Vec<u8>,
}

impl Reply {
    /// A reply whose bytes were written directly (step replies).
    pub fn encoded(world: &str, episode: u64, step: u64, bytes: Vec<u8>) -> Self {
        Self { world: world.into(), episode, step, error: None, bytes }
    }

    /// The reply decoded again (tests, tools).
    pub fn frame(&self) -> Result<Frame, DecodeError> {
        decode(&self.bytes)
    }
}

impl From<Frame> for Reply {
    fn from(f: Frame) -> Self {
        let error = match &f.header.body {
            Body::Error { code, message } => Some(RequestError::new(*code, message.clone())),
            _ => None,
        };
        let bytes = encode(&f);
        let h = f.header;
        Self { world: h.world, episode: h.episode, step: h.step, error, bytes }
    }
}

/// A typed failure of a request, sent back as an error reply.
#[derive(Debug, Clone, PartialEq)]
pub struct RequestError {
    pub code: ErrorCode,
    pub message: String,
}

impl RequestError {
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        Self { code, message: message.into() }
    }

    /// The error reply for a request on `world` ("" at the namespace key).
    pub fn frame(self, world: &str, episode: u64, step: u64) -> Frame {
        Frame::new(world, episode, step, Body::Error { code: self.code, message: self.message })
    }
}

impl From<SimError> for RequestError {
    fn from(e: SimError) -> Self {
        let code = match &e {
            SimError::ActionCount { .. } | SimError::InvalidAction { .. } => ErrorCode::InvalidAction,
            SimError::Config { .. } => ErrorCode::InvalidRequest,
            SimError::EpisodeOver => ErrorCode::NotReady,
        };
        RequestError::new(code, e.to_string())
    }
}
