//! Decentralized modes over real zenoh: every obstacle answers on its own key.

mod common;

use std::time::{Duration, Instant};

use common::*;
use envopt::service::ServeConfig;
use envopt_protocol::*;
use zenoh::qos::CongestionControl;

fn create(world: &str, mode: Mode, deadline_ms: u64, period_ms: u64) -> Frame {
    requests::create(world, "online_continuous")
        .with_mode(mode)
        .with_deadline_ms(deadline_ms)
        .with_period_ms(period_ms)
        .frame()
}

async fn send_action(s: &zenoh::Session, world: &str, obstacle: u32, episode: u64, step: u64, v: [f32; 2]) {
    let f = Frame::new(world, episode, step, Body::Action { obstacle }).with(Array::f32("action", &[2], &v));
    s.put(keys::action("default", world, obstacle), encode(&f))
        .congestion_control(CongestionControl::Block)
        .await
        .unwrap();
}

async fn next(sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>) -> Frame {
    let sample = tokio::time::timeout(TIMEOUT, sub.recv_async()).await.expect("a message in time").unwrap();
    decode(&sample.payload().to_bytes()).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_applies_the_default_after_the_deadline_and_goes_on() {
    let daemon = Daemon::start(ServeConfig::default()).await;
    let s = client(&daemon.endpoint).await;
    wait_for_daemon(&s, "default").await;
    let obs = s.declare_subscriber("envopt/default/d/obs/*").await.unwrap();
    let events = s.declare_subscriber(keys::events("default", "d")).await.unwrap();
    // A deadline long enough that the answering workers (this test, on a loaded machine) are
    // never late themselves.
    let deadline = Duration::from_millis(400);
    request(&s, &keys::namespace_ctl("default"), &create("d", Mode::Lockstep, deadline.as_millis() as u64, 50)).await;
    let reset_sent = Instant::now();
    request(&s, &keys::world_ctl("default", "d"), &Frame::new("d", 0, 0, Body::Reset { seed: 5 })).await;
    let silent = 3u32;
    for expected_step in 0..4u64 {
        // Ten observations for this step; everyone but obstacle 3 answers.
        for _ in 0..10 {
            let f = next(&obs).await;
            assert_eq!(f.header.step, expected_step);
            let Body::Observation { obstacle } = f.header.body else { panic!("{f:?}") };
            assert_eq!(f.array("observation").unwrap().len(), 6 + 4 * 9 + 8 * 7);
            if obstacle != silent {
                send_action(&s, "d", obstacle, f.header.episode, f.header.step, [0.05, 0.0]).await;
            }
        }
        let e = next(&events).await;
        match e.header.body {
            Body::Event(Event::TimedOut { obstacles, .. }) => assert_eq!(obstacles, vec![silent]),
            other => panic!("expected a timeout, got {other:?}"),
        }
        // The step waited for its deadline: the first deadline is armed at the reset, each
        // next one when the step before is taken, so timeout k cannot come before k + 1
        // deadlines have passed since the reset was sent.
        let waited = reset_sent.elapsed();
        assert!(waited >= deadline * (expected_step as u32 + 1), "timeout {expected_step} after only {waited:?}");
        assert_eq!(e.header.step, expected_step, "the timeout reports the step it concerns");
    }
    // The daemon's own count: the world stepped four times, each time at a deadline.
    let spec = request(&s, &keys::world_ctl("default", "d"), &Frame::new("d", 0, 0, Body::Spec {})).await;
    assert_eq!(spec.header.step, 4);
    daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_steps_as_soon_as_all_actions_arrive_and_rejects_bad_ones() {
    let daemon = Daemon::start(ServeConfig::default()).await;
    let s = client(&daemon.endpoint).await;
    wait_for_daemon(&s, "default").await;
    let obs = s.declare_subscriber("envopt/default/q/obs/*").await.unwrap();
    let events = s.declare_subscriber(keys::events("default", "q")).await.unwrap();
    // A deadline far beyond the test's timeouts: a step can only come from all actions.
    request(&s, &keys::namespace_ctl("default"), &create("q", Mode::Lockstep, 60_000, 50)).await;
    request(&s, &keys::world_ctl("default", "q"), &Frame::new("q", 0, 0, Body::Reset { seed: 1 })).await;
    for _ in 0..10 {
        next(&obs).await;
    }
    // Rejected: stale step, future step, unknown obstacle, NaN, over the limit, a duplicate.
    send_action(&s, "q", 0, 1, 0, [0.01, 0.0]).await; // accepted
    send_action(&s, "q", 0, 1, 0, [0.02, 0.0]).await; // duplicate
    send_action(&s, "q", 1, 1, 7, [0.0, 0.0]).await; // future
    send_action(&s, "q", 2, 0, 0, [0.0, 0.0]).await; // stale episode
    send_action(&s, "q", 99, 1, 0, [0.0, 0.0]).await; // unknown obstacle
    send_action(&s, "q", 3, 1, 0, [f32::NAN, 0.0]).await;
    send_action(&s, "q", 4, 1, 0, [0.5, 0.0]).await; // over the limit
    let mut codes = Vec::new();
    for _ in 0..6 {
        match next(&events).await.header.body {
            Body::Event(Event::Rejected { code, .. }) => codes.push(code),
            other => panic!("expected a rejection, got {other:?}"),
        }
    }
    assert_eq!(
        codes,
        vec![
            ErrorCode::StaleMessage,
            ErrorCode::StaleMessage,
            ErrorCode::StaleMessage,
            ErrorCode::InvalidAction,
            ErrorCode::InvalidAction,
            ErrorCode::InvalidAction
        ]
    );
    // Nothing stepped: the spec still reports step 0.
    let spec = request(&s, &keys::world_ctl("default", "q"), &Frame::new("q", 0, 0, Body::Spec {})).await;
    assert_eq!(spec.header.step, 0);
    // Now everyone else answers: the world steps at once.
    let t = Instant::now();
    for j in 1..10 {
        send_action(&s, "q", j, 1, 0, [0.0, 0.05]).await;
    }
    let f = next(&obs).await;
    assert_eq!(f.header.step, 1);
    assert!(t.elapsed() < Duration::from_secs(2));
    daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn realtime_steps_at_its_rate_and_the_latest_action_wins() {
    let daemon = Daemon::start(ServeConfig::default()).await;
    let s = client(&daemon.endpoint).await;
    wait_for_daemon(&s, "default").await;
    let state = s.declare_subscriber(keys::state("default", "r")).await.unwrap();
    request(&s, &keys::namespace_ctl("default"), &create("r", Mode::Realtime, 500, 20)).await;
    request(&s, &keys::world_ctl("default", "r"), &Frame::new("r", 0, 0, Body::Reset { seed: 2 })).await;
    let first = next(&state).await; // the reset's state
                                    // Every obstacle asks first to stay, then (the latest, which must win) to head for the
                                    // centre at 0.08 m/s.
    let positions = first.array("obstacles").unwrap().to_f32().unwrap();
    for j in 0..10u32 {
        let (x, y) = (positions[j as usize * 6], positions[j as usize * 6 + 1]);
        let (dx, dy) = (5.0 - x, 5.0 - y);
        let n = (dx * dx + dy * dy).sqrt().max(1e-6);
        send_action(&s, "r", j, 1, first.header.step, [0.0, 0.0]).await;
        send_action(&s, "r", j, 1, first.header.step, [0.08 * dx / n, 0.08 * dy / n]).await;
    }
    let started = Instant::now();
    let mut last = first;
    let mut fastest = 0.0f32;
    while started.elapsed() < Duration::from_millis(400) {
        last = next(&state).await;
        // The fastest obstacle (some are stopped by their neighbours).
        let o = last.array("obstacles").unwrap().to_f32().unwrap();
        for j in 0..10 {
            fastest = fastest.max((o[j * 6 + 2].powi(2) + o[j * 6 + 3].powi(2)).sqrt());
        }
    }
    let steps = last.header.step;
    // 400 ms at 20 ms per step: about 20 steps (a loaded CI machine may do fewer).
    assert!((5..=30).contains(&steps), "{steps} steps in 400 ms");
    // The actuator reaches the latest request, 0.08 m/s, within its acceleration limit.
    assert!((fastest - 0.08).abs() < 1e-5, "the latest actions (0.08 m/s) were not applied: fastest {fastest}");
    daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_namespaces_see_zero_cross_talk() {
    let daemon =
        Daemon::start(ServeConfig { namespaces: vec!["alpha".into(), "beta".into()], ..ServeConfig::default() }).await;
    let s = client(&daemon.endpoint).await;
    wait_for_daemon(&s, "alpha").await;
    wait_for_daemon(&s, "beta").await;
    let beta_traffic = s.declare_subscriber("envopt/beta/**").await.unwrap();
    for ns in ["alpha", "beta"] {
        let c = requests::create("w", "online_continuous").frame();
        request(&s, &keys::namespace_ctl(ns), &c).await;
    }
    let ctl = keys::world_ctl("alpha", "w");
    request(&s, &ctl, &Frame::new("w", 0, 0, Body::Reset { seed: 1 })).await;
    for t in 0..5u64 {
        let f = Frame::new("w", 1, t, Body::Step { worlds: vec![WorldRef { world: "w".into(), episode: 1, step: t }] })
            .with(Array::f32("actions", &[10, 2], &[0.01; 20]));
        request(&s, &ctl, &f).await;
    }
    // Nothing of alpha's reached beta's keys.
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(beta_traffic.try_recv().unwrap().is_none(), "alpha's traffic leaked into beta");
    // beta's world never stepped; its own publications do arrive.
    let spec = request(&s, &keys::world_ctl("beta", "w"), &Frame::new("w", 0, 0, Body::Spec {})).await;
    assert_eq!((spec.header.episode, spec.header.step), (0, 0));
    request(&s, &keys::world_ctl("beta", "w"), &Frame::new("w", 0, 0, Body::Reset { seed: 1 })).await;
    let got =
        tokio::time::timeout(TIMEOUT, beta_traffic.recv_async()).await.expect("beta's own state arrives").unwrap();
    assert!(got.key_expr().as_str().starts_with("envopt/beta/w/"));
    daemon.stop().await;
}
