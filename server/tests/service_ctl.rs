//! The daemon's control protocol over a real zenoh session on loopback.

mod common;

use common::*;
use envopt::scenarios::{ScenarioConfig, ScenarioKind};
use envopt::service::world_entry::WorldEntry;
use envopt::service::ServeConfig;
use envopt_protocol::*;
use rand::{Rng, SeedableRng};

fn create(world: &str, scenario: &str) -> Frame {
    requests::create(world, scenario).frame()
}

fn step(world: &str, episode: u64, step: u64, actions: &[f32], rows: u32, width: u32) -> Frame {
    Frame::new(world, episode, step, Body::Step { worlds: vec![WorldRef { world: world.into(), episode, step }] })
        .with(Array::f32("actions", &[rows, width], actions))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trajectory_through_the_daemon_equals_the_simulation() {
    let daemon = Daemon::start(ServeConfig::default()).await;
    let s = client(&daemon.endpoint).await;
    wait_for_daemon(&s, "default").await;
    let ns = keys::namespace_ctl("default");
    let hello =
        request(&s, &ns, &Frame::new("", 0, 0, Body::Hello { client: "test".into(), capabilities: vec![] })).await;
    assert!(matches!(hello.header.body, Body::HelloReply { ref namespace, .. } if namespace == "default"), "{hello:?}");
    let created = request(&s, &ns, &create("w0", "online_continuous")).await;
    let Body::Created { spec } = created.header.body else { panic!("{created:?}") };
    assert_eq!(spec.obstacles, 10);
    let ctl = keys::world_ctl("default", "w0");
    let reset = request(&s, &ctl, &Frame::new("w0", 0, 0, Body::Reset { seed: 42 })).await;
    assert_eq!(reset.header.episode, 1);

    // The same world, simulated here.
    let mut local =
        WorldEntry::new("w0", ScenarioKind::OnlineContinuous, &ScenarioConfig::default(), Mode::Centralized).unwrap();
    let local_obs = local.reset(42).unwrap();
    assert_eq!(reset.array("observations").unwrap().to_f32().unwrap(), local_obs);

    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let (rows, width) = (spec.action.rows, spec.action.width);
    for t in 0..60u64 {
        let actions: Vec<f32> = (0..rows * width).map(|_| rng.random_range(-0.1f32..0.1)).collect();
        let reply = request(&s, &ctl, &step("w0", 1, t, &actions, rows, width)).await;
        let worlds = step_reply::outcomes(&reply).unwrap_or_else(|e| panic!("{e}: {reply:?}"));
        let ours = local.apply(&local.parse_actions(&actions).unwrap()).unwrap();
        assert_eq!(worlds[0].info.state_hash, ours.info.state_hash, "state differs at step {t}");
        assert_eq!(reply.array("observations").unwrap().to_f32().unwrap(), ours.observations);
        assert_eq!(reply.array("rewards").unwrap().to_f32().unwrap(), ours.rewards);
        assert_eq!(worlds[0].step, t + 1);
    }
    // The daemon's own count: every one of the 60 requests stepped the world once.
    let spec = request(&s, &ctl, &Frame::new("w0", 0, 0, Body::Spec {})).await;
    assert_eq!((spec.header.episode, spec.header.step), (1, 60));
    daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn typed_errors_for_bad_requests() {
    let daemon = Daemon::start(ServeConfig::default()).await;
    let s = client(&daemon.endpoint).await;
    wait_for_daemon(&s, "default").await;
    let ns = keys::namespace_ctl("default");
    // Version mismatch: the reply names both versions.
    let mut bytes = encode(&Frame::new("", 0, 0, Body::Hello { client: "old".into(), capabilities: vec![] }));
    bytes[2..4].copy_from_slice(&9u16.to_le_bytes());
    let (code, msg) = expect_error(&decode(&request_raw(&s, &ns, bytes).await).unwrap());
    assert_eq!(code, ErrorCode::VersionMismatch);
    assert!(msg.contains('9') && msg.contains(&PROTOCOL_VERSION.to_string()), "{msg}");
    // Unknown world.
    let e = request(&s, &keys::world_ctl("default", "nope"), &Frame::new("nope", 0, 0, Body::Reset { seed: 1 })).await;
    assert_eq!(expect_error(&e).0, ErrorCode::WorldNotFound);
    // Step before reset.
    request(&s, &ns, &create("w1", "online_continuous")).await;
    let ctl = keys::world_ctl("default", "w1");
    let e = request(&s, &ctl, &step("w1", 0, 0, &[0.0; 20], 10, 2)).await;
    assert_eq!(expect_error(&e).0, ErrorCode::NotReady);
    request(&s, &ctl, &Frame::new("w1", 0, 0, Body::Reset { seed: 1 })).await;
    // Stale step index, wrong shape, NaN, out of range.
    assert_eq!(expect_error(&request(&s, &ctl, &step("w1", 1, 5, &[0.0; 20], 10, 2)).await).0, ErrorCode::StaleMessage);
    assert_eq!(expect_error(&request(&s, &ctl, &step("w1", 1, 0, &[0.0; 18], 9, 2)).await).0, ErrorCode::InvalidAction);
    let mut nan = [0.0f32; 20];
    nan[7] = f32::NAN;
    let (code, msg) = expect_error(&request(&s, &ctl, &step("w1", 1, 0, &nan, 10, 2)).await);
    assert_eq!(code, ErrorCode::InvalidAction);
    assert!(msg.contains("obstacle 3"), "{msg}");
    let mut big = [0.0f32; 20];
    big[0] = 5.0;
    assert_eq!(expect_error(&request(&s, &ctl, &step("w1", 1, 0, &big, 10, 2)).await).0, ErrorCode::InvalidAction);
    // Duplicate and invalid world ids.
    assert_eq!(expect_error(&request(&s, &ns, &create("w1", "online_continuous")).await).0, ErrorCode::WorldExists);
    for bad in ["a*b", "x/y", "$z", "q?", "ctl"] {
        assert_eq!(
            expect_error(&request(&s, &ns, &create(bad, "online_continuous")).await).0,
            ErrorCode::InvalidRequest,
            "{bad}"
        );
    }
    assert_eq!(expect_error(&request(&s, &ns, &create("w2", "maze")).await).0, ErrorCode::InvalidRequest);
    // A world-level request at the namespace key.
    assert_eq!(
        expect_error(&request(&s, &ns, &Frame::new("", 0, 0, Body::Spec {})).await).0,
        ErrorCode::UnexpectedMessage
    );
    // The world is untouched by all of that: the first valid step is step 0.
    let ok = request(&s, &ctl, &step("w1", 1, 0, &[0.0; 20], 10, 2)).await;
    assert!(matches!(ok.header.body, Body::StepReply { .. }), "{ok:?}");
    assert_eq!(ok.header.step, 1);
    daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_payloads_get_errors_and_the_daemon_keeps_serving() {
    let daemon = Daemon::start(ServeConfig::default()).await;
    let s = client(&daemon.endpoint).await;
    wait_for_daemon(&s, "default").await;
    let ns = keys::namespace_ctl("default");
    let good = encode(&create("w", "online_continuous"));
    let wrong_type = {
        let json = format!(r#"{{"v":{PROTOCOL_VERSION},"world":7,"episode":0,"step":0,"body":{{"kind":"list"}}}}"#);
        let json = json.as_bytes();
        let mut b = b"EO".to_vec();
        b.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
        b.extend_from_slice(&(json.len() as u32).to_le_bytes());
        b.extend_from_slice(json);
        b
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let random: Vec<u8> = (0..300).map(|_| rng.random()).collect();
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("random bytes", random),
        ("empty", Vec::new()),
        ("truncated", good[..good.len() / 2].to_vec()),
        ("wrong types", wrong_type),
    ];
    for (name, bytes) in cases {
        let reply = decode(&request_raw(&s, &ns, bytes).await).unwrap();
        assert_eq!(expect_error(&reply).0, ErrorCode::Malformed, "{name}");
    }
    // Beyond the request limit (16 MiB by default): refused by name before it is queued.
    let reply = decode(&request_raw(&s, &ns, vec![b'E'; MAX_FRAME_BYTES + 16]).await).unwrap();
    assert_eq!(expect_error(&reply).0, ErrorCode::LimitExceeded, "oversized");
    // Still serving.
    let r = request(&s, &ns, &Frame::new("", 0, 0, Body::List {})).await;
    assert!(matches!(r.header.body, Body::ListReply { .. }));
    let report = daemon.stop().await;
    assert!(report.errors >= 4 && report.oversized == 1, "{report:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn batched_step_over_many_worlds() {
    let daemon = Daemon::start(ServeConfig { publish_state: false, ..ServeConfig::default() }).await;
    let s = client(&daemon.endpoint).await;
    wait_for_daemon(&s, "default").await;
    let ns = keys::namespace_ctl("default");
    // 40 worlds of 14 bodies: 560 body-steps, so the daemon steps them in parallel.
    let n = 40;
    let mut refs = Vec::new();
    let mut locals = Vec::new();
    for k in 0..n {
        let w = format!("b{k}");
        request(&s, &ns, &create(&w, "online_continuous")).await;
        request(&s, &keys::world_ctl("default", &w), &Frame::new(&w, 0, 0, Body::Reset { seed: k as u64 })).await;
        let mut l =
            WorldEntry::new(&w, ScenarioKind::OnlineContinuous, &ScenarioConfig::default(), Mode::Centralized).unwrap();
        l.reset(k as u64).unwrap();
        locals.push(l);
        refs.push(WorldRef { world: w, episode: 1, step: 0 });
    }
    for t in 0..5u64 {
        for r in refs.iter_mut() {
            r.step = t;
        }
        let actions: Vec<f32> = (0..n * 20).map(|i| ((i % 7) as f32 - 3.0) * 0.02).collect();
        let reply = request(
            &s,
            &ns,
            &Frame::new("", 0, 0, Body::Step { worlds: refs.clone() }).with(Array::f32(
                "actions",
                &[n as u32 * 10, 2],
                &actions,
            )),
        )
        .await;
        let worlds = step_reply::outcomes(&reply).unwrap_or_else(|e| panic!("{e}: {reply:?}"));
        assert_eq!(worlds.len(), n);
        let observations = reply.array("observations").unwrap().to_f32().unwrap();
        let rewards = reply.array("rewards").unwrap().to_f32().unwrap();
        let width = observations.len() / (n * 10);
        for (k, (o, l)) in worlds.iter().zip(locals.iter_mut()).enumerate() {
            let ours = l.apply(&l.parse_actions(&actions[k * 20..(k + 1) * 20]).unwrap()).unwrap();
            assert_eq!(o.info.state_hash, ours.info.state_hash, "world {k} step {t}");
            assert_eq!(o.step, t + 1, "world {k} step {t}");
            assert_eq!(o.info.blocked, ours.info.blocked, "world {k} step {t}");
            // Each world's rows and rewards sit at its place in the batch.
            assert_eq!(observations[k * 10 * width..(k + 1) * 10 * width], ours.observations[..], "world {k} step {t}");
            assert_eq!(rewards[k * 10..(k + 1) * 10], ours.rewards[..], "world {k} step {t}");
        }
        assert_eq!(reply.array("observations").unwrap().shape[0], n as u32 * 10);
        assert_eq!(reply.array("rewards").unwrap().len(), n * 10);
    }
    daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn refused_batches_change_nothing_retries_are_answered_and_replays_are_stale() {
    let daemon = Daemon::start(ServeConfig::default()).await;
    let s = client(&daemon.endpoint).await;
    wait_for_daemon(&s, "default").await;
    let ns = keys::namespace_ctl("default");
    request(&s, &ns, &create("on", "online_continuous")).await;
    request(&s, &ns, &create("off", "offline_grid")).await;
    for w in ["on", "off"] {
        request(&s, &keys::world_ctl("default", w), &Frame::new(w, 0, 0, Body::Reset { seed: 4 })).await;
    }
    // Mixed observation widths in one batch: refused before anything steps.
    let refs = vec![
        WorldRef { world: "on".into(), episode: 1, step: 0 },
        WorldRef { world: "off".into(), episode: 1, step: 0 },
    ];
    let mut actions = vec![0.0f32; 20];
    actions.push(0.0);
    let e = request(
        &s,
        &ns,
        &Frame::new("", 0, 0, Body::Step { worlds: refs }).with(Array::f32("actions", &[21], &actions)),
    )
    .await;
    let (code, msg) = expect_error(&e);
    assert_eq!(code, ErrorCode::InvalidRequest, "{msg}");
    for w in ["on", "off"] {
        let spec = request(&s, &keys::world_ctl("default", w), &Frame::new(w, 0, 0, Body::Spec {})).await;
        assert_eq!((spec.header.episode, spec.header.step), (1, 0), "{w} moved");
    }
    // Step 0, then the same request again: a retry, answered with the same reply. With other
    // actions it is a stale replay, and the error carries the world's current episode and step.
    let ctl = keys::world_ctl("default", "on");
    let first = request(&s, &ctl, &step("on", 1, 0, &[0.0; 20], 10, 2)).await;
    assert_eq!(request(&s, &ctl, &step("on", 1, 0, &[0.0; 20], 10, 2)).await, first);
    let e = request(&s, &ctl, &step("on", 1, 0, &[0.01; 20], 10, 2)).await;
    assert_eq!(expect_error(&e).0, ErrorCode::StaleMessage);
    assert_eq!((e.header.episode, e.header.step), (1, 1));
    // A wrong episode id is stale too.
    assert_eq!(expect_error(&request(&s, &ctl, &step("on", 7, 1, &[0.0; 20], 10, 2)).await).0, ErrorCode::StaleMessage);
    // Close and re-create: episode ids go on, so the old episode's messages stay stale.
    request(&s, &ctl, &Frame::new("on", 0, 0, Body::Close {})).await;
    request(&s, &ns, &create("on", "online_continuous")).await;
    let r = request(&s, &ctl, &Frame::new("on", 0, 0, Body::Reset { seed: 4 })).await;
    assert_eq!(r.header.episode, 2);
    assert_eq!(expect_error(&request(&s, &ctl, &step("on", 1, 0, &[0.0; 20], 10, 2)).await).0, ErrorCode::StaleMessage);
    daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn wildcard_queries_are_not_served() {
    let daemon =
        Daemon::start(ServeConfig { namespaces: vec!["default".into(), "other".into()], ..ServeConfig::default() })
            .await;
    let s = client(&daemon.endpoint).await;
    wait_for_daemon(&s, "default").await;
    wait_for_daemon(&s, "other").await;
    for key in ["envopt/*/ctl", "envopt/default/**", "envopt/default/*/ctl"] {
        let payload = encode(&create("x", "online_continuous"));
        let replies = s.get(key).payload(payload).timeout(std::time::Duration::from_millis(800)).await.unwrap();
        let got = tokio::time::timeout(TIMEOUT, replies.recv_async()).await.expect("the query completes");
        assert!(got.is_err(), "{key} was answered");
    }
    // Nothing was created anywhere.
    for ns in ["default", "other"] {
        let l = request(&s, &keys::namespace_ctl(ns), &Frame::new("", 0, 0, Body::List {})).await;
        assert_eq!(l.header.body, Body::ListReply { worlds: vec![] });
    }
    daemon.stop().await;
}

/// States are published while somebody subscribes: a subscriber declared just before a request
/// gets that request's state (and every later one); steps taken before it subscribed or after
/// it left send nothing its way, and a subscriber that comes back gets them again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn states_go_out_while_somebody_subscribes() {
    let daemon = Daemon::start(ServeConfig::default()).await;
    let s = client(&daemon.endpoint).await;
    wait_for_daemon(&s, "default").await;
    request(&s, &keys::namespace_ctl("default"), &create("v", "online_continuous")).await;
    let ctl = keys::world_ctl("default", "v");
    request(&s, &ctl, &Frame::new("v", 0, 0, Body::Reset { seed: 4 })).await;
    let zeros = vec![0.0f32; 20];
    let mut t = 0u64;
    for _ in 0..3 {
        request(&s, &ctl, &step("v", 1, t, &zeros, 10, 2)).await;
        t += 1;
    }
    for round in 0..2 {
        let sub = s.declare_subscriber(keys::all_states("default")).await.unwrap();
        for _ in 0..3 {
            request(&s, &ctl, &step("v", 1, t, &zeros, 10, 2)).await;
            t += 1;
            let sample = tokio::time::timeout(TIMEOUT, sub.recv_async()).await.expect("a state").unwrap();
            let f = decode(&sample.payload().to_bytes()).unwrap();
            assert!(matches!(f.header.body, Body::State {}), "{f:?}");
            assert_eq!(f.header.step, t, "round {round}: the state of the step just taken");
        }
        sub.undeclare().await.unwrap();
        request(&s, &ctl, &step("v", 1, t, &zeros, 10, 2)).await;
        t += 1;
    }
    // Only the 6 steps taken while subscribed built a state (not the reset, nor the other 5).
    assert_eq!(daemon.stop().await.states, 6);
}
