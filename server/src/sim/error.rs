//! Typed errors of the simulation core.

use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum SimError {
    #[error("expected {expected} obstacle actions, got {got}")]
    ActionCount { expected: usize, got: usize },
    #[error("invalid action for obstacle {obstacle}: {reason}")]
    InvalidAction { obstacle: usize, reason: String },
    #[error("invalid configuration: {field}: {reason}")]
    Config { field: String, reason: String },
    #[error("episode is over: call reset first")]
    EpisodeOver,
}

impl SimError {
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        SimError::Config { field: field.into(), reason: reason.into() }
    }
}
