//! Admission: whether a create request gets its world — valid names and timings, the scenario
//! and its config, and the daemon's limits per world, namespace and owner — checked before
//! anything is allocated.

use std::time::{Duration, Instant};

use envopt_protocol::{keys, Body, ErrorCode, Frame, Mode};

use super::worlds::Registry;
use crate::scenarios::{ScenarioConfig, ScenarioKind};
use crate::service::decentralized::Decentral;
use crate::service::limits::Limits;
use crate::service::request::{Publication, RequestError};
use crate::service::world_entry::WorldEntry;

/// How a world is created, beyond its scenario.
pub(super) struct Creation {
    pub mode: Mode,
    pub deadline: Duration,
    pub period: Duration,
    pub owner: Option<String>,
}

impl Registry {
    pub(super) fn create(
        &mut self,
        world: &str,
        scenario: &str,
        config: Option<&str>,
        how: Creation,
    ) -> Result<(Frame, Vec<Publication>), RequestError> {
        let Creation { mode, deadline, period, owner } = how;
        if deadline.is_zero() || period.is_zero() || deadline.as_secs() > 3600 || period.as_secs() > 3600 {
            return Err(RequestError::new(
                ErrorCode::InvalidRequest,
                "deadline_ms and period_ms must lie in 1..=3600000",
            ));
        }
        keys::world(world).map_err(|e| RequestError::new(ErrorCode::InvalidRequest, e.to_string()))?;
        if self.worlds.contains_key(world) {
            return Err(RequestError::new(
                ErrorCode::WorldExists,
                format!("world {world:?} exists already in namespace {:?}", self.namespace),
            ));
        }
        let ns = &self.namespace;
        Limits::check("--max-worlds", self.limits.worlds_per_namespace as u64, self.worlds.len() as u64 + 1, || {
            format!("namespace {ns:?}: worlds")
        })?;
        let kind: ScenarioKind = scenario.parse()?;
        if kind == ScenarioKind::OfflineGrid && mode != Mode::Centralized {
            return Err(RequestError::new(
                ErrorCode::InvalidRequest,
                "the offline scenario runs only in centralized mode (its obstacles take turns)",
            ));
        }
        let config = match config {
            Some(text) => ScenarioConfig::from_toml(text)?,
            None => self.defaults.scenario.clone(),
        };
        if let Some(o) = &owner {
            keys::owner(o).map_err(|e| RequestError::new(ErrorCode::InvalidRequest, e.to_string()))?;
        }
        self.check_size(world, kind, &config, owner.as_deref())?;
        if mode == Mode::Realtime {
            self.check_realtime(period)?;
        }
        let mut entry = WorldEntry::new(world, kind, &config, mode)?;
        entry.episode = self.retired.take(world);
        entry.record = self.record;
        entry.record_chunk_bytes = self.record_chunk_bytes;
        // An owner whose token the daemon has not seen yet has the grace period to show it.
        if let Some(o) = &owner {
            if !self.owners_present.contains(o) {
                entry.lease_expires = Some(Instant::now() + self.lease_grace);
            }
        }
        entry.owner = owner;
        if mode != Mode::Centralized {
            entry.decentral = Some(Decentral::new(mode, entry.spec.obstacles as usize, deadline, period));
        }
        let spec = entry.spec.clone();
        self.bodies += entry.bodies();
        self.worlds.insert(world.to_string(), entry);
        Ok((Frame::new(world, 0, 0, Body::Created { spec }), Vec::new()))
    }

    /// Refuses a realtime world beyond the namespace's realtime quotas.
    fn check_realtime(&self, period: Duration) -> Result<(), RequestError> {
        let l = &self.limits;
        let realtime: Vec<&WorldEntry> = self.worlds.values().filter(|e| e.mode == Mode::Realtime).collect();
        let ns = &self.namespace;
        Limits::check("--max-realtime-worlds", l.realtime_worlds as u64, realtime.len() as u64 + 1, || {
            format!("namespace {ns:?}: realtime worlds")
        })?;
        let rate = |p: Duration| 1.0 / p.as_secs_f64();
        let total: f64 =
            realtime.iter().filter_map(|e| e.decentral.as_ref()).map(|d| rate(d.period)).sum::<f64>() + rate(period);
        if total > l.tick_rate + 1e-9 {
            return Err(RequestError::new(
                ErrorCode::LimitExceeded,
                format!(
                    "namespace {ns:?}: realtime ticks per second over all worlds: {total:.1} is beyond the daemon's limit --max-tick-rate = {}",
                    l.tick_rate
                ),
            ));
        }
        Ok(())
    }

    /// Worlds and bodies held by `owner` now.
    fn held_by(&self, owner: &str) -> (usize, usize) {
        self.worlds
            .values()
            .filter(|e| e.owner.as_deref() == Some(owner))
            .fold((0, 0), |(w, b), e| (w + 1, b + e.bodies()))
    }

    /// Refuses, before anything is allocated, a world beyond the daemon's limits.
    fn check_size(
        &self,
        world: &str,
        kind: ScenarioKind,
        c: &ScenarioConfig,
        owner: Option<&str>,
    ) -> Result<(), RequestError> {
        let l = &self.limits;
        let (bodies, steps_in_one_request) = match kind {
            ScenarioKind::OnlineContinuous => {
                for (field, v) in [
                    ("online.max_observed_agents", c.online.max_observed_agents),
                    ("online.max_observed_obstacles", c.online.max_observed_obstacles),
                ] {
                    Limits::check("--max-observed", l.observed_neighbors as u64, v as u64, || {
                        format!("world {world:?}: {field}")
                    })?;
                }
                (c.online.total_agents().saturating_add(c.online.total_obstacles()), 1u64)
            }
            // The last design turn runs the whole navigation within its request.
            ScenarioKind::OfflineGrid => {
                (c.offline.agents.saturating_add(c.offline.obstacles), u64::from(c.offline.max_steps.max(1)))
            }
        };
        Limits::check("--max-bodies", l.bodies_per_world as u64, bodies as u64, || {
            format!("world {world:?}: agents + obstacles")
        })?;
        Limits::check("--max-namespace-bodies", l.bodies_per_namespace as u64, (self.bodies + bodies) as u64, || {
            format!("namespace {:?}: agents + obstacles over all worlds", self.namespace)
        })?;
        if let Some(o) = owner {
            let (worlds, held) = self.held_by(o);
            Limits::check("--max-owner-worlds", l.worlds_per_owner as u64, worlds as u64 + 1, || {
                format!("owner {o:?} in namespace {:?}: worlds", self.namespace)
            })?;
            Limits::check("--max-owner-bodies", l.bodies_per_owner as u64, (held + bodies) as u64, || {
                format!("owner {o:?} in namespace {:?}: agents + obstacles over its worlds", self.namespace)
            })?;
        }
        Limits::check("--max-work", l.work_per_request, (bodies as u64).saturating_mul(steps_in_one_request), || {
            format!("world {world:?}: (agents + obstacles) × max_steps of the navigation run inside one step")
        })
    }
}
