//! Steps one world of a running daemon with random actions.
//!
//! `cargo run --release --example z_step -- --endpoint tcp/127.0.0.1:7447 --steps 200`

use std::time::{Duration, Instant};

use clap::Parser;
use common::{CommonArgs, Error};
use envopt_protocol::{keys, requests, Body, Frame};
use rand::{Rng, SeedableRng};

mod common;

#[derive(Parser)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    #[arg(long, default_value = "example")]
    world: String,
    #[arg(long, default_value_t = 200)]
    steps: u64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

async fn request(session: &zenoh::Session, key: &str, frame: Frame) -> Result<Frame, Error> {
    Ok(envopt::client::request(session, key, &frame, Duration::from_secs(5)).await?)
}

#[tokio::main]
async fn main() -> Result<(), Error> {
    let args = Args::parse();
    let session = args.common.open().await?;
    let ns = keys::namespace_ctl(&args.common.namespace);
    let hello = request(&session, &ns, requests::hello("z_step")).await?;
    println!("connected: {:?}", hello.header.body);
    let create = requests::create(&args.world, "online_continuous").frame();
    let Body::Created { spec } = request(&session, &ns, create).await?.header.body else {
        return Err("no spec".into());
    };
    let ctl = keys::world_ctl(&args.common.namespace, &args.world);
    let mut episode = request(&session, &ctl, requests::reset(&args.world, args.seed)).await?.header.episode;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    let (mut step, mut episodes, mut total_reward) = (0u64, 0u32, 0.0f64);
    let high = spec.action.high.unwrap_or(0.1);
    let started = Instant::now();
    for _ in 0..args.steps {
        let actions: Vec<f32> =
            (0..spec.action.rows * spec.action.width).map(|_| rng.random_range(-high..high)).collect();
        let frame = requests::step(&args.world, episode, step, &actions, spec.action.width);
        let reply = request(&session, &ctl, frame).await?;
        total_reward += reply.array("rewards")?.to_f32()?.iter().map(|&r| r as f64).sum::<f64>();
        let worlds = envopt_protocol::step_reply::outcomes(&reply)?;
        step = worlds[0].step;
        if worlds[0].terminated || worlds[0].truncated {
            if let Some(s) = &worlds[0].info.episode {
                println!("episode {episode}: SPL {:.3}, PCTSpeed {:.3}, {} steps", s.spl, s.pct_speed, s.steps);
            }
            episodes += 1;
            episode = request(&session, &ctl, requests::reset(&args.world, args.seed + episodes as u64))
                .await?
                .header
                .episode;
            step = 0;
        }
    }
    let secs = started.elapsed().as_secs_f64();
    println!(
        "{} steps in {secs:.2} s ({:.0} steps/s), {episodes} episodes finished, mean reward per obstacle-step {:.4}",
        args.steps,
        args.steps as f64 / secs,
        total_reward / (args.steps as f64 * spec.obstacles as f64)
    );
    request(&session, &ctl, requests::close(&args.world)).await?;
    session.close().await?;
    Ok(())
}
