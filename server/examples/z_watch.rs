//! Watches every world's state and episode streams of a namespace.
//!
//! `cargo run --release --example z_watch -- --endpoint tcp/127.0.0.1:7447 --count 20 --seconds 30`

use std::time::Duration;

use clap::Parser;
use common::{CommonArgs, Error};
use envopt_protocol::{decode, Body};

mod common;

#[derive(Parser)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// Stop after this many messages.
    #[arg(long, default_value_t = 20)]
    count: u64,
    /// Stop after this long in any case.
    #[arg(long, default_value_t = 30)]
    seconds: u64,
}

#[tokio::main]
async fn main() -> Result<(), Error> {
    let args = Args::parse();
    let session = args.common.open().await?;
    let states = session.declare_subscriber(format!("envopt/{}/*/state", args.common.namespace)).await?;
    let episodes = session.declare_subscriber(format!("envopt/{}/*/episode", args.common.namespace)).await?;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(args.seconds);
    let mut seen = 0u64;
    while seen < args.count {
        let sample = tokio::select! {
            s = states.recv_async() => s?,
            s = episodes.recv_async() => s?,
            _ = tokio::time::sleep_until(deadline) => break,
        };
        let frame = decode(&sample.payload().to_bytes())?;
        let h = &frame.header;
        match &h.body {
            Body::State {} => {
                let agents = frame.array("agents")?.to_f32()?;
                println!(
                    "{} episode {} step {}: agent 0 at ({:.2}, {:.2})",
                    sample.key_expr(),
                    h.episode,
                    h.step,
                    agents[0],
                    agents[1]
                );
            }
            Body::Episode { summary, .. } => println!(
                "{} episode {} ended: SPL {:.3} PCTSpeed {:.3}",
                sample.key_expr(),
                h.episode,
                summary.spl,
                summary.pct_speed
            ),
            other => println!("{}: {}", sample.key_expr(), other.kind()),
        }
        seen += 1;
    }
    println!("watched {seen} messages");
    session.close().await?;
    if seen == 0 {
        return Err("no message arrived".into());
    }
    Ok(())
}
