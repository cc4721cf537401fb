//! Recorded episodes (`serve --record`) replay bit for bit, online and offline, and a replay
//! that differs names the step; checked on the registry itself (the process-level case, a
//! lockstep episode with a killed worker, is in the top-level `tests/test_decentralized.py`).

use envopt::replay::{replay, ReplayError};
use envopt::service::registry::{Registry, WorldDefaults};
use envopt::service::request::Scope;
use envopt::service::Limits;
use envopt_protocol::{encode, requests, step_reply, Body, Frame};
use rand::{Rng, SeedableRng};

/// Runs one whole episode of a fresh world with random actions; returns the registry's
/// recordings and the episode's summary of SPL.
fn recorded_episode(scenario: &str, config: &str, seed: u64) -> (Vec<Frame>, f64) {
    let mut r = Registry::new("default", WorldDefaults::default(), Limits::default());
    r.record = true;
    let ns = |r: &mut Registry, f| r.handle(&Scope::Namespace, f).0.frame().unwrap();
    let at = |r: &mut Registry, f| r.handle(&Scope::World("w".into()), f).0.frame().unwrap();
    let created = ns(&mut r, requests::create("w", scenario).with_config(config).frame());
    let Body::Created { spec } = created.header.body else { panic!("{created:?}") };
    let reset = at(&mut r, requests::reset("w", seed));
    let episode = reset.header.episode;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let n = (spec.action.rows * spec.action.width) as usize;
    for step in 0.. {
        let actions: Vec<f32> = match spec.action.discrete {
            Some(k) => (0..n).map(|_| rng.random_range(0..k) as f32).collect(),
            None => (0..n).map(|_| rng.random_range(-0.1f32..0.1)).collect(),
        };
        let reply = at(&mut r, requests::step("w", episode, step, &actions, spec.action.width));
        let o = step_reply::outcomes(&reply).unwrap_or_else(|e| panic!("{e}: {reply:?}")).remove(0);
        if o.terminated || o.truncated {
            let spl = o.info.episode.expect("a summary").spl;
            return (r.recordings.drain(..).map(|(_, f)| f).collect(), spl);
        }
    }
    unreachable!()
}

#[test]
fn online_and_offline_episodes_replay_bit_for_bit() {
    for (scenario, config) in [
        ("online_continuous", "[online]\nobstacles = 6\nmax_steps = 120\n"),
        ("offline_grid", "[offline]\nobstacles = 4\n"),
    ] {
        let (recordings, spl) = recorded_episode(scenario, config, 11);
        assert_eq!(recordings.len(), 1, "{scenario}: one file per finished episode");
        let r = replay(&encode(&recordings[0]), None).unwrap_or_else(|e| panic!("{scenario}: {e}"));
        assert_eq!((r.seed, r.spl), (11, spl), "{scenario}");
        let Body::Recording { config: toml, .. } = &recordings[0].header.body else { unreachable!() };
        assert!(toml.contains("[online]") && toml.contains("[offline]"), "the whole config is stored");
    }
}

#[test]
fn a_changed_action_or_hash_is_caught_at_its_step() {
    let (recordings, _) = recorded_episode("online_continuous", "[online]\nobstacles = 6\nmax_steps = 120\n", 3);
    let mut f = recordings[0].clone();
    // Obstacle 2's x velocity at step 9.
    let a = f.arrays.iter_mut().find(|a| a.name == "actions").unwrap();
    let width = (a.shape[1] * a.shape[2]) as usize;
    let k = (9 * width + 2 * 2) * 4;
    let v = f32::from_le_bytes(a.data[k..k + 4].try_into().unwrap());
    a.data[k..k + 4].copy_from_slice(&(if v == 0.0 { 0.05 } else { -v }).to_le_bytes());
    match replay(&encode(&f), None) {
        Err(ReplayError::Differs { step: 9, what }) => assert!(what.contains("state hash"), "{what}"),
        other => panic!("expected a difference at step 9, got {other:?}"),
    }
    let mut g = recordings[0].clone();
    let h = g.arrays.iter_mut().find(|a| a.name == "state_hash").unwrap();
    h.data[8 * 4] ^= 1;
    assert!(matches!(replay(&encode(&g), None), Err(ReplayError::Differs { step: 4, .. })));
    // Not a recording at all.
    assert!(matches!(replay(&encode(&requests::list()), None), Err(ReplayError::Unreadable(_))));
    assert!(matches!(replay(b"garbage", None), Err(ReplayError::Unreadable(_))));
}
