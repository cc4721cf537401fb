//! The `envopt serve` binary: comes up, serves, and on SIGTERM (or SIGINT) under load finishes
//! the step in flight and exits 0 within 2 s.

mod common;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use envopt_protocol::*;

fn spawn(endpoint: &str) -> Child {
    Command::new(env!("CARGO_BIN_EXE_envopt"))
        .args(["serve", "--listen", endpoint, "--namespace", "default"])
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

async fn shutdown_under_load(sig: &str) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut child = spawn(&endpoint);
    let s = client(&endpoint).await;
    wait_for_daemon(&s, "default").await;
    let ns = keys::namespace_ctl("default");
    let worlds: Vec<String> = (0..32).map(|k| format!("L{k}")).collect();
    for w in &worlds {
        let c = Frame::new(
            "",
            0,
            0,
            Body::Create {
                world: w.clone(),
                scenario: "online_continuous".into(),
                config: None,
                mode: None,
                deadline_ms: None,
                period_ms: None,
            },
        );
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
                    Body::StepReply { worlds } => worlds,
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
    let took = t.elapsed();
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
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_envopt")).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        let last = err.trim_end().lines().last().unwrap_or("");
        assert!(last.starts_with("error: ") && last.contains(needle), "{args:?}: {err}");
    }
}
