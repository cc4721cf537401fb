//! The command line: JSON output, and one-line errors with exit code 2 for bad input.

use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn envopt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_envopt")).args(args).output().expect("run envopt")
}

/// Runs envopt with its stdout going to `stdout`.
fn envopt_to(args: &[&str], stdout: impl Into<Stdio>) -> Output {
    Command::new(env!("CARGO_BIN_EXE_envopt")).args(args).stdout(stdout).output().expect("run envopt")
}

fn temp_config(name: &str, text: &str) -> String {
    let path = std::env::temp_dir().join(format!("envopt-cli-{}-{name}.toml", std::process::id()));
    std::fs::write(&path, text).unwrap();
    path.to_string_lossy().into_owned()
}

/// Asserts exit code 2 and a single stderr line that mentions every `needle`.
fn assert_bad_input(args: &[&str], needles: &[&str]) {
    assert_refused(args, envopt(args), needles);
}

/// Asserts that `out` (of running `args`) is exit code 2 with one stderr line that mentions
/// every `needle`, and no results.
fn assert_refused(args: &[&str], out: Output, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: not one line: {err}");
    assert!(err.starts_with("error: "), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: {err:?} does not mention {n:?}");
    }
    assert!(out.stdout.is_empty(), "{args:?} printed results despite the error");
}

#[test]
fn unknown_scenario() {
    assert_bad_input(&["simulate", "--scenario", "maze"], &["--scenario", "maze"]);
}

#[test]
fn unknown_controller() {
    assert_bad_input(
        &["simulate", "--scenario", "online_continuous", "--controller", "magic"],
        &["--controller", "magic"],
    );
}

#[test]
fn missing_scenario() {
    assert_bad_input(&["check"], &["--scenario"]);
}

#[test]
fn negative_radius() {
    let cfg = temp_config("radius", "[online]\nagent_radius = -0.5\n");
    assert_bad_input(
        &["simulate", "--scenario", "online_continuous", "--config", &cfg],
        &["online.agent_radius", "-0.5"],
    );
}

#[test]
fn more_obstacles_than_free_cells() {
    assert_bad_input(&["simulate", "--scenario", "offline_grid", "--obstacles", "60"], &["offline.obstacles", "64"]);
}

#[test]
fn more_obstacles_than_fit_online() {
    assert_bad_input(&["simulate", "--scenario", "online_continuous", "--obstacles", "200"], &["online.obstacles"]);
}

#[test]
fn overlapping_starts() {
    let cfg = temp_config("starts", "[online]\nagents = 2\nstarts = [[2.0, 1.0], [2.1, 1.0]]\n");
    assert_bad_input(
        &["simulate", "--scenario", "online_continuous", "--config", &cfg],
        &["online.starts[1]", "overlaps"],
    );
    let cfg = temp_config("cells", "[offline]\nagents = 2\nstarts = [[1, 1], [1, 1]]\n");
    assert_bad_input(&["simulate", "--scenario", "offline_grid", "--config", &cfg], &["offline.starts[1]"]);
}

#[test]
fn malformed_toml() {
    let cfg = temp_config("malformed", "[online]\nagents = \n");
    assert_bad_input(&["simulate", "--scenario", "online_continuous", "--config", &cfg], &["config", "line 2"]);
    let cfg = temp_config("unknown", "[online]\nagentz = 3\n");
    assert_bad_input(&["check", "--scenario", "online_continuous", "--config", &cfg], &["agentz"]);
    let cfg = temp_config("type", "[offline]\nrounds = \"two\"\n");
    assert_bad_input(&["simulate", "--scenario", "offline_grid", "--config", &cfg], &["config", "line 2"]);
}

#[test]
fn missing_config_file() {
    assert_bad_input(
        &["simulate", "--scenario", "online_continuous", "--config", "/nonexistent/envopt.toml"],
        &["/nonexistent/envopt.toml"],
    );
}

#[test]
fn json_lines_have_the_documented_fields() {
    let out = envopt(&[
        "simulate",
        "--scenario",
        "online_continuous",
        "--controller",
        "heuristic",
        "--episodes",
        "3",
        "--seed",
        "4",
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<serde_json::Value> =
        text.lines().map(|l| serde_json::from_str(l).expect("one JSON object per line")).collect();
    assert_eq!(lines.len(), 4);
    for (e, l) in lines[..3].iter().enumerate() {
        for field in [
            "episode",
            "seed",
            "success_rate",
            "spl",
            "pct_speed",
            "agent_collisions",
            "agent_obstacle_collisions",
            "obstacle_collisions",
            "obstacle_travel",
            "steps",
        ] {
            assert!(l.get(field).is_some(), "episode line lacks {field}: {l}");
        }
        assert_eq!(l["episode"], e);
        assert_eq!(l["seed"], 4 + e);
    }
    let summary = &lines[3];
    assert_eq!(summary["summary"], true);
    assert_eq!(summary["episodes"], 3);
    for field in ["spl_mean", "spl_std", "pct_speed_mean", "pct_speed_std", "success_rate_mean", "obstacle_travel_std"]
    {
        assert!(summary[field].is_f64(), "summary lacks {field}");
    }
    let mean = lines[..3].iter().map(|l| l["spl"].as_f64().unwrap()).sum::<f64>() / 3.0;
    assert!((summary["spl_mean"].as_f64().unwrap() - mean).abs() < 1e-12);
}

#[test]
fn check_reports_both_theorems() {
    let out = envopt(&["check", "--scenario", "offline_grid", "--json"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["theorem1"]["agents"], 4);
    assert!(v["theorem1"]["holds"].is_boolean());
    assert!(v["theorem2"]["capacity"].as_f64().unwrap() > 0.0);
    assert!(v["construction"]["complete"].is_boolean());
    // 60 of 64 cells blocked: Theorem 1's area condition must fail.
    let cfg = temp_config("dense", "[offline]\nagents = 2\nobstacles = 60\n");
    let out = envopt(&["check", "--scenario", "offline_grid", "--config", &cfg, "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["theorem1"]["holds"], false, "{v}");
    // ... and the construction cannot clear every corridor.
    assert_eq!(v["construction"]["complete"], false, "{v}");
    let human = envopt(&["check", "--scenario", "online_continuous"]);
    let text = String::from_utf8(human.stdout).unwrap();
    assert!(text.contains("Theorem 1") && text.contains("Theorem 2"), "{text}");
}

#[test]
fn trajectory_file_is_json_lines() {
    let path = std::env::temp_dir().join(format!("envopt-cli-{}-traj.jsonl", std::process::id()));
    let out = envopt(&[
        "simulate",
        "--scenario",
        "offline_grid",
        "--controller",
        "heuristic",
        "--trajectory",
        path.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let text = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines[0]["type"], "episode");
    assert_eq!(lines[0]["agent_radius"].as_array().unwrap().len(), 4);
    let frames: Vec<&serde_json::Value> = lines.iter().filter(|l| l["type"] == "frame").collect();
    assert!(frames.iter().any(|f| f["phase"] == "design"));
    assert!(frames.iter().any(|f| f["phase"] == "navigate"));
    assert_eq!(frames.last().unwrap()["agents"].as_array().unwrap().len(), 4);
    assert_eq!(frames.last().unwrap()["obstacles"].as_array().unwrap().len(), 10);
    std::fs::remove_file(path).ok();
}

#[test]
fn defaults_round_trip_through_config() {
    let out = envopt(&["defaults"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("[online]") && text.contains("communication_radius = 2.0"), "{text}");
    let parsed = envopt::scenarios::ScenarioConfig::from_toml(&text).unwrap();
    assert_eq!(parsed, envopt::scenarios::ScenarioConfig::default());
}

#[test]
fn absurd_counts_are_refused_not_allocated() {
    assert_bad_input(
        &["simulate", "--scenario", "online_continuous", "--agents", "18446744073709551615"],
        &["online.agents"],
    );
    assert_bad_input(
        &["simulate", "--scenario", "offline_grid", "--agents", "9223372036854775809"],
        &["offline.agents"],
    );
    assert_bad_input(
        &["simulate", "--scenario", "online_continuous", "--obstacles", "10000000000"],
        &["online.obstacles"],
    );
    assert_bad_input(&["simulate", "--scenario", "online_continuous", "--threads", "0"], &["online.threads"]);
    assert_bad_input(
        &["simulate", "--scenario", "offline_grid", "--threads", "18446744073709551615"],
        &["offline.threads"],
    );
    assert_bad_input(&["simulate", "--scenario", "online_continuous", "--agents=-3"], &["--agents", "-3"]);
}

#[test]
fn bad_regions_and_rewards_are_refused() {
    let cfg = temp_config("huge", "[online]\nbounds = { min = [-1e308, 0.0], max = [1e308, 10.0] }\n");
    assert_bad_input(&["simulate", "--scenario", "online_continuous", "--config", &cfg], &["online.bounds"]);
    let cfg = temp_config("sd", "[online]\ngoal_region = { min = [1.0, 1.0], max = [9.0, 3.0] }\n");
    assert_bad_input(
        &["simulate", "--scenario", "online_continuous", "--config", &cfg],
        &["online.goal_region", "start_region"],
    );
    let cfg = temp_config("beta", "[rewards]\nbeta = nan\n");
    assert_bad_input(&["simulate", "--scenario", "online_continuous", "--config", &cfg], &["rewards.beta"]);
    let cfg = temp_config("rounds", "[offline]\nrounds = 1000000000000000\n");
    assert_bad_input(&["simulate", "--scenario", "offline_grid", "--config", &cfg], &["offline.rounds"]);
}

#[test]
fn partly_fixed_offline_layouts_work_for_every_seed() {
    let cfg = temp_config("fixed", "[offline]\nobstacles = 3\nobstacle_cells = [[3, 3], [3, 4], [4, 4]]\ngoals = [[7, 7], [0, 7], [7, 0], [5, 5]]\n");
    let out = envopt(&["simulate", "--scenario", "offline_grid", "--config", &cfg, "--episodes", "30", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(String::from_utf8(out.stdout).unwrap().lines().count(), 31);
}

/// Six of six agents arriving is success 1, exactly: a sum of six 1/6 terms would be
/// 0.9999999999999999. Checked on the text: serde_json (without `float_roundtrip`) may parse
/// that as 1.0.
#[test]
fn all_agents_arriving_is_success_one_exactly() {
    let args = ["simulate", "--scenario", "online_continuous", "--agents", "6", "--obstacles", "0", "--episodes", "2"];
    let out = envopt(&[&args[..], &["--json"]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 3, "{text}");
    for l in &lines[..2] {
        assert!(l.contains(r#""success_rate":1.0,"#) || l.ends_with(r#""success_rate":1.0}"#), "{l}");
    }
    assert!(lines[2].contains(r#""success_rate_mean":1.0,"#), "{}", lines[2]);
    assert!(lines[2].contains(r#""success_rate_std":0.0,"#), "{}", lines[2]);
}

/// Every number in a JSON value, with its path.
fn numbers(v: &serde_json::Value, path: String, out: &mut Vec<(String, f64)>) {
    match v {
        serde_json::Value::Number(n) => out.push((path, n.as_f64().unwrap())),
        serde_json::Value::Array(a) => a.iter().enumerate().for_each(|(i, x)| numbers(x, format!("{path}[{i}]"), out)),
        serde_json::Value::Object(o) => o.iter().for_each(|(k, x)| numbers(x, format!("{path}.{k}"), out)),
        _ => {}
    }
}

/// No obstacles travel no distance: 0, not -0.0 (an empty f64 sum is -0.0), in JSON and text.
#[test]
fn no_negative_zero_in_outputs() {
    let base = ["simulate", "--scenario", "online_continuous", "--obstacles", "0", "--agents", "2"];
    let json = envopt(&[&base[..], &["--json"]].concat());
    assert!(json.status.success(), "{}", String::from_utf8_lossy(&json.stderr));
    let text = String::from_utf8(json.stdout).unwrap();
    let mut all = Vec::new();
    for (k, l) in text.lines().enumerate() {
        numbers(&serde_json::from_str(l).unwrap(), format!("line {k}"), &mut all);
    }
    assert!(all.iter().any(|(p, _)| p.ends_with(".obstacle_travel")), "{text}");
    let negative_zeros: Vec<&(String, f64)> = all.iter().filter(|(_, v)| *v == 0.0 && v.is_sign_negative()).collect();
    assert!(negative_zeros.is_empty(), "{negative_zeros:?} in {text}");
    assert!(!text.contains("-0"), "{text}");
    // The human-readable lines and table.
    let human = envopt(&base);
    assert!(human.status.success());
    let human = String::from_utf8(human.stdout).unwrap();
    assert!(human.contains("travel 0.00 m"), "{human}");
    assert!(!human.contains("-0"), "{human}");
}

/// A reader that stops reading (`| head`) ends the run at the next write: quietly, exit 0.
#[test]
fn closed_stdout_ends_the_run_quietly() {
    // A pipe whose read end is closed before envopt starts: its first write fails (EPIPE).
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let mut child = Command::new(env!("CARGO_BIN_EXE_envopt"))
        .args(["simulate", "--scenario", "online_continuous", "--episodes", "100000", "--json"])
        .stdout(writer)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // 100 000 episodes take hours: ending in time means the run stopped at the broken pipe.
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if started.elapsed() > Duration::from_secs(60) {
            child.kill().unwrap();
            panic!("envopt went on simulating after its stdout was closed");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = child.wait_with_output().unwrap();
    assert_eq!(status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.stderr.is_empty(), "not quiet: {}", String::from_utf8_lossy(&out.stderr));
}

/// Any other stdout failure is reported as one, not as a trajectory error.
#[test]
fn unwritable_stdout_is_named() {
    let args = ["simulate", "--scenario", "online_continuous", "--json"];
    let out = envopt_to(&args, std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap());
    assert!(!String::from_utf8_lossy(&out.stderr).contains("trajectory"), "{}", String::from_utf8_lossy(&out.stderr));
    assert_refused(&args, out, &["stdout", "No space left"]);
}

#[test]
fn zero_episodes_is_a_usage_error() {
    assert_bad_input(
        &["simulate", "--scenario", "online_continuous", "--episodes", "0"],
        &["--episodes", "at least 1"],
    );
    assert_bad_input(&["compare", "--episodes", "0"], &["--episodes", "at least 1"]);
}

/// A full disk is an unwritable output like any other: exit 2, the file named. Offline
/// trajectories fill the write buffer within the first episode; an online one of two steps
/// fails only when the episode's frames are flushed.
#[test]
fn full_disk_for_the_trajectory_is_refused() {
    assert_bad_input(
        &["simulate", "--scenario", "offline_grid", "--trajectory", "/dev/full"],
        &["trajectory", "/dev/full", "No space left"],
    );
    let cfg = temp_config("short", "[online]\nmax_steps = 2\n");
    assert_bad_input(
        &["simulate", "--scenario", "online_continuous", "--config", &cfg, "--trajectory", "/dev/full"],
        &["trajectory", "/dev/full", "No space left"],
    );
}

#[test]
fn a_long_offline_navigation_shows_progress_and_is_bounded_by_max_work() {
    // 14 bodies × 1 000 000 steps of crawling agents: about 3 s here.
    let crawl =
        "[offline]\nrounds = 0\nagent_max_speed = 0.0000001\nagent_pref_speed = 0.0000001\nmax_steps = 1000000\n";
    let config = temp_config("crawl.toml", crawl);
    let args = ["simulate", "--scenario", "offline_grid", "--config", &config];
    // Beyond the default --max-work (4 000 000, as the daemon's): refused before running, saying
    // how to raise it.
    assert_bad_input(&args, &["--max-work", "14 × 1000000 = 14000000", "raise it with --max-work 14000000"]);
    let out = envopt(&[&args[..], &["--max-work", "14000000", "--json"]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stderr = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = stderr.lines().filter(|l| l.starts_with("envopt: episode 0, navigate step ")).collect();
    assert!(lines.len() >= 2, "a progress line about every second: {stderr}");
    assert!(lines[0].contains("of at most 1000000"), "{}", lines[0]);
    // The summary on stdout is unchanged by the progress lines.
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(stdout.lines().count(), 2, "{stdout}");
    // --quiet: none.
    let out = envopt(&[&args[..], &["--max-work", "14000000", "--quiet"]].concat());
    assert!(out.status.success() && out.stderr.is_empty(), "{}", String::from_utf8_lossy(&out.stderr));
}
