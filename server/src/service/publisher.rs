//! The publisher task's side of a publication: encoding, the put, and the episode meter.
//!
//! Observations and states go out every step on the same keys, so they are put through zenoh
//! publishers declared once per key and kept (`bench scale -- puts`: 2.6 µs a put against
//! 3.9 µs through `Session::put` with the key string, 1 000 keys of 600 bytes). A publisher
//! unused for [`IDLE`] is undeclared, so closed worlds do not keep theirs.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use envopt_protocol::{encode, Body};
use tracing::warn;
use zenoh::qos::{CongestionControl, Priority};

use super::request::Publication;

/// How long a declared publisher may go unused before it is undeclared.
const IDLE: Duration = Duration::from_secs(60);
/// Puts between two sweeps for idle publishers.
const SWEEP_EVERY: u64 = 10_000;

/// The publishers declared so far, by key and congestion behaviour, with their last use.
#[derive(Default)]
pub(super) struct Publishers {
    declared: HashMap<(String, bool), (zenoh::pubsub::Publisher<'static>, Instant)>,
    puts: u64,
}

impl Publishers {
    /// Encodes `p` and puts it; adds the cost to its episode meter, or, for an episode's
    /// summary, completes its timing first (every earlier publication of the episode has been
    /// put: the task takes them in order).
    pub(super) async fn publish(&mut self, session: &zenoh::Session, mut p: Publication) {
        let start = Instant::now();
        let summary = match (&mut p.frame.header.body, &p.meter) {
            (Body::Episode { timing, .. }, Some(meter)) => {
                *timing = Some(meter.0.timing());
                true
            }
            _ => false,
        };
        let bytes = encode(&p.frame);
        let (congestion, priority) = if p.droppable {
            (CongestionControl::Drop, Priority::DataLow)
        } else {
            (CongestionControl::Block, Priority::default())
        };
        let result = if matches!(p.frame.header.body, Body::Observation { .. } | Body::State {}) {
            self.sweep(start);
            let slot = (p.key.clone(), p.droppable);
            if !self.declared.contains_key(&slot) {
                match session.declare_publisher(p.key.clone()).congestion_control(congestion).priority(priority).await {
                    Ok(publisher) => {
                        self.declared.insert(slot.clone(), (publisher, start));
                    }
                    Err(e) => warn!(key = %p.key, error = %e, "publisher not declared"),
                }
            }
            match self.declared.get_mut(&slot) {
                Some((publisher, used)) => {
                    *used = start;
                    publisher.put(bytes).await
                }
                None => session.put(&p.key, bytes).congestion_control(congestion).priority(priority).await,
            }
        } else {
            session.put(&p.key, bytes).congestion_control(congestion).priority(priority).await
        };
        if let Err(e) = result {
            warn!(key = %p.key, error = %e, "publish failed");
        }
        if let Some(meter) = p.meter.as_ref().filter(|_| !summary) {
            meter.0.publication(start.elapsed());
        }
    }

    /// Every [`SWEEP_EVERY`] puts, undeclares the publishers idle for [`IDLE`].
    fn sweep(&mut self, now: Instant) {
        self.puts += 1;
        if self.puts % SWEEP_EVERY == 0 {
            self.declared.retain(|_, (_, used)| now.duration_since(*used) < IDLE);
        }
    }
}
