//! One client cannot freeze the daemon over zenoh: realtime crowds do not starve queries, a long
//! request in one namespace does not hold up another, and oversized messages are refused or
//! dropped without being queued.

mod common;

use std::time::{Duration, Instant};

use common::*;
use envopt::service::{Limits, ServeConfig};
use envopt_protocol::*;

/// The tests here load the machine on purpose (a realtime crowd, long steps, token floods) and
/// time hellos meanwhile: they run one at a time, so that one's load is not another's latency.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

async fn hello_latency(s: &zenoh::Session, ns: &str) -> Duration {
    let t = Instant::now();
    let reply = request(s, &keys::namespace_ctl(ns), &requests::hello("probe")).await;
    assert!(matches!(reply.header.body, Body::HelloReply { .. }), "{reply:?}");
    t.elapsed()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_crowd_of_fast_realtime_worlds_does_not_starve_queries() {
    let _serial = SERIAL.lock().await;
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
    let _serial = SERIAL.lock().await;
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
    let _serial = SERIAL.lock().await;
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

/// A navigation of about a second inside one step request, within the default `--max-work`
/// (14 bodies × 280 000 steps = 3.92 M body-steps).
const CRAWL: &str =
    "[offline]\nrounds = 0\nagent_max_speed = 0.0000001\nagent_pref_speed = 0.0000001\nmax_steps = 280000\n";

/// Sends a request without waiting for its reply; the receiver gets the one reply.
async fn send(
    s: &zenoh::Session,
    key: &str,
    frame: &Frame,
) -> zenoh::handlers::FifoChannelHandler<zenoh::query::Reply> {
    s.get(key)
        .payload(encode(frame))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .timeout(Duration::from_secs(90))
        .await
        .unwrap()
}

async fn reply_of(r: zenoh::handlers::FifoChannelHandler<zenoh::query::Reply>) -> Frame {
    let reply = tokio::time::timeout(Duration::from_secs(90), r.recv_async()).await.expect("a reply in time").unwrap();
    decode(&reply.result().expect("a reply, not an error").payload().to_bytes()).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_clients_pipelined_steps_do_not_hold_up_another_clients_requests() {
    let _serial = SERIAL.lock().await;
    let daemon = Daemon::start(ServeConfig::default()).await;
    let hostile = client(&daemon.endpoint).await;
    let calm = client(&daemon.endpoint).await;
    wait_for_daemon(&hostile, "default").await;
    wait_for_daemon(&calm, "default").await;
    let ns = keys::namespace_ctl("default");
    // The probe: 20 offline worlds, each step of which runs a navigation of ~1 s, stepped at
    // once by one client; and 5 more steps pipelined on one world (reset, step, reset, …).
    let mut episodes = vec![];
    for k in 0..21 {
        let w = format!("slow{k}");
        let c = requests::create(&w, "offline_grid").with_config(CRAWL);
        assert!(matches!(request(&hostile, &ns, &c.frame()).await.header.body, Body::Created { .. }));
        episodes.push(request(&hostile, &keys::world_ctl("default", &w), &requests::reset(&w, k)).await.header.episode);
    }
    let c = requests::create("mine", "online_continuous");
    assert!(matches!(request(&calm, &ns, &c.frame()).await.header.body, Body::Created { .. }));
    let mine = keys::world_ctl("default", "mine");
    let reset = request(&calm, &mine, &requests::reset("mine", 0)).await;
    let t0 = Instant::now();
    let mut pending = vec![];
    for (k, episode) in episodes.iter().enumerate().take(20) {
        let w = format!("slow{k}");
        pending
            .push(send(&hostile, &keys::world_ctl("default", &w), &requests::step(&w, *episode, 0, &[0.0], 1)).await);
    }
    let one = keys::world_ctl("default", "slow20");
    for (k, episode) in (episodes[20]..).take(5).enumerate() {
        pending.push(send(&hostile, &one, &requests::step("slow20", episode, 0, &[0.0], 1)).await);
        pending.push(send(&hostile, &one, &requests::reset("slow20", 100 + k as u64)).await);
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut worst_hello = Duration::ZERO;
    for _ in 0..3 {
        worst_hello = worst_hello.max(hello_latency(&calm, "default").await);
    }
    // Another world's step waits its turn behind the 20 worlds' lanes (per-world fairness; the
    // 5 queued on slow20 count once): it is answered, not starved.
    let t = Instant::now();
    let frame = requests::step("mine", reset.header.episode, 0, &[0.0; 20], 2);
    let stepped = envopt::client::call(&calm, &mine, &frame, Duration::from_secs(90)).await.unwrap();
    let calm_step = t.elapsed();
    assert!(matches!(stepped.header.body, Body::StepReply { .. }), "{stepped:?}");
    let mut answered = 0;
    for r in pending {
        let f = reply_of(r).await;
        assert!(!matches!(f.header.body, Body::Error { .. }), "{f:?}");
        answered += 1;
    }
    let busy = t0.elapsed();
    eprintln!(
        "30 pipelined requests (25 steps of ~1 s) took {busy:?}; meanwhile another client's hello: worst \
         {worst_hello:?}, its step: {calm_step:?}"
    );
    assert_eq!(answered, 30, "every pipelined request is answered");
    assert!(busy > Duration::from_secs(8), "the steps were too short to tell ({busy:?})");
    assert!(worst_hello <= Duration::from_millis(1500), "a hello waited {worst_hello:?} behind another client's steps");
    daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_junk_owner_tokens_is_capped_and_requests_keep_being_answered() {
    let _serial = SERIAL.lock().await;
    let limits = Limits { owner_tokens: 4096, ..Limits::default() };
    let daemon = Daemon::start(ServeConfig { limits, ..ServeConfig::default() }).await;
    let junk = client(&daemon.endpoint).await;
    let calm = client(&daemon.endpoint).await;
    wait_for_daemon(&calm, "default").await;
    // A third session watches the tokens (one that subscribes to them waits for zenoh to route
    // each to it; the calm client does not).
    let watcher = client(&daemon.endpoint).await;
    let seen = watcher.liveliness().declare_subscriber(keys::all_owner_tokens("default")).await.unwrap();
    let flood = tokio::spawn(async move {
        let t = Instant::now();
        let mut tokens = Vec::new();
        for k in 0..6000 {
            let key = keys::owner_token("default", &format!("junk{k}"), "s");
            tokens.push(junk.liveliness().declare_token(key).await.unwrap());
        }
        (t.elapsed(), tokens, junk)
    });
    let mut worst = Duration::ZERO;
    while !flood.is_finished() {
        worst = worst.max(hello_latency(&calm, "default").await);
    }
    let (took, tokens, junk) = tokio::time::timeout(Duration::from_secs(60), flood).await.unwrap().unwrap();
    // The daemon (the router) has taken in the tokens once this client has seen them all:
    // declarations reach subscribers seconds after they were made.
    for _ in 0..6000 {
        tokio::time::timeout(Duration::from_secs(60), seen.recv_async()).await.expect("every token is routed").unwrap();
    }
    // Undeclared now: at the end the 6 000 tokens go, and a subscriber nobody reads would block
    // zenoh's thread on its full channel, and with it the sessions' close (seen once in CI: the
    // test hung in Session::drop).
    seen.undeclare().await.unwrap();
    watcher.close().await.unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    worst = worst.max(hello_latency(&calm, "default").await);
    eprintln!("6 000 junk owner tokens declared in {took:?}; hello meanwhile: worst {worst:?}");
    assert!(worst < Duration::from_secs(1), "a hello waited {worst:?} during the token flood");
    let report = daemon.stop().await;
    drop(tokens);
    drop(junk);
    assert_eq!(report.refused_tokens, 6000 - 4096, "{report:?}");
}
