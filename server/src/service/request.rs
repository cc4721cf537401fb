//! What every layer of the daemon speaks: where a request arrived, a typed failure, and a
//! message to publish. Nothing here knows about worlds or zenoh.

use envopt_protocol::{Body, ErrorCode, Frame};

use crate::sim::SimError;

/// Where a request arrived: the namespace's control key or one world's.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Scope {
    Namespace,
    World(String),
}

impl Scope {
    /// The world id of a world-scoped request, or "" (the header's `world` of namespace replies).
    pub fn world(&self) -> &str {
        match self {
            Scope::World(w) => w,
            Scope::Namespace => "",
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
