//! The decentralized path: action samples on `…/act/<obstacle>`, lockstep deadlines and realtime
//! ticks, through the world's bookkeeping ([`Decentral`](crate::service::decentralized::Decentral)) to a step and its publications.

use std::time::Instant;

use envopt_protocol::{keys, Body, ErrorCode, Event, Frame, Mode};

use super::publications::{observation_publications, rejected};
use super::worlds::Registry;
use crate::service::decentralized::Accepted;
use crate::service::request::{Publication, RequestError};
use crate::service::world_entry::{WorldEntry, WorldStep};

/// What an action sample led to.
#[derive(Debug)]
pub enum OnAction {
    Publish(Vec<Publication>),
    /// The world has every action of its step (lockstep): step it.
    Ready,
}

impl Registry {
    /// Handles one action sample on `…/<world>/act/<obstacle>`: either what to publish now (a
    /// rejection, or nothing while the world waits for more actions), or that the world is
    /// ready to step ([`decentral_step`](Self::decentral_step), which the caller runs once it
    /// has refreshed [`state_wanted`](Self::state_wanted): once per step, not once per action).
    pub fn on_action(&mut self, world: &str, key_obstacle: &str, payload: &[u8]) -> OnAction {
        let Some(e) = self.worlds.get_mut(world) else {
            return OnAction::Publish(Vec::new()); // Not ours (or closed): nobody to tell but the log.
        };
        let (episode, step) = (e.episode, e.step_index());
        let mut obstacle = u32::MAX;
        match accept_action(e, key_obstacle, payload, &mut obstacle) {
            Ok(Accepted::Ready) => OnAction::Ready,
            Ok(Accepted::Waiting) => OnAction::Publish(Vec::new()),
            Err(err) => OnAction::Publish(vec![rejected(&self.namespace, world, episode, step, obstacle, err)]),
        }
    }

    /// The earliest pending deadline, tick or lease expiry of any world.
    pub fn next_due(&self) -> Option<Instant> {
        self.worlds
            .values()
            .filter_map(|e| e.decentral.as_ref().and_then(|d| d.due).into_iter().chain(e.lease_expires).min())
            .min()
    }

    /// Closes the worlds whose lease ran out, then steps every world whose deadline or tick
    /// has come.
    pub fn on_timer(&mut self, now: Instant) -> Vec<Publication> {
        for w in self.expire_leases(now) {
            tracing::info!(namespace = %self.namespace, world = %w, "closed: its owner's lease ran out");
        }
        let due: Vec<String> = self
            .worlds
            .iter()
            .filter(|(_, e)| e.decentral.as_ref().is_some_and(|d| d.is_due(now)))
            .map(|(k, _)| k.clone())
            .collect();
        due.iter().flat_map(|w| self.decentral_step(w, now)).collect()
    }

    /// Steps a decentralized world with the actions it has (defaults for the rest).
    pub fn decentral_step(&mut self, world: &str, now: Instant) -> Vec<Publication> {
        let ns = self.namespace.clone();
        let Some(e) = self.worlds.get_mut(world) else { return Vec::new() };
        let (episode, step) = (e.episode, e.step_index());
        let Some((velocities, missed)) = e.decentral.as_mut().map(|d| d.take(step)) else { return Vec::new() };
        // Lockstep reports its deadline defaults as events; realtime's late answers are counted only.
        let timed_out = if e.mode == Mode::Lockstep { missed } else { Vec::new() };
        let mut out = Vec::new();
        match e.check_velocities(velocities).and_then(|v| e.apply(&v)) {
            Ok(s) => {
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
                        meter: None,
                    });
                }
                if !over {
                    out.extend(observation_publications(&ns, e));
                }
                let WorldStep { info, .. } = s;
                out.extend(self.after_step(world, info.episode));
                self.collect_recording(world);
            }
            Err(err) => {
                if let Some(dc) = e.decentral.as_mut() {
                    dc.halt();
                }
                out.push(rejected(&ns, world, episode, step, u32::MAX, err));
            }
        }
        out
    }
}

/// Checks an action sample against its world and hands it to the world's bookkeeping;
/// `obstacle` is set as soon as it is known (for the rejection event).
fn accept_action(
    e: &mut WorldEntry,
    key_obstacle: &str,
    payload: &[u8],
    obstacle: &mut u32,
) -> Result<Accepted, RequestError> {
    let key_obstacle: u32 = key_obstacle.parse().map_err(|_| {
        RequestError::new(ErrorCode::InvalidRequest, format!("obstacle {key_obstacle:?} in the key is not a number"))
    })?;
    *obstacle = key_obstacle;
    if e.decentral.is_none() {
        return Err(RequestError::new(
            ErrorCode::UnexpectedMessage,
            format!("world {:?} runs in centralized mode: send actions in step requests", e.id),
        ));
    }
    let frame =
        envopt_protocol::decode(payload).map_err(|err| RequestError::new(ErrorCode::Malformed, err.to_string()))?;
    let Body::Action { obstacle: body_obstacle } = frame.header.body else {
        return Err(RequestError::new(
            ErrorCode::UnexpectedMessage,
            format!("expected an action, got {:?}", frame.header.body.kind()),
        ));
    };
    if body_obstacle != key_obstacle || body_obstacle >= e.spec.obstacles {
        return Err(RequestError::new(
            ErrorCode::InvalidAction,
            format!("unknown obstacle {body_obstacle} (key says {key_obstacle}, world has {})", e.spec.obstacles),
        ));
    }
    let values = frame
        .array("action")
        .and_then(|a| a.to_f32())
        .map_err(|err| RequestError::new(ErrorCode::InvalidAction, err.to_string()))?;
    // Readiness, width, finiteness and bounds, in one place.
    let velocity = e.parse_obstacle_action(body_obstacle, &values)?;
    let answers = (frame.header.episode, frame.header.step);
    let world_at = (e.episode, e.step_index());
    let dc = e.decentral.as_ref().expect("checked above");
    dc.check_fresh(answers, world_at)?;
    e.decentral.as_mut().expect("checked above").accept(body_obstacle as usize, answers.1, velocity)
}
