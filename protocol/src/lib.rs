//! envopt's wire protocol: pure data and codec, usable from any program (no zenoh, no
//! simulation).
//!
//! # Layout
//! - [`message`]: the messages ([`Body`]) and their common [`Header`] (protocol version, world
//!   id, episode id, step index).
//! - [`codec`]: the frame format — a fixed prefix, a JSON header, then little-endian numeric
//!   arrays that Python reads with `numpy.frombuffer` (see `protocol/README.md`).
//! - [`keys`]: key-expression builders and id validation.
//! - [`requests`]: constructors for the messages clients send.
//! - [`step_reply`]: the step reply's arrays, written and read without per-world JSON.
//! - [`error`]: typed decode and validation errors, and the error codes sent on the wire.

pub mod codec;
pub mod error;
pub mod keys;
pub mod message;
pub mod requests;
pub mod step_reply;

pub use codec::{decode, encode, Array, ArrayLayout, Frame, FrameWriter, MAX_FRAME_BYTES, MAX_HEADER_BYTES};
pub use error::{DecodeError, ErrorCode, KeyError};
pub use message::*;

/// Version of this protocol; peers with another version are refused with both versions named.
/// 2: step replies carry every world's outcome as arrays (`step_reply`); specs carry the offline
/// grid (`grid`); arrays may be u64.
pub const PROTOCOL_VERSION: u16 = 2;
