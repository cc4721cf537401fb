//! Big online worlds (`online.scale`): what each part of a decentralized step costs the daemon,
//! at m = 10, 100 and 1 000 obstacles (scale 1, 10, 100); one JSON line per scale.
//!
//! A realtime world runs in a daemon in this process over zenoh on loopback, with one client
//! subscribed to every observation key. Each episode (200 steps) ends with the daemon's own
//! per-part totals on `…/episode` (`timing`); the lines give each part's median over the
//! episodes per step and per obstacle per step, so linearity shows as a flat per-obstacle cost.
//! The tick period grows with the world so that the publisher keeps up (nothing is dropped).
//!
//! `-- profile`: 200 steps of a scale-100 world in process, as a decentralized step runs them
//! (step, observation messages, encoding), for `perf record`. `-- puts`: µs per put of 1 000
//! observation-sized messages through `Session::put` with a key string and through publishers
//! declared once.

use std::time::{Duration, Instant};

use envopt::scenarios::{ScenarioConfig, ScenarioKind};
use envopt::service::decentralized::Decentral;
use envopt::service::registry::publications::observation_publications;
use envopt::service::world_entry::WorldEntry;
use envopt::service::{serve, ServeConfig};
use envopt::sim::Vec2;
use envopt_protocol::*;

const TIMEOUT: Duration = Duration::from_secs(120);
const STEPS: u32 = 200;
const EPISODES: u64 = 5;

fn free_endpoint() -> String {
    format!("tcp/127.0.0.1:{}", std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port())
}

async fn open(mode: &str, listen: Option<&str>, connect: Option<&str>) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", &format!("\"{mode}\"")).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    if let Some(l) = listen {
        c.insert_json5("listen/endpoints", &format!("[\"{l}\"]")).unwrap();
    }
    if let Some(e) = connect {
        c.insert_json5("connect/endpoints", &format!("[\"{e}\"]")).unwrap();
    }
    zenoh::open(c).await.unwrap()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

async fn request(s: &zenoh::Session, key: &str, f: &Frame) -> Frame {
    envopt::client::request(s, key, f, TIMEOUT).await.unwrap_or_else(|e| panic!("{e}"))
}

async fn wait_for_daemon(s: &zenoh::Session) {
    let deadline = Instant::now() + TIMEOUT;
    loop {
        let replies =
            s.liveliness().get(keys::daemon_token("default")).timeout(Duration::from_millis(500)).await.unwrap();
        if let Ok(Ok(_)) = tokio::time::timeout(Duration::from_millis(600), replies.recv_async()).await {
            return;
        }
        assert!(Instant::now() < deadline, "daemon did not come up");
    }
}

/// One scale: `EPISODES` realtime episodes, the medians of their per-part costs.
async fn parts(client: &zenoh::Session, scale: u32) {
    let world = format!("s{scale}");
    let period_ms = (scale as u64 / 2).max(2);
    let config = format!("[online]\nscale = {scale}\nmax_steps = {STEPS}\n");
    let create = requests::create(&world, "online_continuous")
        .with_config(&config)
        .with_mode(Mode::Realtime)
        .with_period_ms(period_ms);
    let spec = match request(client, &keys::namespace_ctl("default"), &create.frame()).await.header.body {
        Body::Created { spec } => spec,
        other => panic!("{other:?}"),
    };
    // Counted in the callback: a channel read only between episodes would fill and hold up
    // zenoh, and with it the daemon in this process.
    let received = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let counter = received.clone();
    let _obs = client
        .declare_subscriber(format!("envopt/default/{world}/obs/*"))
        .callback(move |_| {
            counter.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        })
        .await
        .unwrap();
    let episodes = client.declare_subscriber(keys::episode("default", &world)).await.unwrap();
    let m = spec.obstacles as f64;
    let mut t: Vec<EpisodeTiming> = Vec::new();
    for seed in 0..EPISODES {
        request(client, &keys::world_ctl("default", &world), &requests::reset(&world, seed)).await;
        let sample = tokio::time::timeout(TIMEOUT, episodes.recv_async()).await.expect("an episode").unwrap();
        let Body::Episode { timing, .. } = decode(&sample.payload().to_bytes()).unwrap().header.body else {
            panic!("not an episode")
        };
        t.push(timing.expect("timed"));
    }
    let per_step = |f: fn(&EpisodeTiming) -> f64| median(t.iter().map(|e| f(e) / e.steps as f64).collect());
    let (sim, obs_us, publ) =
        (per_step(|e| e.simulation_us), per_step(|e| e.observations_us), per_step(|e| e.publications_us));
    let puts = median(t.iter().map(|e| e.publications as f64).collect());
    println!(
        "{{\"bench\":\"scale\",\"scale\":{scale},\"obstacles\":{},\"agents\":{},\"episodes\":{EPISODES},\"steps\":{STEPS},\"period_ms\":{period_ms},\"reset_us\":{:.1},\"simulation_us_per_step\":{sim:.1},\"observations_us_per_step\":{obs_us:.1},\"publications_us_per_step\":{publ:.1},\"puts_per_episode\":{puts},\"simulation_us_per_obstacle_step\":{:.3},\"observations_us_per_obstacle_step\":{:.3},\"publications_us_per_obstacle_step\":{:.3}}}",
        spec.obstacles,
        spec.agents,
        median(t.iter().map(|e| e.reset_us).collect()),
        sim / m,
        obs_us / m,
        publ / m,
    );
    assert!(received.load(std::sync::atomic::Ordering::Relaxed) > 0, "the observations reached the client");
    request(client, &keys::world_ctl("default", &world), &requests::close(&world)).await;
}

fn daemon_parts() {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let endpoint = free_endpoint();
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let config = ServeConfig { listen: vec![endpoint.clone()], ..ServeConfig::default() };
        let daemon = tokio::spawn(serve(config, async move {
            let _ = stopped.await;
        }));
        let client = open("client", None, Some(&endpoint)).await;
        wait_for_daemon(&client).await;
        for scale in [1, 10, 100] {
            parts(&client, scale).await;
        }
        client.close().await.unwrap();
        let _ = stop.send(());
        let _ = tokio::time::timeout(TIMEOUT, daemon).await;
    });
    rt.shutdown_timeout(Duration::from_millis(500));
}

/// 200 decentralized steps of a scale-100 world, in process.
fn profile() {
    let config = ScenarioConfig::from_toml("[online]\nscale = 100\n").unwrap();
    let mut e = WorldEntry::new("p", ScenarioKind::OnlineContinuous, &config, Mode::Lockstep).unwrap();
    let m = e.spec.obstacles as usize;
    e.decentral = Some(Decentral::new(Mode::Lockstep, m, Duration::from_secs(1), Duration::from_secs(1)));
    let start = Instant::now();
    e.reset(1).unwrap();
    eprintln!("reset {:?}", start.elapsed());
    let start = Instant::now();
    let mut bytes = 0usize;
    for s in 0..STEPS {
        let v: Vec<Vec2> = (0..m)
            .map(|j| {
                let (a, b) = ((j as f64) * 0.7 + s as f64 * 0.05, (j as f64) * 1.3 + s as f64 * 0.03);
                Vec2::new((0.09 * a.sin()) as f32 as f64, (0.09 * b.cos()) as f32 as f64)
            })
            .collect();
        let checked = e.check_velocities(v).unwrap();
        e.apply(&checked).unwrap();
        for p in observation_publications("default", &e) {
            bytes += encode(&p.frame).len();
        }
    }
    eprintln!("{STEPS} steps of {m} obstacles: {:?} ({bytes} bytes encoded)", start.elapsed());
}

/// µs per put: a key string each time against publishers declared once.
fn puts() {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let endpoint = free_endpoint();
        let router = open("router", Some(&endpoint), None).await;
        let sub_session = open("client", None, Some(&endpoint)).await;
        let _sub = sub_session.declare_subscriber("envopt/default/p/obs/*").callback(|_| {}).await.unwrap();
        tokio::time::sleep(Duration::from_millis(300)).await;
        let payload = vec![7u8; 600];
        let keys: Vec<String> = (0..1000u32).map(|j| keys::observation("default", "p", j)).collect();
        let publishers: Vec<_> = {
            let mut v = Vec::new();
            for k in &keys {
                v.push(router.declare_publisher(k.clone()).await.unwrap());
            }
            v
        };
        let (mut by_key, mut by_publisher) = (Vec::new(), Vec::new());
        for round in 0..20 {
            let t = Instant::now();
            for k in &keys {
                router.put(k, payload.clone()).await.unwrap();
            }
            let a = t.elapsed().as_secs_f64() * 1e6 / keys.len() as f64;
            let t = Instant::now();
            for p in &publishers {
                p.put(payload.clone()).await.unwrap();
            }
            let b = t.elapsed().as_secs_f64() * 1e6 / keys.len() as f64;
            if round >= 2 {
                by_key.push(a);
                by_publisher.push(b);
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        println!(
            "{{\"bench\":\"puts\",\"keys\":{},\"bytes\":{},\"session_put_us\":{:.2},\"declared_publisher_put_us\":{:.2}}}",
            keys.len(),
            payload.len(),
            median(by_key),
            median(by_publisher)
        );
    });
}

fn main() {
    match std::env::args().nth(1).as_deref() {
        Some("profile") => profile(),
        Some("puts") => puts(),
        _ => daemon_parts(),
    }
}
