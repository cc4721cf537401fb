//! Constructors for the messages clients send, so that tests, benches and examples do not spell
//! them out field by field.
//!
//! ```
//! use envopt_protocol::{requests, Body};
//! let create = requests::create("w0", "online_continuous").with_mode(envopt_protocol::Mode::Lockstep);
//! assert!(matches!(create.frame().header.body, Body::Create { .. }));
//! let step = requests::step("w0", 1, 0, &[0.0; 20], 2);
//! assert_eq!(step.array("actions").unwrap().shape, vec![10, 2]);
//! ```

use crate::codec::{Array, Frame};
use crate::message::{Body, Mode, WorldRef};

/// `hello` (namespace ctl).
pub fn hello(client: &str) -> Frame {
    Frame::new("", 0, 0, Body::Hello { client: client.into(), capabilities: Vec::new() })
}

/// `list` (namespace ctl).
pub fn list() -> Frame {
    Frame::new("", 0, 0, Body::List {})
}

/// A `create` request (namespace ctl), with the daemon's defaults unless set.
#[derive(Clone, Debug, PartialEq)]
pub struct Create {
    pub world: String,
    pub scenario: String,
    pub config: Option<String>,
    pub mode: Option<Mode>,
    pub deadline_ms: Option<u64>,
    pub period_ms: Option<u64>,
    pub owner: Option<String>,
}

/// `create` of `world` running `scenario`; see [`Create`]'s builders for the options.
pub fn create(world: &str, scenario: &str) -> Create {
    Create {
        world: world.into(),
        scenario: scenario.into(),
        config: None,
        mode: None,
        deadline_ms: None,
        period_ms: None,
        owner: None,
    }
}

impl Create {
    /// Scenario parameters as TOML text (as for `envopt --config`).
    pub fn with_config(mut self, toml: &str) -> Self {
        self.config = Some(toml.into());
        self
    }

    pub fn with_mode(mut self, mode: Mode) -> Self {
        self.mode = Some(mode);
        self
    }

    pub fn with_deadline_ms(mut self, ms: u64) -> Self {
        self.deadline_ms = Some(ms);
        self
    }

    pub fn with_period_ms(mut self, ms: u64) -> Self {
        self.period_ms = Some(ms);
        self
    }

    /// Ties the world to the liveliness tokens of `owner` (see [`crate::keys::owner_token`]).
    pub fn with_owner(mut self, owner: &str) -> Self {
        self.owner = Some(owner.into());
        self
    }

    pub fn frame(self) -> Frame {
        let Create { world, scenario, config, mode, deadline_ms, period_ms, owner } = self;
        Frame::new("", 0, 0, Body::Create { world, scenario, config, mode, deadline_ms, period_ms, owner })
    }
}

impl From<Create> for Frame {
    fn from(c: Create) -> Frame {
        c.frame()
    }
}

/// `reset` (world ctl).
pub fn reset(world: &str, seed: u64) -> Frame {
    Frame::new(world, 0, 0, Body::Reset { seed })
}

/// `step` of one world (world ctl): `actions` holds its rows of `width` values.
pub fn step(world: &str, episode: u64, step: u64, actions: &[f32], width: u32) -> Frame {
    let refs = [WorldRef { world: world.into(), episode, step }];
    let mut f = step_batch(&refs, actions, width);
    f.header.world = world.into();
    f.header.episode = episode;
    f.header.step = step;
    f
}

/// `step` of several worlds (namespace ctl): `actions` holds every world's rows, in order.
pub fn step_batch(worlds: &[WorldRef], actions: &[f32], width: u32) -> Frame {
    let rows = actions.len() as u32 / width.max(1);
    Frame::new("", 0, 0, Body::Step { worlds: worlds.to_vec() }).with(Array::f32("actions", &[rows, width], actions))
}

/// `spec` (world ctl).
pub fn spec(world: &str) -> Frame {
    Frame::new(world, 0, 0, Body::Spec {})
}

/// `state` (world ctl): a snapshot of the world.
pub fn state(world: &str) -> Frame {
    Frame::new(world, 0, 0, Body::State {})
}

/// `close` (world ctl).
pub fn close(world: &str) -> Frame {
    Frame::new(world, 0, 0, Body::Close {})
}

/// One obstacle's `action` (on `…/act/<obstacle>`), answering `episode` and `step`.
pub fn action(world: &str, episode: u64, step: u64, obstacle: u32, values: &[f32]) -> Frame {
    Frame::new(world, episode, step, Body::Action { obstacle }).with(Array::f32(
        "action",
        &[values.len() as u32],
        values,
    ))
}
