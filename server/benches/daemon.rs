//! Daemon benchmarks over real zenoh on loopback; prints one JSON line per measurement.
//!
//! - `step_latency`: one step of the online scenario (4 agents, 14 obstacles) through the world
//!   control key, from a Rust client, against a raw zenoh query/reply echo of the same request
//!   and reply sizes served the same way (a router session of its own), sampled alternately;
//!   p50 / p90 and the p50 ratio (target ≤ 1.3).
//! - `batched`: 1, 16, 64 and 256 worlds per step request: env-steps per second.
//! - `decentralized`: a lockstep world whose 14 obstacles are answered by 14 separate zenoh
//!   sessions, each on its own observation key: per-step latency p50 / p90.

use std::time::{Duration, Instant};

use envopt::service::{serve, ServeConfig};
use envopt_protocol::*;
use zenoh::qos::CongestionControl;

const TIMEOUT: Duration = Duration::from_secs(10);

fn free_endpoint() -> String {
    format!("tcp/127.0.0.1:{}", std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port())
}

async fn open(mode: &str, listen: Option<&str>, connect: Option<&str>) -> zenoh::Session {
    let deadline = Instant::now() + TIMEOUT;
    loop {
        let mut c = zenoh::Config::default();
        c.insert_json5("mode", &format!("\"{mode}\"")).unwrap();
        c.insert_json5("scouting/multicast/enabled", "false").unwrap();
        if let Some(l) = listen {
            c.insert_json5("listen/endpoints", &format!("[\"{l}\"]")).unwrap();
        }
        if let Some(e) = connect {
            c.insert_json5("connect/endpoints", &format!("[\"{e}\"]")).unwrap();
        }
        match zenoh::open(c).await {
            Ok(s) => return s,
            Err(_) if Instant::now() < deadline => tokio::time::sleep(Duration::from_millis(50)).await,
            Err(e) => panic!("{e}"),
        }
    }
}

async fn request_bytes(s: &zenoh::Session, key: &str, payload: Vec<u8>) -> Vec<u8> {
    envopt::client::query(s, key, payload, TIMEOUT).await.unwrap()
}

async fn request(s: &zenoh::Session, key: &str, f: &Frame) -> Frame {
    envopt::client::request(s, key, f, TIMEOUT).await.unwrap_or_else(|e| panic!("{e}"))
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn online(obstacles: usize) -> String {
    format!("[online]\nobstacles = {obstacles}\nmax_steps = 100000000\n")
}

async fn create(s: &zenoh::Session, world: &str, config: String, mode: Option<Mode>) -> Spec {
    let c = requests::Create {
        mode,
        ..requests::create(world, "online_continuous").with_config(&config).with_deadline_ms(5_000)
    }
    .frame();
    match request(s, &keys::namespace_ctl("default"), &c).await.header.body {
        Body::Created { spec } => spec,
        other => panic!("{other:?}"),
    }
}

fn step_frame(worlds: &[String], step: u64, actions: &[f32], rows: u32) -> Frame {
    // (Step frames of the latency measurement: one world, episode 1.)
    let refs = worlds.iter().map(|w| WorldRef { world: w.clone(), episode: 1, step }).collect();
    let world = if worlds.len() == 1 { worlds[0].as_str() } else { "" };
    Frame::new(world, 1, step, Body::Step { worlds: refs }).with(Array::f32("actions", &[rows, 2], actions))
}

async fn step_latency(client: &zenoh::Session) {
    create(client, "lat", online(14), None).await;
    let ctl = keys::world_ctl("default", "lat");
    request(client, &ctl, &Frame::new("lat", 0, 0, Body::Reset { seed: 1 })).await;
    let actions = vec![0.0f32; 28];
    let worlds = vec!["lat".to_string()];
    // Sizes of a real step, for the echo.
    let req = encode(&step_frame(&worlds, 0, &actions, 14));
    let reply_len = request_bytes(client, &ctl, req.clone()).await.len();
    let request_len = req.len();
    // The echo: its own router session with a queryable replying `reply_len` bytes.
    let echo_ep = free_endpoint();
    let echo_router = open("router", Some(&echo_ep), None).await;
    let echo_q = echo_router.declare_queryable("bench/echo").await.unwrap();
    let echo_task = tokio::spawn(async move {
        let payload = vec![7u8; reply_len];
        while let Ok(q) = echo_q.recv_async().await {
            let _ = q.reply("bench/echo", payload.clone()).await;
        }
    });
    let echo_client = open("client", None, Some(&echo_ep)).await;
    let (mut envopt, mut echo) = (Vec::new(), Vec::new());
    let (mut episode, mut step) = (1u64, 1u64);
    for i in 0..2200 {
        let mut frame = step_frame(&worlds, step, &actions, 14);
        frame.header.episode = episode;
        if let Body::Step { worlds } = &mut frame.header.body {
            worlds[0].episode = episode;
        }
        let f = encode(&frame);
        let t = Instant::now();
        let r = request_bytes(client, &ctl, f).await;
        let dt = t.elapsed().as_secs_f64();
        // Only real steps count; an ended episode is restarted outside the timing.
        let outcomes = envopt_protocol::step_reply::outcomes(&decode(&r).unwrap()).expect("a step reply");
        step += 1;
        if outcomes[0].terminated || outcomes[0].truncated {
            episode =
                request(client, &ctl, &Frame::new("lat", 0, 0, Body::Reset { seed: episode + 1 })).await.header.episode;
            step = 0;
        }
        let t = Instant::now();
        request_bytes(&echo_client, "bench/echo", vec![1u8; request_len]).await;
        let de = t.elapsed().as_secs_f64();
        if i >= 200 {
            envopt.push(dt * 1e6);
            echo.push(de * 1e6);
        }
    }
    let (p50, p90) = (percentile(&mut envopt, 0.5), percentile(&mut envopt, 0.9));
    let (e50, e90) = (percentile(&mut echo, 0.5), percentile(&mut echo, 0.9));
    println!(
        "{{\"bench\":\"step_latency\",\"obstacles\":14,\"request_bytes\":{request_len},\"reply_bytes\":{reply_len},\"samples\":{},\"envopt_p50_us\":{p50:.1},\"envopt_p90_us\":{p90:.1},\"echo_p50_us\":{e50:.1},\"echo_p90_us\":{e90:.1},\"ratio_p50\":{:.3}}}",
        envopt.len(),
        p50 / e50
    );
    echo_task.abort();
    echo_client.close().await.unwrap();
    echo_router.close().await.unwrap();
}

async fn batched(client: &zenoh::Session) {
    for n in [1usize, 16, 64, 256] {
        let worlds: Vec<String> = (0..n).map(|k| format!("b{n}_{k}")).collect();
        for (k, w) in worlds.iter().enumerate() {
            create(client, w, online(14), None).await;
            request(client, &keys::world_ctl("default", w), &Frame::new(w, 0, 0, Body::Reset { seed: k as u64 })).await;
        }
        let key = if n == 1 { keys::world_ctl("default", &worlds[0]) } else { keys::namespace_ctl("default") };
        let actions = vec![0.0f32; 28 * n];
        let iters = (4000 / n).clamp(40, 2000) as u64;
        let mut refs: Vec<WorldRef> =
            worlds.iter().map(|w| WorldRef { world: w.clone(), episode: 1, step: 0 }).collect();
        let mut resets = 0;
        let t = Instant::now();
        for _ in 0..iters {
            let world = if n == 1 { worlds[0].as_str() } else { "" };
            let f = Frame::new(world, 0, 0, Body::Step { worlds: refs.clone() }).with(Array::f32(
                "actions",
                &[14 * n as u32, 2],
                &actions,
            ));
            let outcomes =
                envopt_protocol::step_reply::outcomes(&request(client, &key, &f).await).expect("a step reply");
            for (r, o) in refs.iter_mut().zip(outcomes) {
                r.step = o.step;
                if o.terminated || o.truncated {
                    // Episodes end (agents arrive); start the next one, as a learner would.
                    let e = request(
                        client,
                        &keys::world_ctl("default", &r.world),
                        &Frame::new(&r.world, 0, 0, Body::Reset { seed: o.episode }),
                    )
                    .await;
                    r.episode = e.header.episode;
                    r.step = 0;
                    resets += 1;
                }
            }
        }
        let _ = resets;
        let secs = t.elapsed().as_secs_f64();
        println!("{{\"bench\":\"batched\",\"worlds\":{n},\"requests\":{iters},\"env_steps_per_s\":{:.0},\"ms_per_request\":{:.3}}}", (n as u64 * iters) as f64 / secs, secs * 1e3 / iters as f64);
    }
}

async fn decentralized(endpoint: &str, client: &zenoh::Session) {
    let spec = create(client, "dc", online(14), Some(Mode::Lockstep)).await;
    assert_eq!(spec.obstacles, 14);
    let mut workers = Vec::new();
    for j in 0..14u32 {
        let s = open("client", None, Some(endpoint)).await;
        let sub = s.declare_subscriber(keys::observation("default", "dc", j)).await.unwrap();
        workers.push(tokio::spawn(async move {
            while let Ok(sample) = sub.recv_async().await {
                let f = decode(&sample.payload().to_bytes()).unwrap();
                let a = Frame::new("dc", f.header.episode, f.header.step, Body::Action { obstacle: j })
                    .with(Array::f32("action", &[2], &[0.0, 0.0]));
                s.put(keys::action("default", "dc", j), encode(&a))
                    .congestion_control(CongestionControl::Block)
                    .await
                    .unwrap();
            }
        }));
    }
    // Observe the step rhythm on obstacle 0's key.
    let watch = client.declare_subscriber(keys::observation("default", "dc", 0)).await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    request(client, &keys::world_ctl("default", "dc"), &Frame::new("dc", 0, 0, Body::Reset { seed: 3 })).await;
    let mut last = Instant::now();
    let mut gaps = Vec::new();
    for i in 0..600 {
        tokio::time::timeout(TIMEOUT, watch.recv_async()).await.unwrap().unwrap();
        let now = Instant::now();
        if i >= 50 {
            gaps.push((now - last).as_secs_f64() * 1e6);
        }
        last = now;
    }
    let (p50, p90) = (percentile(&mut gaps, 0.5), percentile(&mut gaps, 0.9));
    println!("{{\"bench\":\"decentralized\",\"obstacles\":14,\"sessions\":14,\"steps\":{},\"step_p50_us\":{p50:.1},\"step_p90_us\":{p90:.1}}}", gaps.len());
    for w in workers {
        w.abort();
    }
}

fn main() {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let endpoint = free_endpoint();
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let config = ServeConfig { listen: vec![endpoint.clone()], ..ServeConfig::default() };
        let daemon = tokio::spawn(serve(config, async move {
            let _ = stopped.await;
        }));
        let client = open("client", None, Some(&endpoint)).await;
        // Wait for the daemon's liveliness token: queries sent before it declared its
        // queryables would find nobody.
        let deadline = Instant::now() + TIMEOUT;
        loop {
            let replies = client
                .liveliness()
                .get(keys::daemon_token("default"))
                .timeout(Duration::from_millis(500))
                .await
                .unwrap();
            if let Ok(Ok(_)) = tokio::time::timeout(Duration::from_millis(600), replies.recv_async()).await {
                break;
            }
            assert!(Instant::now() < deadline, "daemon did not come up");
        }
        step_latency(&client).await;
        batched(&client).await;
        decentralized(&endpoint, &client).await;
        client.close().await.unwrap();
        let _ = stop.send(());
        let _ = tokio::time::timeout(TIMEOUT, daemon).await;
    });
    rt.shutdown_timeout(Duration::from_millis(500));
}
