//! The floor under a batched step: what the simulator costs for N world-steps, and a zenoh
//! queryable that answers at once with a prepared payload (the transport alone).
//!
//! `cargo run --release --example z_floor -- --listen tcp/127.0.0.1:7448 --worlds 64`
//!
//! On start it times N online worlds (default config, centralized) stepped through
//! `WorldEntry::parse_actions` + `apply`, as the daemon steps them (observations and state hash
//! included, resets of finished worlds not; in parallel on rayon's pool above the daemon's
//! `PARALLEL_WORK`, as its batched step), and prints one JSON line once it serves:
//! `{"sim_us_p50": …, "worlds": N, "key": …, "sim_key": …}`. Then, until SIGINT, SIGTERM or
//! stdin closes:
//! - `envopt/floor/ctl`: replies at once with as many bytes as the query's first 8 bytes ask
//!   (LE u64); the rest of the query is padding to a real request's size.
//! - `envopt/floor/sim`: runs as many N-world steps as its first 8 bytes ask (LE u64) and
//!   replies `{"sim_us_p50": …, "reps": …}`, so that a benchmark can sample the simulator
//!   between its other samples.

use std::io::Read;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use clap::Parser;
use envopt::scenarios::{ScenarioConfig, ScenarioKind};
use envopt::service::registry::batch_step::PARALLEL_WORK;
use envopt::service::world_entry::{RequestError, WorldEntry};
use envopt_protocol::Mode;
use rand::{Rng, SeedableRng};
use tokio::signal::unix::{signal, SignalKind};
use zenoh::bytes::ZBytes;
use zenoh::Wait;

type Error = Box<dyn std::error::Error + Send + Sync>;

const CTL_KEY: &str = "envopt/floor/ctl";
const SIM_KEY: &str = "envopt/floor/sim";

#[derive(Parser)]
struct Args {
    #[arg(long, default_value = "tcp/127.0.0.1:7448")]
    listen: String,
    #[arg(long, default_value_t = 64)]
    worlds: usize,
    /// Obstacles per world (the rest of the online config keeps its defaults).
    #[arg(long, default_value_t = 10)]
    obstacles: usize,
    /// N-world steps timed at start.
    #[arg(long, default_value_t = 1000)]
    reps: usize,
    /// Random actions within the bounds (a learner's), instead of zeros.
    #[arg(long)]
    random_actions: bool,
}

/// N worlds stepped as the daemon steps them.
struct Sim {
    worlds: Vec<WorldEntry>,
    /// Every world's action block, one after another.
    actions: Vec<f32>,
    rng: rand_chacha::ChaCha8Rng,
    random: bool,
    seed: u64,
}

impl Sim {
    fn new(n: usize, obstacles: usize, random: bool) -> Result<Self, Error> {
        let mut config = ScenarioConfig::default();
        config.online.obstacles = obstacles;
        let mut worlds = Vec::with_capacity(n);
        for k in 0..n {
            let mut w =
                WorldEntry::new(&format!("floor-{k}"), ScenarioKind::OnlineContinuous, &config, Mode::Centralized)
                    .map_err(request_error)?;
            w.reset(k as u64).map_err(request_error)?;
            worlds.push(w);
        }
        let a = &worlds[0].spec.action;
        let actions = vec![0.0; n * (a.rows * a.width) as usize];
        Ok(Self { worlds, actions, rng: rand_chacha::ChaCha8Rng::seed_from_u64(1), random, seed: n as u64 })
    }

    /// p50 in µs of `reps` N-world steps; finished worlds are reset between steps, untimed.
    fn p50_us(&mut self, reps: usize) -> Result<f64, Error> {
        let high = self.worlds[0].spec.action.high.unwrap_or(0.1);
        let mut times = Vec::with_capacity(reps);
        for _ in 0..reps.max(1) {
            for w in self.worlds.iter_mut().filter(|w| w.scenario.as_dyn().done()) {
                self.seed += 1;
                w.reset(self.seed).map_err(request_error)?;
            }
            if self.random {
                self.actions.iter_mut().for_each(|v| *v = self.rng.random_range(-high..high));
            }
            let t = Instant::now();
            let per_world = self.actions.len() / self.worlds.len();
            // As the daemon's batched step does: in parallel on rayon's pool once the batch's
            // work reaches PARALLEL_WORK (a floor on one thread, while the daemon uses two,
            // would flatter the ratio).
            let work: u64 = self.worlds.iter().map(WorldEntry::work_of_next_step).sum();
            let step = |(w, values): (&mut WorldEntry, &[f32])| -> Result<(), RequestError> {
                let action = w.parse_actions(values)?;
                std::hint::black_box(w.apply(&action)?);
                Ok(())
            };
            let parallel = self.worlds.len() > 1 && work >= PARALLEL_WORK;
            let pairs = self.worlds.iter_mut().zip(self.actions.chunks_exact(per_world));
            if parallel {
                use rayon::prelude::*;
                let pairs: Vec<_> = pairs.collect();
                pairs.into_par_iter().map(step).collect::<Result<Vec<()>, _>>().map_err(request_error)?;
            } else {
                pairs.map(step).collect::<Result<Vec<()>, _>>().map_err(request_error)?;
            }
            times.push(t.elapsed().as_secs_f64() * 1e6);
        }
        times.sort_by(f64::total_cmp);
        Ok(times[times.len() / 2])
    }
}

fn request_error(e: RequestError) -> Error {
    format!("{:?}: {}", e.code, e.message).into()
}

fn size_asked(query: &zenoh::query::Query) -> u64 {
    let bytes = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
    bytes.get(..8).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes"))).unwrap_or(0)
}

#[tokio::main]
async fn main() -> Result<(), Error> {
    let args = Args::parse();
    if args.worlds == 0 {
        return Err("--worlds must be at least 1".into());
    }
    let mut sim = Sim::new(args.worlds, args.obstacles, args.random_actions)?;
    let sim_us_p50 = sim.p50_us(args.reps)?;

    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"router\"")?;
    config.insert_json5("listen/endpoints", &serde_json::to_string(&[&args.listen])?)?;
    config.insert_json5("scouting/multicast/enabled", "false")?;
    // As the daemon: same-host replies go through shared memory.
    config.insert_json5("transport/shared_memory/enabled", "true")?;
    let session = zenoh::open(config).await?;
    // The reply for the last size asked: cloning a ZBytes shares its buffer.
    let prepared: Arc<Mutex<ZBytes>> = Arc::new(Mutex::new(ZBytes::new()));
    let _ctl = session
        .declare_queryable(CTL_KEY)
        .callback(move |query| {
            let size = size_asked(&query) as usize;
            let payload = {
                let mut p = prepared.lock().expect("not poisoned");
                if p.len() != size {
                    *p = ZBytes::from(vec![7u8; size]);
                }
                p.clone()
            };
            let _ = query.reply(query.key_expr().clone(), payload).wait();
        })
        .await?;
    let sim_queries = session.declare_queryable(SIM_KEY).await?;
    let ready = serde_json::json!({"sim_us_p50": (sim_us_p50 * 10.0).round() / 10.0, "worlds": args.worlds,
        "obstacles": args.obstacles, "reps": args.reps, "random_actions": args.random_actions, "key": CTL_KEY, "sim_key": SIM_KEY});
    println!("{ready}");

    let stdin_closed = Arc::new(tokio::sync::Notify::new());
    let notify = stdin_closed.clone();
    std::thread::spawn(move || {
        let _ = std::io::stdin().read_to_end(&mut Vec::new());
        notify.notify_one();
    });
    let mut terminate = signal(SignalKind::terminate())?;
    loop {
        tokio::select! {
            _ = tokio::signal::ctrl_c() => break,
            _ = terminate.recv() => break,
            _ = stdin_closed.notified() => break,
            query = sim_queries.recv_async() => {
                let query = query?;
                let reps = size_asked(&query).clamp(1, 100_000) as usize;
                let reply = match tokio::task::block_in_place(|| sim.p50_us(reps)) {
                    Ok(us) => serde_json::json!({"sim_us_p50": us, "reps": reps}).to_string(),
                    Err(e) => serde_json::json!({"error": e.to_string()}).to_string(),
                };
                query.reply(query.key_expr().clone(), reply).await?;
            }
        }
    }
    tokio::time::timeout(Duration::from_secs(5), session.close()).await??;
    Ok(())
}
