//! What a world's episode costs the daemon, by part: simulation, observations, publications.
//!
//! The namespace loop adds the first two as it steps the world; the publisher task adds the
//! third as it encodes and puts the world's publications, on its own task, hence atomics. The
//! episode's summary message carries the meter with it, and the publisher fills in the
//! publications part when it encodes that message: it takes publications in order, so every
//! earlier publication of the episode has been put by then.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use envopt_protocol::EpisodeTiming;

/// Totals of one episode, in nanoseconds.
#[derive(Debug, Default)]
pub struct EpisodeMeter {
    steps: AtomicU64,
    reset_ns: AtomicU64,
    simulation_ns: AtomicU64,
    observations_ns: AtomicU64,
    publications_ns: AtomicU64,
    publications: AtomicU64,
}

fn add(total: &AtomicU64, d: Duration) {
    total.fetch_add(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX), Ordering::Relaxed);
}

fn us(total: &AtomicU64) -> f64 {
    total.load(Ordering::Relaxed) as f64 / 1e3
}

impl EpisodeMeter {
    pub fn reset(&self, d: Duration) {
        add(&self.reset_ns, d);
    }

    /// One scenario step.
    pub fn step(&self, d: Duration) {
        self.steps.fetch_add(1, Ordering::Relaxed);
        add(&self.simulation_ns, d);
    }

    pub fn observations(&self, d: Duration) {
        add(&self.observations_ns, d);
    }

    /// One publication encoded and put.
    pub fn publication(&self, d: Duration) {
        self.publications.fetch_add(1, Ordering::Relaxed);
        add(&self.publications_ns, d);
    }

    /// The totals so far.
    pub fn timing(&self) -> EpisodeTiming {
        EpisodeTiming {
            steps: u32::try_from(self.steps.load(Ordering::Relaxed)).unwrap_or(u32::MAX),
            reset_us: us(&self.reset_ns),
            simulation_us: us(&self.simulation_ns),
            observations_us: us(&self.observations_ns),
            publications_us: us(&self.publications_ns),
            publications: self.publications.load(Ordering::Relaxed),
        }
    }
}

/// A publication's episode meter: equal when it is the same meter (publications compare equal
/// by what they say, not by what they have cost so far).
#[derive(Clone, Debug, Default)]
pub struct Meter(pub Arc<EpisodeMeter>);

impl PartialEq for Meter {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}
