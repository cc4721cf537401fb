//! Recorded episodes (`serve --record`) replay bit for bit, online and offline, and a replay
//! that differs names the step; checked on the registry itself (the process-level case, a
//! lockstep episode with a killed worker, is in the top-level `tests/test_decentralized.py`).

use envopt::replay::{replay, ReplayError};
use envopt::service::recording::{container, Piece};
use envopt::service::registry::{Registry, WorldDefaults};
use envopt::service::request::Scope;
use envopt::service::Limits;
use envopt_protocol::{encode, requests, step_reply, Body, Frame};
use rand::{Rng, SeedableRng};

/// Runs one whole episode of a fresh world with random actions; returns the frames of the
/// registry's recording and the episode's summary of SPL.
fn recorded_episode(scenario: &str, config: &str, seed: u64) -> (Vec<Frame>, f64) {
    recorded_in_chunks(scenario, config, seed, envopt::service::recording::CHUNK_BYTES)
}

/// [`recorded_episode`], handing a chunk over every `chunk_bytes` of actions.
fn recorded_in_chunks(scenario: &str, config: &str, seed: u64, chunk_bytes: usize) -> (Vec<Frame>, f64) {
    let mut r = Registry::new("default", WorldDefaults::default(), Limits::default());
    r.record = true;
    r.record_chunk_bytes = chunk_bytes;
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
            let pieces: Vec<Piece> = r.recordings.drain(..).map(|(_, p)| p).collect();
            let n = pieces.len();
            let frames = pieces
                .into_iter()
                .enumerate()
                .map(|(k, p)| match p {
                    Piece::Chunk { frame, last } => {
                        assert_eq!(last, k + 1 == n, "only the last chunk ends the recording");
                        *frame
                    }
                    Piece::Abort => panic!("an abort in a whole episode"),
                })
                .collect();
            return (frames, spl);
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
        assert_eq!(recordings.len(), 1, "{scenario}: one chunk for a short episode");
        let r = replay(&container(&recordings), None).unwrap_or_else(|e| panic!("{scenario}: {e}"));
        // A file of the one frame, as written before streaming, still replays.
        assert_eq!(replay(&encode(&recordings[0]), None).unwrap().final_hash, r.final_hash);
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
    match replay(&container(&[f]), None) {
        Err(ReplayError::Differs { step: 9, what }) => assert!(what.contains("state hash"), "{what}"),
        other => panic!("expected a difference at step 9, got {other:?}"),
    }
    let mut g = recordings[0].clone();
    let h = g.arrays.iter_mut().find(|a| a.name == "state_hash").unwrap();
    h.data[8 * 4] ^= 1;
    assert!(matches!(replay(&container(&[g]), None), Err(ReplayError::Differs { step: 4, .. })));
    // Not a recording at all.
    assert!(matches!(replay(&encode(&requests::list()), None), Err(ReplayError::Unreadable(_))));
    assert!(matches!(replay(b"garbage", None), Err(ReplayError::Unreadable(_))));
}

#[test]
fn a_long_recording_is_streamed_in_chunks_and_replays_whole() {
    // An episode of 6 obstacles (48 bytes of actions a step) in chunks of ~256 bytes.
    let config = "[online]\nobstacles = 6\nmax_steps = 400\n";
    let (chunks, spl) = recorded_in_chunks("online_continuous", config, 5, 256);
    assert!(chunks.len() > 10, "{} chunks", chunks.len());
    let mut first_steps: Vec<u64> = chunks.iter().map(|f| f.header.step).collect();
    first_steps.dedup();
    assert_eq!(first_steps.len(), chunks.len(), "each chunk starts where the last ended");
    let whole = recorded_episode("online_continuous", config, 5).0;
    let a = replay(&container(&chunks), None).unwrap();
    let b = replay(&container(&whole), None).unwrap();
    assert_eq!((a.steps, a.final_hash.clone(), a.spl), (b.steps, b.final_hash, spl));
    // A missing chunk, chunks out of order, or a cut file are refused.
    let mut gap = chunks.clone();
    gap.remove(3);
    assert!(
        matches!(replay(&container(&gap), None), Err(ReplayError::Unreadable(m)) if m.contains("not of this recording"))
    );
    let mut swapped = chunks.clone();
    swapped.swap(2, 3);
    assert!(replay(&container(&swapped), None).is_err());
    let bytes = container(&chunks);
    assert!(
        matches!(replay(&bytes[..bytes.len() - 10], None), Err(ReplayError::Unreadable(m)) if m.contains("cut short"))
    );
    let without_last = container(&chunks[..chunks.len() - 1]);
    assert!(matches!(replay(&without_last, None), Err(ReplayError::Differs { what, .. }) if what.contains("does not")));
}

#[test]
fn a_reset_or_close_mid_episode_aborts_a_recording_already_handed_over() {
    let mut r = Registry::new("default", WorldDefaults::default(), Limits::default());
    r.record = true;
    r.record_chunk_bytes = 256;
    let ns = |r: &mut Registry, f| r.handle(&Scope::Namespace, f).0.frame().unwrap();
    let at = |r: &mut Registry, f| r.handle(&Scope::World("w".into()), f).0.frame().unwrap();
    ns(&mut r, requests::create("w", "online_continuous").with_config("[online]\nobstacles = 6\n").frame());
    for round in 0..2 {
        let episode = at(&mut r, requests::reset("w", round)).header.episode;
        for step in 0..20 {
            at(&mut r, requests::step("w", episode, step, &[0.0; 12], 2));
        }
    }
    at(&mut r, requests::close("w"));
    let kinds: Vec<(String, bool)> =
        r.recordings.iter().map(|(name, p)| (name.display().to_string(), matches!(p, Piece::Abort))).collect();
    let aborts: Vec<&String> = kinds.iter().filter(|(_, a)| *a).map(|(n, _)| n).collect();
    assert_eq!(aborts, ["default.w.000001.eorec", "default.w.000002.eorec"], "{kinds:?}");
    assert!(kinds.iter().any(|(n, a)| !a && n == "default.w.000001.eorec"), "chunks of episode 1 came first");
}
