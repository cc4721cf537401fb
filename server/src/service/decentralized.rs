//! Decentralized modes' bookkeeping, as a pure state machine: no registry, no wire, no clock of
//! its own. Every obstacle's policy runs as its own process, reads its observation on
//! `…/obs/<obstacle>` and answers on `…/act/<obstacle>`, tagged with the step it answers.
//!
//! - `lockstep`: the world steps when every obstacle's action for the current step has arrived
//!   ([`Accepted::Ready`]), or when the deadline passes; missing obstacles then get the **default
//!   action, a zero desired velocity** (the obstacle brakes within its acceleration limit), and
//!   [`Decentral::take`] lists them as timed out.
//! - `realtime`: the world steps every `period`; each obstacle's latest action wins (zero until
//!   its first action), so a second action for the same step replaces the first.
//!
//! Stale (an older step or episode), duplicate (lockstep: a second action for the same step) and
//! future actions are refused with a [`RequestError`]; the bookkeeping is then untouched.

use std::time::{Duration, Instant};

use envopt_protocol::{ErrorCode, Mode};

use super::request::RequestError;
use crate::sim::Vec2;

/// Default lockstep deadline.
pub const DEFAULT_DEADLINE: Duration = Duration::from_millis(500);
/// Default realtime period.
pub const DEFAULT_PERIOD: Duration = Duration::from_millis(50);

/// What an accepted action means for the world.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Accepted {
    /// Lockstep: every obstacle has answered this step; step the world now.
    Ready,
    /// Lockstep: others are still missing. Realtime: always (the tick steps the world).
    Waiting,
}

/// The bookkeeping of one world in a decentralized mode.
#[derive(Clone, Debug)]
pub struct Decentral {
    pub mode: Mode,
    pub deadline: Duration,
    pub period: Duration,
    /// Lockstep: the actions received for the current step.
    pending: Vec<Option<Vec2>>,
    /// Realtime: the latest action of each obstacle, and the step it answered.
    latest: Vec<(Vec2, Option<u64>)>,
    /// When the world steps next without waiting any longer (lockstep deadline or realtime
    /// tick); `None` while no episode runs.
    pub due: Option<Instant>,
    /// This episode's steps at which each obstacle had no action of its own for the step:
    /// lockstep, the deadline passed (zero applied); realtime, the tick came before the answer
    /// to that step (its latest older action, or zero, applied).
    defaulted: Vec<u32>,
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
            defaulted: vec![0; obstacles],
        }
    }

    /// A new episode: every action is forgotten, realtime actions restart at zero.
    pub fn restart(&mut self, now: Instant) {
        self.latest.iter_mut().for_each(|l| *l = (Vec2::zeros(), None));
        self.defaulted.iter_mut().for_each(|d| *d = 0);
        self.arm(now, false);
    }

    /// Called after a reset or a step: clears this step's actions and arms the deadline or the
    /// next tick (nothing when the episode is over).
    pub fn arm(&mut self, now: Instant, episode_over: bool) {
        self.pending.iter_mut().for_each(|p| *p = None);
        self.due = if episode_over {
            None
        } else {
            Some(now + if self.mode == Mode::Lockstep { self.deadline } else { self.period })
        };
    }

    /// Stops the clock (after a failed step: nothing runs until the next reset).
    pub fn halt(&mut self) {
        self.due = None;
    }

    /// Whether the deadline or tick has come.
    pub fn is_due(&self, now: Instant) -> bool {
        self.due.is_some_and(|t| t <= now)
    }

    /// Refuses an action that answers another episode, a future step, or (lockstep) any step but
    /// the current one.
    pub fn check_fresh(&self, answers: (u64, u64), world: (u64, u64)) -> Result<(), RequestError> {
        let ((h_episode, h_step), (episode, step)) = (answers, world);
        if h_episode != episode || h_step > step || (self.mode == Mode::Lockstep && h_step != step) {
            return Err(RequestError::new(
                ErrorCode::StaleMessage,
                format!(
                    "action answers episode {h_episode} step {h_step}; the world is at episode {episode} step {step}"
                ),
            ));
        }
        Ok(())
    }

    /// Takes obstacle `obstacle`'s desired velocity, answering step `answers` (checked fresh by
    /// [`check_fresh`](Self::check_fresh)).
    pub fn accept(&mut self, obstacle: usize, answers: u64, velocity: Vec2) -> Result<Accepted, RequestError> {
        match self.mode {
            Mode::Lockstep => {
                let slot = &mut self.pending[obstacle];
                if slot.is_some() {
                    return Err(RequestError::new(
                        ErrorCode::StaleMessage,
                        format!("duplicate action for step {answers}"),
                    ));
                }
                *slot = Some(velocity);
                Ok(if self.pending.iter().all(Option::is_some) { Accepted::Ready } else { Accepted::Waiting })
            }
            _ => {
                let last = &mut self.latest[obstacle];
                if let Some(applied) = last.1.filter(|&s| answers < s) {
                    return Err(RequestError::new(
                        ErrorCode::StaleMessage,
                        format!("action for step {answers} is older than the one applied (step {applied})"),
                    ));
                }
                *last = (velocity, Some(answers));
                Ok(Accepted::Waiting)
            }
        }
    }

    /// The desired velocities to step `step` with now, and the obstacles that had no action of
    /// their own for it (lockstep: given the default action, a zero desired velocity; realtime:
    /// given their latest older action). Each miss is counted in [`defaulted`](Self::defaulted).
    pub fn take(&mut self, step: u64) -> (Vec<Vec2>, Vec<u32>) {
        let (velocities, missing): (Vec<Vec2>, Vec<u32>) = match self.mode {
            Mode::Lockstep => {
                let missing =
                    self.pending.iter().enumerate().filter(|(_, p)| p.is_none()).map(|(j, _)| j as u32).collect();
                (self.pending.iter().map(|p| p.unwrap_or_else(Vec2::zeros)).collect(), missing)
            }
            _ => {
                let missing =
                    self.latest.iter().enumerate().filter(|(_, l)| l.1 != Some(step)).map(|(j, _)| j as u32).collect();
                (self.latest.iter().map(|(v, _)| *v).collect(), missing)
            }
        };
        for &j in &missing {
            self.defaulted[j as usize] += 1;
        }
        (velocities, missing)
    }

    /// Per obstacle, this episode's steps without an action of its own (see the field).
    pub fn defaulted(&self) -> &[u32] {
        &self.defaulted
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lockstep(obstacles: usize) -> Decentral {
        let mut d = Decentral::new(Mode::Lockstep, obstacles, DEFAULT_DEADLINE, DEFAULT_PERIOD);
        d.restart(Instant::now());
        d
    }

    #[test]
    fn lockstep_is_ready_when_every_obstacle_answered_once() {
        let mut d = lockstep(2);
        assert_eq!(d.accept(1, 0, Vec2::new(0.1, 0.0)), Ok(Accepted::Waiting));
        assert_eq!(d.accept(1, 0, Vec2::zeros()).unwrap_err().code, ErrorCode::StaleMessage);
        assert_eq!(d.accept(0, 0, Vec2::new(0.0, 0.2)), Ok(Accepted::Ready));
        assert_eq!(d.take(0), (vec![Vec2::new(0.0, 0.2), Vec2::new(0.1, 0.0)], vec![]));
        assert_eq!(d.defaulted(), [0, 0]);
    }

    #[test]
    fn lockstep_deadline_defaults_the_missing_to_zero() {
        let mut d = lockstep(3);
        d.accept(1, 0, Vec2::new(0.1, 0.1)).unwrap();
        assert_eq!(d.take(0), (vec![Vec2::zeros(), Vec2::new(0.1, 0.1), Vec2::zeros()], vec![0, 2]));
        assert_eq!(d.defaulted(), [1, 0, 1], "each miss is counted");
        let now = Instant::now();
        assert!(!d.is_due(now));
        assert!(d.is_due(now + DEFAULT_DEADLINE + Duration::from_millis(1)));
        d.arm(now, false);
        assert_eq!(d.take(1).1, vec![0, 1, 2], "arming clears the step's actions");
        assert_eq!(d.defaulted(), [2, 1, 2]);
        d.restart(now);
        assert_eq!(d.defaulted(), [0, 0, 0], "a new episode counts afresh");
        d.arm(now, true);
        assert_eq!(d.due, None, "no clock once the episode is over");
    }

    #[test]
    fn freshness_depends_on_the_mode() {
        let d = lockstep(1);
        assert!(d.check_fresh((1, 4), (1, 4)).is_ok());
        for answers in [(1, 3), (1, 5), (0, 4), (2, 4)] {
            assert_eq!(d.check_fresh(answers, (1, 4)).unwrap_err().code, ErrorCode::StaleMessage, "{answers:?}");
        }
        let r = Decentral::new(Mode::Realtime, 1, DEFAULT_DEADLINE, DEFAULT_PERIOD);
        assert!(r.check_fresh((1, 3), (1, 4)).is_ok(), "realtime takes a late action");
        assert!(r.check_fresh((1, 5), (1, 4)).is_err(), "but never a future one");
    }

    #[test]
    fn realtime_latest_wins_and_older_is_refused() {
        let mut d = Decentral::new(Mode::Realtime, 2, DEFAULT_DEADLINE, DEFAULT_PERIOD);
        d.restart(Instant::now());
        assert_eq!(d.take(0), (vec![Vec2::zeros(); 2], vec![0, 1]), "zero until the first action: both missed step 0");
        d.accept(0, 3, Vec2::new(0.1, 0.0)).unwrap();
        d.accept(0, 3, Vec2::new(0.2, 0.0)).unwrap();
        assert_eq!(d.accept(0, 2, Vec2::new(0.3, 0.0)).unwrap_err().code, ErrorCode::StaleMessage);
        assert_eq!(d.take(3), (vec![Vec2::new(0.2, 0.0), Vec2::zeros()], vec![1]), "obstacle 0 answered step 3");
        assert_eq!(d.take(4).1, vec![0, 1], "an answer to step 3 is late for step 4");
        assert_eq!(d.defaulted(), [2, 3]);
        d.restart(Instant::now());
        assert_eq!(d.take(0).0[0], Vec2::zeros(), "a new episode forgets the old actions");
    }
}
