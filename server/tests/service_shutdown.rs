//! The `envopt serve` binary: comes up, serves, and on SIGTERM (or SIGINT) under load finishes
//! the step in flight and exits 0 within 2 s; exits within 2 s even in the middle of a long
//! request; and answers a retried step after a lost reply.

mod common;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use envopt_protocol::*;

fn spawn(endpoint: &str) -> Child {
    spawn_with(endpoint, &[])
}

fn spawn_with(endpoint: &str, extra: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_envopt"))
        .args(["serve", "--listen", endpoint, "--namespace", "default"])
        .args(extra)
        .env("RUST_LOG", "warn,envopt=info")
        .stdout(Stdio::null())
        // Not piped: an undrained pipe would block the daemon's logging.
        .stderr(Stdio::null())
        .spawn()
        .expect("start envopt serve")
}

fn signal(child: &Child, name: &str) {
    let ok = Command::new("kill").args([&format!("-{name}"), &child.id().to_string()]).status().unwrap().success();
    assert!(ok, "kill -{name} failed");
}

/// After `kill -STOP`: waits (at most 2 s) until every thread of `child` shows as stopped in
/// /proc, so that a request sent next cannot be answered by a thread that had not stopped yet.
fn wait_stopped(child: &Child) {
    let start = Instant::now();
    let tasks = format!("/proc/{}/task", child.id());
    let stopped = |stat: &str| {
        stat.rsplit(')').next().and_then(|rest| rest.split_whitespace().next()).is_some_and(|st| st == "T" || st == "t")
    };
    while start.elapsed() < Duration::from_secs(2) {
        let all = std::fs::read_dir(&tasks).is_ok_and(|d| {
            d.filter_map(Result::ok)
                .all(|t| std::fs::read_to_string(t.path().join("stat")).map(|s| stopped(&s)).unwrap_or(true))
        });
        if all {
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("the daemon's threads did not all stop within 2 s of SIGSTOP");
}

/// Waits for the child to exit, at most `limit`.
fn wait_exit(child: &mut Child, limit: Duration) -> Option<std::process::ExitStatus> {
    let start = Instant::now();
    while start.elapsed() < limit {
        if let Some(status) = child.try_wait().unwrap() {
            return Some(status);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    None
}

/// Sends `sig` and waits for the exit, at most 5 s (then kills the child); returns the status
/// (None: it did not exit) and the time the exit took.
async fn terminate(mut child: Child, sig: &str) -> (Option<std::process::ExitStatus>, Duration) {
    let t = Instant::now();
    signal(&child, sig);
    let status = tokio::task::spawn_blocking(move || {
        let status = wait_exit(&mut child, Duration::from_secs(5));
        if status.is_none() {
            let _ = child.kill();
        }
        status
    })
    .await
    .unwrap();
    (status, t.elapsed())
}

async fn shutdown_under_load(sig: &str) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let child = spawn(&endpoint);
    let s = client(&endpoint).await;
    wait_for_daemon(&s, "default").await;
    let ns = keys::namespace_ctl("default");
    let worlds: Vec<String> = (0..32).map(|k| format!("L{k}")).collect();
    for w in &worlds {
        let c = requests::create(w, "online_continuous").frame();
        request(&s, &ns, &c).await;
        request(&s, &keys::world_ctl("default", w), &Frame::new(w, 0, 0, Body::Reset { seed: 1 })).await;
    }
    // Load: batched steps of 32 worlds back to back from a second task.
    let load = {
        let s = s.clone();
        let worlds = worlds.clone();
        tokio::spawn(async move {
            // All worlds share seed and actions, so their episodes end together; then reset.
            let (mut episode, mut step, mut served) = (1u64, 0u64, 0u64);
            loop {
                let refs: Vec<WorldRef> = worlds.iter().map(|w| WorldRef { world: w.clone(), episode, step }).collect();
                let f = Frame::new("", 0, 0, Body::Step { worlds: refs }).with(Array::f32(
                    "actions",
                    &[320, 2],
                    &[0.01; 640],
                ));
                let replies = match s
                    .get(keys::namespace_ctl("default"))
                    .payload(encode(&f))
                    .timeout(Duration::from_secs(2))
                    .await
                {
                    Ok(r) => r,
                    Err(_) => return served,
                };
                let reply = match tokio::time::timeout(Duration::from_secs(3), replies.recv_async()).await {
                    Ok(Ok(reply)) => reply,
                    _ => return served,
                };
                let Some(f) = reply.result().ok().and_then(|s| decode(&s.payload().to_bytes()).ok()) else {
                    return served;
                };
                let outcomes = match f.header.body {
                    Body::StepReply { .. } => step_reply::outcomes(&f).expect("a step reply"),
                    // A request still queued when the daemon stopped: answered, not dropped.
                    Body::Error { code: ErrorCode::ShuttingDown, .. } => return served,
                    other => panic!("load step failed: {other:?}"),
                };
                served += 1;
                step += 1;
                if outcomes[0].terminated || outcomes[0].truncated {
                    for w in &worlds {
                        let r = Frame::new(w, 0, 0, Body::Reset { seed: 1 });
                        match s
                            .get(keys::world_ctl("default", w))
                            .payload(encode(&r))
                            .timeout(Duration::from_secs(2))
                            .await
                        {
                            Ok(replies) => {
                                let _ = tokio::time::timeout(Duration::from_secs(3), replies.recv_async()).await;
                            }
                            Err(_) => return served,
                        }
                    }
                    episode += 1;
                    step = 0;
                }
            }
        })
    };
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (status, took) = terminate(child, sig).await;
    let status = status.expect("the daemon did not exit within 5 s");
    assert!(status.success(), "exit status {status:?}");
    assert!(took < Duration::from_secs(2), "shutdown took {took:?}");
    let steps = tokio::time::timeout(Duration::from_secs(10), load).await.expect("load task ends").unwrap();
    assert!(steps > 5, "the load did not run ({steps} batched steps)");
    eprintln!("{sig}: exited 0 after {took:?}, {steps} batched steps of 32 worlds served");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_under_load_exits_zero_within_two_seconds() {
    shutdown_under_load("TERM").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigint_under_load_exits_zero_within_two_seconds() {
    shutdown_under_load("INT").await;
}

#[test]
fn bad_serve_arguments_are_one_line_errors() {
    for (args, needle) in [
        (vec!["serve", "--namespace", "a*b"], "namespace"),
        (vec!["serve", "--mode", "turbo"], "--mode"),
        (vec!["serve", "--deadline-ms", "0"], "--deadline-ms"),
        (vec!["serve", "--listen", "carrier-pigeon/1.2.3.4"], "listen"),
        (vec!["serve", "--max-work", "0"], "--max-work"),
        (vec!["serve", "--max-request-bytes", "100000000"], "--max-request-bytes"),
        (vec!["serve", "--max-tick-rate", "nan"], "--max-tick-rate"),
        (vec!["serve", "--max-owner-worlds", "0"], "--max-owner-worlds"),
        (vec!["serve", "--lease-grace-ms", "0"], "--lease-grace-ms"),
        (vec!["serve", "--zenoh-config", "/nonexistent/zenoh.json5"], "--zenoh-config /nonexistent/zenoh.json5"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_envopt")).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        let last = err.trim_end().lines().last().unwrap_or("");
        assert!(last.starts_with("error: ") && last.contains(needle), "{args:?}: {err}");
    }
}

/// Sends a query and waits for its reply at most `limit`; `None` when none came.
async fn try_request(s: &zenoh::Session, key: &str, frame: &Frame, limit: Duration) -> Option<Frame> {
    let replies = s
        .get(key)
        .payload(encode(frame))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .timeout(limit)
        .await
        .ok()?;
    let reply = tokio::time::timeout(limit + Duration::from_millis(200), replies.recv_async()).await.ok()?.ok()?;
    decode(&reply.result().ok()?.payload().to_bytes()).ok()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_in_the_middle_of_a_long_request_exits_within_two_seconds() {
    // An offline navigation that runs for minutes inside one step (allowed by a raised
    // --max-work): SIGTERM must still end the daemon within 2 s.
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let child = spawn_with(&endpoint, &["--max-work", "1000000000000"]);
    let s = client(&endpoint).await;
    wait_for_daemon(&s, "default").await;
    let crawl =
        "[offline]\nrounds = 0\nagent_max_speed = 0.0000001\nagent_pref_speed = 0.0000001\nmax_steps = 100000000\n";
    let created = request(
        &s,
        &keys::namespace_ctl("default"),
        &requests::create("slow", "offline_grid").with_config(crawl).frame(),
    )
    .await;
    assert!(matches!(created.header.body, Body::Created { .. }), "{created:?}");
    let reset = request(&s, &keys::world_ctl("default", "slow"), &requests::reset("slow", 0)).await;
    let step = requests::step("slow", reset.header.episode, 0, &[0.0], 1);
    let long = {
        let s = s.clone();
        tokio::spawn(async move {
            try_request(&s, &keys::world_ctl("default", "slow"), &step, Duration::from_secs(20)).await
        })
    };
    tokio::time::sleep(Duration::from_millis(700)).await;
    assert!(!long.is_finished(), "the long step should still be running");
    let (status, took) = terminate(child, "TERM").await;
    assert!(status.is_some(), "the daemon did not exit within 5 s of SIGTERM");
    assert!(took < Duration::from_secs(2), "SIGTERM took {took:?}");
    eprintln!("SIGTERM during a long step: exited ({status:?}) after {took:?}");
    long.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_step_retried_after_a_lost_reply_gets_its_reply() {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut child = spawn(&endpoint);
    let s = client(&endpoint).await;
    wait_for_daemon(&s, "default").await;
    let ctl = keys::world_ctl("default", "w");
    request(&s, &keys::namespace_ctl("default"), &requests::create("w", "online_continuous").frame()).await;
    let episode = request(&s, &ctl, &requests::reset("w", 5)).await.header.episode;
    let actions: Vec<f32> = (0..20).map(|k| if k % 2 == 0 { 0.05 } else { -0.05 }).collect();
    let step = requests::step("w", episode, 0, &actions, 2);

    // The same world, simulated here.
    let mut local = envopt::service::world_entry::WorldEntry::new(
        "w",
        envopt::scenarios::ScenarioKind::OnlineContinuous,
        &envopt::scenarios::ScenarioConfig::default(),
        Mode::Centralized,
    )
    .unwrap();
    local.reset(5).unwrap();
    let expected = local.apply(&local.parse_actions(&actions).unwrap()).unwrap();

    // The daemon stops; the client gives up on the step; the daemon resumes and applies it.
    signal(&child, "STOP");
    wait_stopped(&child);
    let lost = try_request(&s, &ctl, &step, Duration::from_millis(800)).await;
    signal(&child, "CONT");
    assert!(lost.is_none(), "the reply should have been lost: {lost:?}");
    tokio::time::sleep(Duration::from_millis(300)).await;
    // The retry gets the step's reply, not `stale_message`, and the world stepped once.
    let retry = request(&s, &ctl, &step).await;
    let worlds = step_reply::outcomes(&retry).unwrap_or_else(|e| panic!("retry: {e}: {retry:?}"));
    assert_eq!(worlds[0].step, 1);
    assert_eq!(worlds[0].info.state_hash, expected.info.state_hash);
    assert_eq!(retry.array("observations").unwrap().to_f32().unwrap(), expected.observations);
    let spec = request(&s, &ctl, &requests::spec("w")).await;
    assert_eq!(spec.header.step, 1, "the world stepped exactly once");
    // And the episode goes on.
    let next = request(&s, &ctl, &requests::step("w", episode, 1, &actions, 2)).await;
    assert!(matches!(next.header.body, Body::StepReply { .. }), "{next:?}");
    signal(&child, "TERM");
    let status = tokio::task::spawn_blocking(move || wait_exit(&mut child, Duration::from_secs(5))).await.unwrap();
    assert!(status.is_some_and(|s| s.success()), "{status:?}");
}
