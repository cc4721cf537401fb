//! The batched step: one request steps many centralized worlds — every world and action
//! validated first, then all stepped (in parallel for large batches), the reply written straight
//! from their last steps.

use std::collections::{BTreeMap, BTreeSet};

use envopt_protocol::{keys, step_reply, Body, ErrorCode, Frame, Mode, WorldRef};
use rayon::prelude::*;

use super::worlds::Registry;
use crate::service::limits::Limits;
use crate::service::request::{Publication, Reply, RequestError, Scope};
use crate::service::world_entry::{LastStep, WorldEntry};

/// Batches of at least this much work (body-steps, as `--max-work` counts them) step their
/// worlds in parallel. Between requests rayon's workers go to sleep, and waking them costs more
/// than it saves for small batches: on 2 cores, 64 worlds of 0.3 ms of stepping took p50
/// 0.32–0.41 ms sequentially and 0.45–0.50 ms in parallel. With 64 worlds of 4 agents and 10
/// obstacles (896 body-steps, ~1.4 ms) a learner's step took p50 3.55 ms sequentially and
/// 2.37–2.96 ms in parallel (`clients/python/bench/step_floor.py`, December 2026). The floor of
/// that bench (`examples/z_floor.rs`) steps its worlds by the same rule, on the same pool.
pub const PARALLEL_WORK: u64 = 400;

impl Registry {
    /// Validates every world and action first, then steps them all (in parallel for large
    /// batches): either every world steps or none does. A repeat of a world's last step request
    /// (same episode, step and actions: a client retrying after a lost reply) gets the same
    /// reply again; a batch is either all repeats or all new steps.
    pub(super) fn step(&mut self, scope: &Scope, request: &Frame) -> Result<(Reply, Vec<Publication>), RequestError> {
        let Body::Step { worlds: refs } = &request.header.body else {
            return Err(RequestError::new(ErrorCode::Internal, "a step handler got another message"));
        };
        if let Scope::World(w) = scope {
            if refs.len() != 1 || &refs[0].world != w {
                return Err(RequestError::new(
                    ErrorCode::InvalidRequest,
                    format!(
                        "a step sent to world {w:?} must name exactly that world; batch steps go to the namespace key"
                    ),
                ));
            }
        }
        if refs.is_empty() {
            return Err(RequestError::new(ErrorCode::InvalidRequest, "a step names no world"));
        }
        let mut seen = BTreeSet::new();
        if let Some(r) = refs.iter().find(|r| !seen.insert(r.world.as_str())) {
            return Err(RequestError::new(
                ErrorCode::InvalidRequest,
                format!("world {:?} is listed twice in one step", r.world),
            ));
        }
        let actions = request
            .array("actions")
            .and_then(|a| a.to_f32())
            .map_err(|e| RequestError::new(ErrorCode::InvalidAction, e.to_string()))?;
        let blocks = self.split_actions(refs, &actions)?;
        let repeats = refs
            .iter()
            .zip(&blocks)
            .filter(|(r, b)| self.worlds[&r.world].last_step.as_ref().is_some_and(|l| l.repeats(r, b)))
            .count();
        if repeats == refs.len() {
            return Ok((self.step_reply(scope, refs), Vec::new()));
        }
        // Validate: readiness, shapes and values, staleness, and the work of the whole batch.
        let mut parsed = Vec::with_capacity(refs.len());
        let mut work = 0u64;
        for (r, block) in refs.iter().zip(&blocks) {
            let e = &self.worlds[&r.world];
            // Readiness, shape and values (WorldEntry checks them, nothing else does).
            let checked = e.parse_actions(block)?;
            if r.episode != e.episode || r.step != e.step_index() {
                let retry = e.last_step.as_ref().is_some_and(|l| l.answered == (r.episode, r.step));
                return Err(RequestError::new(
                    ErrorCode::StaleMessage,
                    format!(
                        "world {:?}: the actions answer episode {} step {}, the world is at episode {} step {}{}",
                        r.world,
                        r.episode,
                        r.step,
                        e.episode,
                        e.step_index(),
                        if retry {
                            " (a repeat of the last step is answered again only with the same actions, and only when every world of the batch repeats)"
                        } else {
                            ""
                        }
                    ),
                ));
            }
            parsed.push(checked);
            work += e.work_of_next_step();
        }
        Limits::check("--max-work", self.limits.work_per_request, work, || {
            format!("a step of {} worlds: body-steps", refs.len())
        })?;
        // Apply.
        let order: BTreeMap<&str, usize> = refs.iter().enumerate().map(|(i, r)| (r.world.as_str(), i)).collect();
        let mut selected: Vec<(usize, &mut WorldEntry)> =
            self.worlds.iter_mut().filter_map(|(k, e)| order.get(k.as_str()).map(|&i| (i, e))).collect();
        selected.sort_by_key(|(i, _)| *i);
        let cancel = &*self.cancel;
        let run = |(i, e): &mut (usize, &mut WorldEntry)| {
            let s = e.apply_unless(&parsed[*i], cancel)?;
            let summary = s.info.episode.clone();
            e.remember(&refs[*i], blocks[*i], s);
            Ok::<_, RequestError>(summary)
        };
        let results: Vec<_> = if selected.len() > 1 && work >= PARALLEL_WORK {
            selected.par_iter_mut().map(run).collect()
        } else {
            selected.iter_mut().map(run).collect()
        };
        let mut finished = Vec::new();
        for (r, result) in refs.iter().zip(results) {
            // Validation above makes failures here internal errors (worlds already stepped
            // cannot be rolled back, so say so).
            let summary = result.map_err(|e| match e.code {
                ErrorCode::ShuttingDown => e,
                _ => RequestError::new(
                    ErrorCode::Internal,
                    format!("world {:?} failed after validation: {}", r.world, e.message),
                ),
            })?;
            finished.push((r.world.as_str(), summary));
        }
        let reply = self.step_reply(scope, refs);
        if self.record {
            // Any stepped world may have a chunk ready, not only those whose episode ended.
            for r in refs.iter() {
                self.collect_recording(&r.world);
            }
        }
        let publications = finished.into_iter().flat_map(|(w, summary)| self.after_step(w, summary)).collect();
        Ok((reply, publications))
    }

    /// Each listed world's block of the batch's actions (the worlds exist, are centralized and
    /// share the observation width of the first).
    fn split_actions<'a>(&self, refs: &[WorldRef], actions: &'a [f32]) -> Result<Vec<&'a [f32]>, RequestError> {
        let mut blocks = Vec::with_capacity(refs.len());
        let mut offset = 0usize;
        let mut width = None;
        for r in refs {
            let e = self.worlds.get(&r.world).ok_or_else(|| self.not_found(&r.world))?;
            if e.mode != Mode::Centralized {
                return Err(RequestError::new(
                    ErrorCode::UnexpectedMessage,
                    format!(
                        "world {:?} runs in {:?} mode: its actions arrive on {}",
                        r.world,
                        e.mode,
                        keys::action(&self.namespace, &r.world, 0).replace("/0", "/<obstacle>")
                    ),
                ));
            }
            // One observations array for the whole batch: equal widths.
            let w = *width.get_or_insert(e.spec.observation.width);
            if e.spec.observation.width != w {
                return Err(RequestError::new(
                    ErrorCode::InvalidRequest,
                    format!(
                        "a batch step needs equal observation widths; world {:?} differs from {:?}",
                        r.world, refs[0].world
                    ),
                ));
            }
            let n = (e.spec.action.rows * e.spec.action.width) as usize;
            let block = actions.get(offset..offset + n).ok_or_else(|| {
                RequestError::new(
                    ErrorCode::InvalidAction,
                    format!("the actions array holds {} values, fewer than the worlds listed need", actions.len()),
                )
            })?;
            blocks.push(block);
            offset += n;
        }
        if offset != actions.len() {
            return Err(RequestError::new(
                ErrorCode::InvalidAction,
                format!("the actions array holds {} values, the worlds listed need {offset}", actions.len()),
            ));
        }
        Ok(blocks)
    }

    /// The reply of a (batched) step, written straight from every listed world's last step
    /// into the reply's bytes.
    fn step_reply(&self, scope: &Scope, refs: &[WorldRef]) -> Reply {
        let parts: Vec<_> =
            refs.iter().filter_map(|r| self.worlds[&r.world].last_step.as_ref().map(LastStep::part)).collect();
        let width = self.worlds[&refs[0].world].spec.observation.width;
        let (world, episode, step) = match (scope, parts.as_slice()) {
            (Scope::World(w), [one]) => (w.as_str(), one.outcome.episode, one.outcome.step),
            _ => ("", 0, 0),
        };
        Reply::encoded(world, episode, step, step_reply::encode(world, episode, step, width, &parts))
    }
}
