//! Typed errors.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Why bytes could not be decoded into a frame.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum DecodeError {
    #[error("frame too short: {0} bytes")]
    TooShort(usize),
    #[error("bad magic bytes {0:?} (expected \"EO\")")]
    BadMagic([u8; 2]),
    #[error("protocol version mismatch: peer speaks {peer}, this side speaks {ours}")]
    VersionMismatch { peer: u16, ours: u16 },
    #[error("frame of {0} bytes exceeds the limit")]
    TooLarge(usize),
    #[error("header length {declared} exceeds the frame ({available} bytes left)")]
    HeaderOutOfBounds { declared: usize, available: usize },
    #[error("header is not valid JSON for this protocol: {0}")]
    Header(String),
    #[error("array {name:?}: {reason}")]
    Array { name: String, reason: String },
    #[error("missing array {0:?}")]
    MissingArray(String),
}

/// Why a key-expression id was refused.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum KeyError {
    #[error("{what} id is empty")]
    Empty { what: &'static str },
    #[error("{what} id {id:?} is longer than {max} characters")]
    TooLong { what: &'static str, id: String, max: usize },
    #[error("{what} id {id:?} contains {ch:?}; allowed are ASCII letters, digits, '-', '_' and '.'")]
    BadChar { what: &'static str, id: String, ch: char },
    #[error("{what} id {id:?} is reserved")]
    Reserved { what: &'static str, id: String },
}

/// Error codes carried by [`crate::Body::Error`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// The frame could not be decoded (malformed, truncated, oversized).
    Malformed,
    /// The peer speaks another protocol version.
    VersionMismatch,
    /// A request the daemon does not serve at this key, or a reply kind sent as a request.
    UnexpectedMessage,
    /// No world with that id.
    WorldNotFound,
    /// The world was closed because its owner held no liveliness token for the lease grace
    /// (`envopt serve --lease-grace-ms`); the message names the owner and the grace.
    LeaseExpired,
    /// A world with that id exists already.
    WorldExists,
    /// Bad ids, bad scenario config.
    InvalidRequest,
    /// Actions with the wrong shape, NaN, ±inf or out of range.
    InvalidAction,
    /// Step before reset, or after the episode ended.
    NotReady,
    /// Stale, duplicate or future step index or episode id.
    StaleMessage,
    /// The daemon is shutting down.
    ShuttingDown,
    /// The daemon's request queue is full; retry later.
    Overloaded,
    /// The reply would exceed the frame limits (use smaller batches).
    TooLarge,
    /// The request goes beyond one of the daemon's limits (`envopt serve --help`); the message
    /// names the limit, its value and what was asked.
    LimitExceeded,
    /// Anything else (a bug): the message says what.
    Internal,
}
