//! The simulator's side of the RVO2 comparison (`clients/python/bench/rvo2.py`), and a target
//! for `perf record`.
//!
//! Reads commands from stdin, one a line, and answers each with one JSON line:
//! `time <case> <threads> <steps>` builds the case's scene once (cached, warm steps taken),
//! then times its next `steps` steps (so that successive commands walk on through the run, as
//! the RVO2 side does):
//! `{"case": …, "threads": …, "steps": …, "agents": …, "obstacles": …, "seconds": …}`.
//! Cases: `blocks`, `circle:<N>`, `online:<obstacles>:<scale>` (see `envopt::scenes`).
//! A bad line gets `{"error": "…"}`; end of input ends the process.
//!
//! `cargo run --release --example orca_cases -- profile <case> <threads> <steps>` runs one
//! timed copy without reading stdin, for `perf record`.

use std::collections::HashMap;
use std::io::{BufRead, Write};
use std::time::Instant;

use envopt::scenes::{self, Scene};
use envopt::sim::World;

type Error = Box<dyn std::error::Error>;

fn build(case: &str, threads: usize) -> Result<Scene, Error> {
    let parts: Vec<&str> = case.split(':').collect();
    let num = |i: usize| -> Result<usize, Error> {
        let s = parts.get(i).ok_or_else(|| format!("case {case:?}: a number is missing"))?;
        s.parse().map_err(|e| format!("case {case:?}: {s:?} is not a count ({e})").into())
    };
    let mut scene = match parts[0] {
        "blocks" if parts.len() == 1 => scenes::blocks(threads)?,
        "circle" if parts.len() == 2 => scenes::circle(num(1)?, threads)?,
        "online" if parts.len() == 3 => scenes::online(num(1)?, num(2)?, threads, 0)?,
        _ => return Err(format!("unknown case {case:?} (blocks, circle:<N>, online:<obstacles>:<scale>)").into()),
    };
    scenes::run(&mut scene.world, 0, scene.warm_steps)?;
    Ok(scene)
}

/// A scene and the steps it has taken.
struct Running {
    scene: Scene,
    at: usize,
}

fn time(r: &mut Running, steps: usize) -> Result<f64, Error> {
    let t = Instant::now();
    scenes::run(&mut r.scene.world, r.at, steps)?;
    let seconds = t.elapsed().as_secs_f64();
    r.at += steps;
    Ok(seconds)
}

/// A digest of the bodies' positions and velocities' bits (FNV-1a), so that two builds can be
/// checked to step alike.
fn digest(world: &World) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let agents = world.agents.iter().flat_map(|a| [a.position.x, a.position.y, a.velocity.x, a.velocity.y]);
    let obstacles = world.obstacles.iter().flat_map(|o| [o.rect.center.x, o.rect.center.y]);
    for v in agents.chain(obstacles) {
        h = (h ^ v.to_bits()).wrapping_mul(0x0100_0000_01b3);
    }
    h
}

fn command(line: &str, cache: &mut HashMap<(String, usize), Running>) -> Result<String, Error> {
    let words: Vec<&str> = line.split_whitespace().collect();
    let [verb, case, threads, steps] = words[..] else {
        return Err(format!("expected `time <case> <threads> <steps>`, got {line:?}").into());
    };
    if verb != "time" {
        return Err(format!("unknown command {verb:?} (time)").into());
    }
    let threads: usize = threads.parse().map_err(|e| format!("threads {threads:?}: {e}"))?;
    let steps: usize = steps.parse().map_err(|e| format!("steps {steps:?}: {e}"))?;
    let key = (case.to_string(), threads);
    if !cache.contains_key(&key) {
        let scene = build(case, threads)?;
        let at = scene.warm_steps;
        cache.insert(key.clone(), Running { scene, at });
    }
    let running = cache.get_mut(&key).ok_or("the scene was just built")?;
    let seconds = time(running, steps)?;
    let world: &World = &running.scene.world;
    Ok(format!(
        "{{\"case\":\"{case}\",\"threads\":{threads},\"steps\":{steps},\"agents\":{},\"obstacles\":{},\"seconds\":{seconds:.9},\"digest\":\"{:016x}\"}}",
        world.agents.len(),
        world.obstacles.len(),
        digest(world)
    ))
}

fn main() -> Result<(), Error> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("profile") {
        let line = format!("time {}", args[1..].join(" "));
        println!("{}", command(&line, &mut HashMap::new())?);
        return Ok(());
    }
    let mut cache = HashMap::new();
    let stdout = std::io::stdout();
    for line in std::io::stdin().lock().lines() {
        let line = line?;
        if line.trim().is_empty() {
            continue;
        }
        let reply = command(&line, &mut cache)
            .unwrap_or_else(|e| format!("{{\"error\":{}}}", serde_json::to_string(&e.to_string()).unwrap_or_default()));
        let mut out = stdout.lock();
        writeln!(out, "{reply}")?;
        out.flush()?;
    }
    Ok(())
}
