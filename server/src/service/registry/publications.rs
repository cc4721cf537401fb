//! What a world publishes after a reset or step: its state, a finished episode's summary, each
//! obstacle's observation (decentralized modes) and rejected actions.

use envopt_protocol::{keys, Array, Body, EpisodeTiming, Event, Frame, Mode};

use super::worlds::Registry;
use crate::service::request::{Publication, RequestError};
use crate::service::world_entry::WorldEntry;

impl Registry {
    /// State (and, when an episode ended, its summary) of a world after a reset or step.
    pub fn after_step(&self, world: &str, finished: Option<envopt_protocol::EpisodeSummary>) -> Vec<Publication> {
        let Some(e) = self.worlds.get(world) else { return Vec::new() };
        let mut out = Vec::new();
        if self.publish_state && self.state_wanted {
            out.push(Publication {
                key: keys::state(&self.namespace, world),
                frame: state_frame(e),
                droppable: true,
                meter: Some(e.meter.clone()),
            });
        }
        if let Some(summary) = finished {
            // The publications part is the publisher's to fill in, when it encodes this message
            // (only it knows when every earlier publication has been put).
            let timing = Some(EpisodeTiming { publications_us: 0.0, publications: 0, ..e.meter.0.timing() });
            out.push(Publication {
                key: keys::episode(&self.namespace, world),
                frame: Frame::new(world, e.episode, e.step_index(), Body::Episode { summary, timing }),
                droppable: false,
                meter: Some(e.meter.clone()),
            });
        }
        out
    }
}

/// The world's state message (published on `…/state`, and the reply to a state request).
pub(super) fn state_frame(e: &WorldEntry) -> Frame {
    let [agents, obstacles] = e.state_arrays();
    Frame::new(&e.id, e.episode, e.step_index(), Body::State {}).with(agents).with(obstacles)
}

/// Every obstacle's observation message after a reset or step (decentralized modes). Each carries
/// the obstacle's `neighbours` (the ids in its slots) and its `listeners`, the inverse relation:
/// the obstacles whose `neighbours` list it, ascending, so that its worker sends its round
/// messages to exactly the workers that wait for them.
pub fn observation_publications(ns: &str, e: &WorldEntry) -> Vec<Publication> {
    let start = std::time::Instant::now();
    let droppable = e.mode == Mode::Realtime;
    let m = e.spec.obstacles as usize;
    let observed: Vec<(Vec<f32>, Vec<u32>)> = (0..m).map(|j| e.local_observation(j)).collect();
    // O(m · slots): i ascending, so every list comes out sorted.
    let mut listeners: Vec<Vec<u32>> = vec![Vec::new(); m];
    for (i, (_, neighbours)) in observed.iter().enumerate() {
        for &j in neighbours.iter().filter(|&&j| (j as usize) < m && j as usize != i) {
            listeners[j as usize].push(i as u32);
        }
    }
    let step = e.step_index();
    let out = observed
        .into_iter()
        .zip(listeners)
        .enumerate()
        .map(|(j, ((row, neighbours), listeners))| Publication {
            key: keys::observation(ns, &e.id, j as u32),
            frame: Frame::new(&e.id, e.episode, step, Body::Observation { obstacle: j as u32 })
                .with(Array::f32("observation", &[row.len() as u32], &row))
                .with(Array::u32("neighbours", &[neighbours.len() as u32], &neighbours))
                .with(Array::u32("listeners", &[listeners.len() as u32], &listeners)),
            droppable,
            meter: Some(e.meter.clone()),
        })
        .collect();
    e.meter.0.observations(start.elapsed());
    out
}

pub(super) fn rejected(ns: &str, world: &str, episode: u64, step: u64, obstacle: u32, e: RequestError) -> Publication {
    Publication {
        key: keys::events(ns, world),
        frame: Frame::new(
            world,
            episode,
            step,
            Body::Event(Event::Rejected { obstacle, code: e.code, message: e.message }),
        ),
        droppable: false,
        meter: None,
    }
}
