//! Decentralized modes: every obstacle's policy runs as its own process, reads its observation
//! on `…/obs/<obstacle>` and answers on `…/act/<obstacle>`, tagged with the step it answers.
//!
//! - `lockstep`: the world steps when every obstacle's action for the current step has arrived,
//!   or when the deadline passes; missing obstacles then get the **default action, a zero desired
//!   velocity** (the obstacle brakes within its acceleration limit), and the step is reported
//!   with those obstacles in `timed_out` and a `timed_out` event.
//! - `realtime`: the world steps every `period`; each obstacle's latest action wins (zero until
//!   its first action), so a second action for the same step replaces the first.
//!
//! Stale (an older step or episode), duplicate (lockstep: a second action for the same step),
//! future, unknown-obstacle and out-of-range actions are rejected with a `rejected` event on
//! `…/events`; the world's state is untouched.

use std::time::{Duration, Instant};

use envopt_protocol::{keys, Array, Body, ErrorCode, Event, Frame, Mode};

use super::registry::{Publication, Registry};
use super::world_entry::{RequestError, WorldEntry};
use crate::scenarios::Action;
use crate::sim::Vec2;

/// Default lockstep deadline.
pub const DEFAULT_DEADLINE: Duration = Duration::from_millis(500);
/// Default realtime period.
pub const DEFAULT_PERIOD: Duration = Duration::from_millis(50);

/// Bookkeeping of a world in a decentralized mode.
#[derive(Clone, Debug)]
pub struct Decentral {
    pub mode: Mode,
    pub deadline: Duration,
    pub period: Duration,
    /// Lockstep: actions received for the current step.
    pub pending: Vec<Option<Vec2>>,
    /// Realtime: the latest action of each obstacle, and the step it answered.
    pub latest: Vec<(Vec2, Option<u64>)>,
    /// When the world steps next without waiting any longer (lockstep deadline or realtime tick).
    pub due: Option<Instant>,
}

impl Decentral {
    pub fn new(mode: Mode, obstacles: usize, deadline: Duration, period: Duration) -> Self {
        Self {
            mode,
            deadline,
            period,
            pending: vec![None; obstacles],
            latest: vec![(Vec2::zeros(), None); obstacles],
            due: None,
        }
    }

    /// Called after a reset or a step: arms the deadline or the next tick.
    pub fn arm(&mut self, now: Instant, episode_over: bool) {
        self.pending.iter_mut().for_each(|p| *p = None);
        self.due = if episode_over {
            None
        } else {
            Some(now + if self.mode == Mode::Lockstep { self.deadline } else { self.period })
        };
    }
}

/// One obstacle's observation messages after a reset or step.
pub fn observation_publications(ns: &str, e: &WorldEntry) -> Vec<Publication> {
    let droppable = e.mode == Mode::Realtime;
    (0..e.spec.obstacles)
        .map(|j| {
            let row = e.observation_row(j as usize);
            Publication {
                key: keys::observation(ns, &e.id, j),
                frame: Frame::new(&e.id, e.episode, e.step_index(), Body::Observation { obstacle: j })
                    .with(Array::f32("observation", &[row.len() as u32], &row)),
                droppable,
            }
        })
        .collect()
}

fn rejected(ns: &str, world: &str, episode: u64, step: u64, obstacle: u32, e: RequestError) -> Publication {
    Publication {
        key: keys::events(ns, world),
        frame: Frame::new(
            world,
            episode,
            step,
            Body::Event(Event::Rejected { obstacle, code: e.code, message: e.message }),
        ),
        droppable: false,
    }
}

impl Registry {
    /// Handles one action sample on `…/<world>/act/<obstacle>`; returns what to publish (a
    /// rejection, or the results of a lockstep step that this action completed).
    pub fn on_action(&mut self, world: &str, key_obstacle: &str, payload: &[u8], now: Instant) -> Vec<Publication> {
        let ns = self.namespace.clone();
        let Some(e) = self.worlds.get_mut(world) else {
            return Vec::new(); // Not ours (or closed): nobody to tell but the log.
        };
        let (episode, step) = (e.episode, e.step_index());
        let reject = |obstacle: u32, code: ErrorCode, msg: String| {
            vec![rejected(&ns, world, episode, step, obstacle, RequestError::new(code, msg))]
        };
        let key_obstacle: u32 = match key_obstacle.parse() {
            Ok(j) => j,
            Err(_) => {
                return reject(
                    u32::MAX,
                    ErrorCode::InvalidRequest,
                    format!("obstacle {key_obstacle:?} in the key is not a number"),
                )
            }
        };
        let Some(dc) = e.decentral.as_ref() else {
            return reject(
                key_obstacle,
                ErrorCode::UnexpectedMessage,
                format!("world {world:?} runs in centralized mode: send actions in step requests"),
            );
        };
        let mode = dc.mode;
        let frame = match envopt_protocol::decode(payload) {
            Ok(f) => f,
            Err(err) => return reject(key_obstacle, ErrorCode::Malformed, err.to_string()),
        };
        let Body::Action { obstacle } = frame.header.body else {
            return reject(
                key_obstacle,
                ErrorCode::UnexpectedMessage,
                format!("expected an action, got {:?}", frame.header.body.kind()),
            );
        };
        if obstacle != key_obstacle || obstacle >= e.spec.obstacles {
            return reject(
                key_obstacle,
                ErrorCode::InvalidAction,
                format!("unknown obstacle {obstacle} (key says {key_obstacle}, world has {})", e.spec.obstacles),
            );
        }
        if !e.ready || e.scenario.as_dyn().done() {
            return reject(obstacle, ErrorCode::NotReady, format!("world {world:?} is not running an episode"));
        }
        let (h_episode, h_step) = (frame.header.episode, frame.header.step);
        if h_episode != episode || h_step > step || (mode == Mode::Lockstep && h_step != step) {
            return reject(
                obstacle,
                ErrorCode::StaleMessage,
                format!(
                    "action answers episode {h_episode} step {h_step}; the world is at episode {episode} step {step}"
                ),
            );
        }
        let values = match frame.array("action").and_then(|a| a.to_f32()) {
            Ok(v) => v,
            Err(err) => return reject(obstacle, ErrorCode::InvalidAction, err.to_string()),
        };
        // Check the values with the world's own rules (one row, as if the others were zero).
        let mut block = vec![0.0f32; (e.spec.action.rows * e.spec.action.width) as usize];
        if values.len() != e.spec.action.width as usize {
            return reject(
                obstacle,
                ErrorCode::InvalidAction,
                format!("expected {} values, got {}", e.spec.action.width, values.len()),
            );
        }
        block[obstacle as usize * 2..obstacle as usize * 2 + 2].copy_from_slice(&values);
        if let Err(err) = e.parse_actions(&block) {
            return reject(obstacle, err.code, err.message);
        }
        let v = Vec2::new(values[0] as f64, values[1] as f64);
        let dc = e.decentral.as_mut().expect("checked above");
        match mode {
            Mode::Lockstep => {
                if dc.pending[obstacle as usize].is_some() {
                    return reject(obstacle, ErrorCode::StaleMessage, format!("duplicate action for step {step}"));
                }
                dc.pending[obstacle as usize] = Some(v);
                if dc.pending.iter().all(Option::is_some) {
                    return self.decentral_step(world, now);
                }
                Vec::new()
            }
            _ => {
                let last = &mut dc.latest[obstacle as usize];
                if last.1.is_some_and(|s| h_step < s) {
                    return reject(
                        obstacle,
                        ErrorCode::StaleMessage,
                        format!(
                            "action for step {h_step} is older than the one applied (step {})",
                            last.1.unwrap_or(0)
                        ),
                    );
                }
                *last = (v, Some(h_step));
                Vec::new()
            }
        }
    }

    /// The earliest pending deadline or tick of any world.
    pub fn next_due(&self) -> Option<Instant> {
        self.worlds.values().filter_map(|e| e.decentral.as_ref().and_then(|d| d.due)).min()
    }

    /// Steps every world whose deadline or tick has come.
    pub fn on_timer(&mut self, now: Instant) -> Vec<Publication> {
        let due: Vec<String> = self
            .worlds
            .iter()
            .filter(|(_, e)| e.decentral.as_ref().and_then(|d| d.due).is_some_and(|t| t <= now))
            .map(|(k, _)| k.clone())
            .collect();
        due.iter().flat_map(|w| self.decentral_step(w, now)).collect()
    }

    /// Steps a decentralized world with the actions it has (defaults for the rest).
    fn decentral_step(&mut self, world: &str, now: Instant) -> Vec<Publication> {
        let ns = self.namespace.clone();
        let Some(e) = self.worlds.get_mut(world) else { return Vec::new() };
        let Some(dc) = e.decentral.as_ref() else { return Vec::new() };
        let (velocities, timed_out): (Vec<Vec2>, Vec<u32>) = match dc.mode {
            Mode::Lockstep => {
                let missing =
                    dc.pending.iter().enumerate().filter(|(_, p)| p.is_none()).map(|(j, _)| j as u32).collect();
                (dc.pending.iter().map(|p| p.unwrap_or_else(Vec2::zeros)).collect(), missing)
            }
            _ => (dc.latest.iter().map(|(v, _)| *v).collect(), Vec::new()),
        };
        let (episode, step) = (e.episode, e.step_index());
        let mut out = Vec::new();
        match e.apply(&Action::Velocities(velocities)) {
            Ok(mut s) => {
                s.info.timed_out = timed_out.clone();
                let over = s.terminated || s.truncated;
                if let Some(dc) = e.decentral.as_mut() {
                    dc.arm(now, over);
                }
                if !timed_out.is_empty() {
                    out.push(Publication {
                        key: keys::events(&ns, world),
                        frame: Frame::new(
                            world,
                            episode,
                            step,
                            Body::Event(Event::TimedOut {
                                obstacles: timed_out,
                                default_action: "zero desired velocity".into(),
                            }),
                        ),
                        droppable: false,
                    });
                }
                if !over {
                    out.extend(observation_publications(&ns, &self.worlds[world]));
                }
                out.extend(self.after_step(world, s.info.episode));
            }
            Err(err) => {
                if let Some(dc) = e.decentral.as_mut() {
                    dc.due = None;
                }
                out.push(rejected(&ns, world, episode, step, u32::MAX, err));
            }
        }
        out
    }
}
