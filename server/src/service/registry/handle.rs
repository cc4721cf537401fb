//! One request in, one reply out: the registry's entry point for everything that arrives on a
//! control key (hello, list, create, reset, spec, state, close; steps go to
//! [`batch_step`](super::batch_step)).

use std::time::{Duration, Instant};

use envopt_protocol::{keys, Array, Body, ErrorCode, Frame, PROTOCOL_VERSION};

use super::admission::Creation;
use super::publications::{observation_publications, state_frame};
use super::worlds::Registry;
use crate::service::request::{Publication, Reply, RequestError, Scope};

/// Capabilities announced in the hello reply.
pub const CAPABILITIES: [&str; 4] = ["batch_step", "lockstep", "realtime", "state"];

impl Registry {
    /// Handles one request; always one reply.
    pub fn handle(&mut self, scope: &Scope, mut request: Frame) -> (Reply, Vec<Publication>) {
        let world = scope.world().to_string();
        let result = match self.bind_owner(scope, &mut request) {
            Err(e) => Err(e),
            Ok(()) => {
                let scope = if matches!(scope, Scope::Owner(_)) { &Scope::Namespace } else { scope };
                match (scope, &request.header.body) {
                    (Scope::World(w), _) if !request.header.world.is_empty() && &request.header.world != w => {
                        Err(RequestError::new(
                            ErrorCode::InvalidRequest,
                            format!("header names world {:?} but the request was sent to {w:?}", request.header.world),
                        ))
                    }
                    // Step replies are written straight from the worlds' last steps.
                    (_, Body::Step { .. }) => self.step(scope, &request),
                    _ => self.dispatch(scope, request).map(|(f, p)| (f.into(), p)),
                }
            }
        };
        result.unwrap_or_else(|e| {
            // Let the client resynchronise: the world's current episode and step.
            let (episode, step) = self.worlds.get(&world).map(|w| (w.episode, w.step_index())).unwrap_or((0, 0));
            (e.frame(&world, episode, step).into(), Vec::new())
        })
    }

    /// A request on an owner's control key is that owner's: its `create` gets the owner (one
    /// naming another is refused). Under `--bind-owners` a `create` naming an owner is taken on
    /// that owner's key only.
    fn bind_owner(&self, scope: &Scope, request: &mut Frame) -> Result<(), RequestError> {
        let Body::Create { owner, .. } = &mut request.header.body else { return Ok(()) };
        match (scope, owner.as_deref()) {
            (Scope::Owner(key), Some(named)) if named != key => Err(RequestError::new(
                ErrorCode::InvalidRequest,
                format!("the create names owner {named:?}, but came on owner {key:?}'s key"),
            )),
            (Scope::Owner(key), _) => {
                *owner = Some(key.clone());
                Ok(())
            }
            (Scope::Namespace, Some(named)) if self.bind_owners => Err(RequestError::new(
                ErrorCode::InvalidRequest,
                format!(
                    "this daemon binds owners to their keys (--bind-owners): create owner {named:?}'s worlds on {}",
                    keys::owner_ctl(&self.namespace, named)
                ),
            )),
            _ => Ok(()),
        }
    }

    fn dispatch(&mut self, scope: &Scope, request: Frame) -> Result<(Frame, Vec<Publication>), RequestError> {
        let none = Vec::new;
        match (scope, &request.header.body) {
            (Scope::Namespace, Body::Hello { .. }) => Ok((
                Frame::new(
                    "",
                    0,
                    0,
                    Body::HelloReply {
                        daemon: format!("envopt {} (protocol {PROTOCOL_VERSION})", env!("CARGO_PKG_VERSION")),
                        capabilities: CAPABILITIES.iter().map(|s| s.to_string()).collect(),
                        namespace: self.namespace.clone(),
                        worlds: self.worlds.keys().cloned().collect(),
                        max_request_bytes: self.limits.request_bytes as u64,
                    },
                ),
                none(),
            )),
            (Scope::Namespace, Body::List {}) => {
                Ok((Frame::new("", 0, 0, Body::ListReply { worlds: self.worlds.keys().cloned().collect() }), none()))
            }
            (Scope::Namespace, Body::Create { world, scenario, config, mode, deadline_ms, period_ms, owner }) => {
                let d = &self.defaults;
                let mode = mode.unwrap_or(d.mode);
                let deadline = deadline_ms.map(Duration::from_millis).unwrap_or(d.deadline);
                let period = period_ms.map(Duration::from_millis).unwrap_or(d.period);
                let (world, scenario, config, owner) = (world.clone(), scenario.clone(), config.clone(), owner.clone());
                let how = Creation { mode, deadline, period, owner };
                self.create(&world, &scenario, config.as_deref(), how)
            }
            (Scope::World(w), Body::Reset { seed }) => self.reset(w, *seed),
            (Scope::World(w), Body::Spec {}) => {
                let e = self.entry(w)?;
                Ok((Frame::new(w, e.episode, e.step_index(), Body::SpecReply { spec: e.spec.clone() }), none()))
            }
            (Scope::World(w), Body::State {}) => {
                // A snapshot on request (renderers); the same message as on `…/state`.
                let e = self.entry(w)?;
                Ok((state_frame(e), none()))
            }
            (Scope::World(w), Body::Close {}) => {
                self.close_world(w).ok_or_else(|| self.not_found(w))?;
                Ok((Frame::new(w, 0, 0, Body::Closed {}), none()))
            }
            (scope, body) => Err(RequestError::new(
                ErrorCode::UnexpectedMessage,
                format!(
                    "a {:?} message is not served at the {} control key",
                    body.kind(),
                    match scope {
                        Scope::Namespace | Scope::Owner(_) => "namespace",
                        Scope::World(_) => "world",
                    }
                ),
            )),
        }
    }

    fn reset(&mut self, world: &str, seed: u64) -> Result<(Frame, Vec<Publication>), RequestError> {
        let ns = self.namespace.clone();
        let e = self.entry(world)?;
        let obs = e.reset(seed)?;
        let o = &e.spec.observation;
        let reply = Frame::new(world, e.episode, 0, Body::ResetReply { spec: e.spec.clone() }).with(Array::f32(
            "observations",
            &[o.rows, o.width],
            &obs,
        ));
        let mut publications = Vec::new();
        if let Some(dc) = e.decentral.as_mut() {
            dc.restart(Instant::now());
            publications.extend(observation_publications(&ns, e));
        }
        publications.extend(self.after_step(world, None));
        // A reset mid-episode aborts the recording in progress.
        self.collect_recording(world);
        Ok((reply, publications))
    }
}
