//! One client cannot freeze the daemon over zenoh: realtime crowds do not starve queries, a long
//! request in one namespace does not hold up another, and oversized messages are refused or
//! dropped without being queued.

mod common;

use std::time::{Duration, Instant};

use common::*;
use envopt::service::{Limits, ServeConfig};
use envopt_protocol::*;

async fn hello_latency(s: &zenoh::Session, ns: &str) -> Duration {
    let t = Instant::now();
    let reply = request(s, &keys::namespace_ctl(ns), &requests::hello("probe")).await;
    assert!(matches!(reply.header.body, Body::HelloReply { .. }), "{reply:?}");
    t.elapsed()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_crowd_of_fast_realtime_worlds_does_not_starve_queries() {
    // 300 000 ticks/s: far beyond the default realtime quotas (256 worlds, 2000 ticks/s),
    // which are raised here to check the loop's fairness under such a crowd.
    let limits = envopt::service::Limits { realtime_worlds: 300, tick_rate: 300_000.0, ..Default::default() };
    let daemon = Daemon::start(ServeConfig { limits, ..ServeConfig::default() }).await;
    let s = client(&daemon.endpoint).await;
    wait_for_daemon(&s, "default").await;
    let ns = keys::namespace_ctl("default");
    // The probe: 300 realtime worlds ticking every millisecond (each tick takes longer than
    // that, so ticks are always due).
    for k in 0..300 {
        let w = format!("rt{k}");
        let c = requests::create(&w, "online_continuous")
            .with_config("[online]\nmax_steps = 100000\n")
            .with_mode(Mode::Realtime)
            .with_period_ms(1);
        assert!(matches!(request(&s, &ns, &c.frame()).await.header.body, Body::Created { .. }));
        request(&s, &keys::world_ctl("default", &w), &requests::reset(&w, k)).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let step_of = |w: &'static str| {
        let s = s.clone();
        async move { request(&s, &keys::world_ctl("default", w), &requests::spec(w)).await.header.step }
    };
    let before = step_of("rt0").await;
    let mut worst = Duration::ZERO;
    for _ in 0..10 {
        worst = worst.max(hello_latency(&s, "default").await);
    }
    // The worlds really ticked meanwhile.
    let after = step_of("rt0").await;
    assert!(after > before + 5, "the realtime worlds did not tick during the hellos ({before} -> {after})");
    let spec = request(&s, &keys::world_ctl("default", "rt0"), &requests::spec("rt0")).await;
    eprintln!("hello under 300 realtime worlds at 1 ms: worst {worst:?}, rt0 at step {}", spec.header.step);
    assert!(worst < Duration::from_secs(1), "a hello took {worst:?}");
    daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn long_requests_in_other_namespaces_do_not_hold_up_this_one() {
    // Two namespaces busy with long requests, as many as the runtime has workers: the third
    // is still served at once.
    let busy = ["busy1", "busy2"];
    let config = ServeConfig {
        namespaces: vec!["busy1".into(), "busy2".into(), "calm".into()],
        limits: Limits { work_per_request: u64::MAX, ..Limits::default() },
        ..ServeConfig::default()
    };
    let daemon = Daemon::start(config).await;
    let s = client(&daemon.endpoint).await;
    for ns in ["busy1", "busy2", "calm"] {
        wait_for_daemon(&s, ns).await;
    }
    // A navigation of several seconds inside one step request.
    let crawl =
        "[offline]\nrounds = 0\nagent_max_speed = 0.0000001\nagent_pref_speed = 0.0000001\nmax_steps = 400000\n";
    let mut long = Vec::new();
    for ns in busy {
        let c = requests::create("slow", "offline_grid").with_config(crawl);
        assert!(matches!(request(&s, &keys::namespace_ctl(ns), &c.frame()).await.header.body, Body::Created { .. }));
        let ctl = keys::world_ctl(ns, "slow");
        let episode = request(&s, &ctl, &requests::reset("slow", 0)).await.header.episode;
        let s = s.clone();
        long.push(tokio::spawn(async move {
            let t = Instant::now();
            let replies = s
                .get(&ctl)
                .payload(encode(&requests::step("slow", episode, 0, &[0.0], 1)))
                .timeout(Duration::from_secs(60))
                .await
                .unwrap();
            let reply = tokio::time::timeout(Duration::from_secs(60), replies.recv_async()).await;
            assert!(matches!(reply, Ok(Ok(_))), "the long step got no reply");
            t.elapsed()
        }));
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(long.iter().all(|l| !l.is_finished()), "the long steps should still be running");
    let mut worst = Duration::ZERO;
    for _ in 0..5 {
        worst = worst.max(hello_latency(&s, "calm").await);
    }
    assert!(long.iter().all(|l| !l.is_finished()), "the long steps ended too soon to tell");
    let mut took = Duration::ZERO;
    for l in long {
        took = took.max(tokio::time::timeout(Duration::from_secs(90), l).await.expect("long step ends").unwrap());
    }
    eprintln!("hello in a third namespace during two {took:?} steps: worst {worst:?}");
    assert!(worst < Duration::from_millis(500), "a hello waited {worst:?} for other namespaces");
    daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn oversized_requests_are_refused_and_oversized_actions_dropped() {
    let limits = Limits { request_bytes: 1 << 20, action_bytes: 4096, ..Limits::default() };
    let daemon = Daemon::start(ServeConfig { limits, ..ServeConfig::default() }).await;
    let s = client(&daemon.endpoint).await;
    wait_for_daemon(&s, "default").await;
    let ns = keys::namespace_ctl("default");
    let c = requests::create("w", "online_continuous").with_mode(Mode::Lockstep);
    request(&s, &ns, &c.frame()).await;
    let episode = request(&s, &keys::world_ctl("default", "w"), &requests::reset("w", 1)).await.header.episode;
    // 2 MiB of padding in a hello: refused by name, without being queued.
    let mut big = encode(&requests::hello("big"));
    big.resize(2 << 20, 0);
    let reply = decode(&request_raw(&s, &ns, big).await).unwrap();
    let (code, message) = expect_error(&reply);
    assert_eq!(code, ErrorCode::LimitExceeded);
    assert!(message.contains("--max-request-bytes = 1048576") && message.contains("2097152"), "{message}");
    // An action padded to 64 KiB is dropped; a normal one is taken.
    let mut fat = encode(&requests::action("w", episode, 0, 0, &[0.0, 0.0]));
    fat.resize(64 << 10, 0);
    s.put(keys::action("default", "w", 0), fat).await.unwrap();
    s.put(keys::action("default", "w", 1), encode(&requests::action("w", episode, 0, 1, &[0.0, 0.0]))).await.unwrap();
    assert!(hello_latency(&s, "default").await < TIMEOUT);
    tokio::time::sleep(Duration::from_millis(200)).await;
    let report = daemon.stop().await;
    assert_eq!(report.oversized, 2, "{report:?}");
    assert_eq!(report.actions, 1, "only the normal action reached the loop: {report:?}");
}
