"""Decentralized rollouts in numbers, in one run: lockstep step latency against the centralized
single-world step, the cost of a communication round, the traffic per worker, the daemon's own
per-step cost, and the shortest realtime period.

0. ``worker_cli``: one bare ``python -m envopt.worker`` (no launcher): exec to its token, and
   its resident memory (medians of 5 starts).
1. ``decentralized_lockstep``, per obstacle count (default 10, 18, 100, 1000), GNN depth K
   (default 1 and 2) and layout: ``processes`` (one worker process per obstacle, the default of
   ``envopt.rollout``; only up to ``--processes-up-to`` obstacles) and ``hosts`` (``--hosts``
   worker hosts, ``--obstacles-per-worker`` ⌈m / hosts⌉, one batched forward per step each;
   each count of ``--hosts`` its own rows).
   Counts above 18 are scaled worlds at the paper's density: ``online.scale = m / 10`` tiles of
   the 10-obstacle arena (``--base-obstacles``). The same policy steps a centralized world of
   the same config through the control key (``Client.step``, the policy's batched forward at
   decision steps); the two worlds' episodes alternate (same seeds), so that both see the
   machine in the same state. The per-step wall time is the interval
   between obstacle 0's observation messages for the lockstep world (p50, p90), timed around
   ``step`` plus the policy for the centralized one. ``ratio`` is lockstep p50 over centralized
   p50. The workers decide every ``action_repeat`` steps and hold in between, so the steps at
   which they decide are reported apart (``lockstep_decision_step_p50_us``); for K > 1,
   ``added_per_round_us`` is that p50 over K = 1's (same layout), per communication round,
   ``round_wait_us_p50`` the workers' own wait for their neighbours in a round, and
   ``messages_per_worker_round`` the message frames that reached an obstacle's worker per round
   (its neighbours only; ``…_local`` of them handed over within a host). ``daemon_step_us``: the
   daemon's own per-step cost by part (simulation, observations, publications), from the
   episode messages' ``timing`` when the daemon sends it. ``steps_per_s``: lockstep steps per
   second over whole episodes.
2. ``decentralized_realtime``, per count (default 10 and 18) and layout: the shortest of the
   candidate periods (default 2, 3, 5, 10, 20, 50 ms) at which no worker missed a decision (an
   answer after its tick, or none) in 20 episodes of at most 100 steps; the periods tried on
   the way and their misses.

One JSON line per row.

ENVOPT_BIN=target/release/envopt python clients/python/bench/decentralized.py [--obstacles 10,18,100,1000] [--layers 1,2]
    [--episodes 3] [--hosts 1,2] [--processes-up-to 18] [--max-steps 500] [--big-max-steps 100]
    [--realtime-obstacles 10,18] [--realtime-periods 2,3,5,10,20,50] [--realtime-episodes 20]
"""

import argparse
import json
import os
import pathlib
import sys
import tempfile
import time

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[3] / "tests"))

from conftest import random_policy_file  # noqa: E402
from envopt.daemon import SpawnedDaemon  # noqa: E402
from envopt.policy import PolicyFile  # noqa: E402
from envopt.rollout import Launcher  # noqa: E402


def rss_mib(pid: int) -> float:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def world_scale(m: int, base: int) -> int:
    """``online.scale`` of the bench's world of ``m`` obstacles: 1 (the paper's arena) up to 18,
    ``m / base`` tiles of a ``base``-obstacle arena above."""
    if m <= 18:
        return 1
    if m % base:
        raise SystemExit(f"--obstacles {m}: must be a multiple of --base-obstacles {base} above 18")
    return m // base


class Centralized:
    """One centralized world of the same config, stepped through the control key
    (``Client.step``) an episode at a time, between the lockstep world's episodes of the same
    seeds (so that both see the machine in the same state: its speed drifts by 2× within an
    hour). Each step is timed with the policy's forward (batched over the rows, as a host
    computes it) at decision steps, as a worker's decision is in the lockstep step."""

    def __init__(self, policy: PolicyFile, endpoint: str, m: int, scale: int, config: str) -> None:
        from envopt import Client
        from envopt.rollout import online_config

        self.policy, self.m = policy, m
        self.client = Client(endpoint, timeout=60.0)
        self.world = "bench-central"
        self.client.create(self.world, "online_continuous", online_config(m, scale) + config)

    def episode(self, seed: int) -> list[float]:
        """The per-step wall times of one episode."""
        out = []
        obs, episode = self.client.reset(self.world, seed)
        step, actions = 0, np.zeros((self.m, 2), np.float32)
        while True:
            t = time.perf_counter()
            if step % self.policy.action_repeat == 0:
                actions = batched_actions(self.policy, obs)
            obs, _, outcome = self.client.step(self.world, episode, step, actions)
            out.append(time.perf_counter() - t)
            step = outcome["step"]
            if outcome["terminated"] or outcome["truncated"]:
                return out

    def close(self) -> None:
        try:
            self.client.close_world(self.world)
        finally:
            self.client.close()


def batched_actions(policy: PolicyFile, obs: np.ndarray) -> np.ndarray:
    """One world's actions [m, 2] (float32) in one forward: K = 1 row by row in what it
    computes, K > 1 over the graph of the ids (a worker's within 1e-5)."""
    if policy.layers == 1:
        return np.asarray(policy.head(policy.first_layer(obs)), np.float32)
    return np.asarray(policy.act(obs), np.float32)


def p50(xs) -> float:
    return float(np.median(xs)) if len(xs) else float("nan")


def lockstep_row(daemon, tmp: str, m: int, layers: int, layout: str, hosts: int, a, k1_p50: dict) -> dict:
    from conftest import online_spec

    scale = world_scale(m, a.base_obstacles)
    config = f"max_steps = {a.max_steps if m <= 18 else a.big_max_steps}\n"
    per_worker = 1 if layout == "processes" else -(-m // hosts)
    path = random_policy_file(pathlib.Path(tmp) / f"p{m}-{layers}.npz", online_spec(daemon.endpoint, min(m, 18)), seed=m, layers=layers)
    policy = PolicyFile.load(path)
    seeds = [1_000_000 + k for k in range(a.episodes)]
    t = time.perf_counter()
    launcher = Launcher(
        str(path), m, daemon.endpoint, deadline_ms=max(2_000, 5 * m), config=config, obstacles_per_worker=per_worker, scale=scale, start_timeout=600.0
    )
    startup = time.perf_counter() - t
    # Step latency: the intervals between obstacle 0's observation messages (one per step,
    # published as the step ends), within each episode.
    arrivals: list = []
    sub = launcher.client.session.declare_subscriber(f"envopt/default/{launcher.world}/obs/0", lambda _s, box=arrivals: box.append(time.perf_counter()))
    timings: list = []
    timing_sub = launcher.client.session.declare_subscriber(f"envopt/default/{launcher.world}/episode", lambda x, box=timings: box.append(x.payload.to_bytes()))
    intervals, decision_steps, central = [], [], []
    centralized = Centralized(policy, daemon.endpoint, m, scale, config)
    try:
        rss = [rss_mib(w.pid) for w in launcher.workers]
        steps, seconds, defaulted = 0, 0.0, 0
        for s in seeds:
            arrivals.clear()
            t = time.perf_counter()
            row = launcher.episode(s, timeout=600.0)
            seconds += time.perf_counter() - t
            steps += row["steps"]
            defaulted += row["defaulted"]
            gaps = list(np.diff(arrivals))  # gap k: from observation k to k + 1, i.e. step k
            intervals += gaps
            decision_steps += gaps[:: policy.action_repeat]
            central += centralized.episode(s)
    finally:
        sub.undeclare()
        timing_sub.undeclare()
        launcher.close()
        centralized.close()
    reports = [launcher.reports.get(timeout=30) for _ in range(m)]
    c50, l50 = p50(central), p50(intervals)
    row = {
        "bench": "decentralized_lockstep",
        "obstacles": m,
        "scale": scale,
        "layers": layers,
        "layout": layout,
        "workers": len(launcher.groups),
        "obstacles_per_worker": per_worker,
        "episodes": a.episodes,
        "steps": steps,
        "defaulted": defaulted,
        "steps_per_s": steps / seconds if seconds else None,
        "lockstep_step_p50_us": l50 * 1e6,
        "lockstep_step_p90_us": float(np.percentile(intervals, 90)) * 1e6,
        "lockstep_decision_step_p50_us": p50(decision_steps) * 1e6,
        "centralized_step_p50_us": c50 * 1e6,
        "centralized_step_p90_us": float(np.percentile(central, 90)) * 1e6,
        "ratio": l50 / c50,
        "daemon_step_us": daemon_timing(timings),
        "workers_startup_s": startup,
        "worker_rss_mib_median": float(np.median(rss)),
        "worker_decision_us_p50": p50([r["decision_us_p50"] for r in reports if r.get("decision_us_p50")]),
    }
    if layers == 1:
        k1_p50[(m, layout, per_worker)] = p50(decision_steps)
    else:
        waits = [w for r in reports for w in r["round_us_p50"] if w is not None]
        row["round_wait_us_p50"] = p50(waits) if waits else None
        row["missing_messages"] = sum(r["missing_messages"] for r in reports)
        row["expected_messages"] = sum(r["expected_messages"] for r in reports)
        rounds = max(sum(r["rounds"] for r in reports), 1)
        # Traffic: the message frames that reached an obstacle's worker per round (its listed
        # neighbours'), against the m − 1 of the wildcard subscription before.
        row["messages_per_worker_round"] = sum(r["messages_received"] for r in reports) / rounds
        row["messages_per_worker_round_local"] = sum(r.get("messages_local", 0) for r in reports) / rounds
        row["messages_per_worker_round_hear_all"] = m - 1
        if (m, layout, per_worker) in k1_p50:
            row["added_per_round_us"] = (p50(decision_steps) - k1_p50[(m, layout, per_worker)]) / (layers - 1) * 1e6
    return row


def daemon_timing(frames: list) -> dict | None:
    """The daemon's per-step µs by part over the run's episodes, from the episode messages'
    ``timing`` (absent from daemons that do not send it)."""
    from envopt import protocol as P

    totals: dict[str, float] = {}
    steps = 0
    for b in frames:
        timing = P.decode(b).body.get("timing")
        if not isinstance(timing, dict):
            continue
        steps += int(timing.get("steps", 0))
        for k, v in timing.items():
            if k != "steps" and isinstance(v, (int, float)):
                totals[k] = totals.get(k, 0.0) + float(v)
    if not steps:
        return None
    return {k: round(v / steps, 1) for k, v in totals.items()}


def realtime_row(daemon, tmp: str, m: int, layout: str, hosts: int, a) -> dict:
    """The shortest candidate period with no missed decision over ``episodes`` episodes."""
    from conftest import online_spec

    path = random_policy_file(pathlib.Path(tmp) / f"r{m}.npz", online_spec(daemon.endpoint, m), seed=m)
    per_worker = 1 if layout == "processes" else -(-m // hosts)
    tried = []
    shortest = None
    for period in sorted(int(x) for x in a.realtime_periods.split(",")):
        launcher = Launcher(str(path), m, daemon.endpoint, mode="realtime", period_ms=period, config="max_steps = 100\n", obstacles_per_worker=per_worker)
        try:
            rows = [launcher.episode(1_000_000 + k) for k in range(a.realtime_episodes)]
        finally:
            launcher.close()
        missed, late, steps = sum(r["defaulted"] for r in rows), sum(r["late"] for r in rows), sum(r["steps"] for r in rows)
        tried.append({"period_ms": period, "missed": missed, "stale": late, "decisions": steps * m})
        if missed == 0:
            shortest = period
            break
    return {
        "bench": "decentralized_realtime",
        "obstacles": m,
        "layout": layout,
        "workers": -(-m // per_worker),
        "episodes": a.realtime_episodes,
        "shortest_period_ms": shortest,
        "tried": tried,
    }


def worker_cli_row(daemon, tmp: str, runs: int = 5) -> dict:
    """One bare ``python -m envopt.worker`` (no launcher): the time from exec to its liveliness
    token at the router, and its resident memory once up; medians over ``runs`` starts."""
    import subprocess

    from conftest import online_spec
    from envopt import Client
    from envopt.worker import worker_token

    path = random_policy_file(pathlib.Path(tmp) / "w.npz", online_spec(daemon.endpoint, 4), seed=1)
    times, rss = [], []
    with Client(daemon.endpoint) as c:
        for k in range(runs):
            t = time.perf_counter()
            argv = [sys.executable, "-m", "envopt.worker", "--policy", str(path), "--world", f"bare-{k}", "--obstacle", "0", "--endpoint", daemon.endpoint]
            p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            try:
                while not any(r.ok is not None for r in c.session.liveliness().get(worker_token("default", f"bare-{k}", 0), timeout=1.0)):
                    if time.perf_counter() - t > 60:
                        raise TimeoutError("the worker did not come up within 60 s")
                    time.sleep(0.01)
                times.append(time.perf_counter() - t)
                rss.append(rss_mib(p.pid))
            finally:
                p.terminate()
                p.wait(10)
    return {"bench": "worker_cli", "runs": runs, "startup_s_median": float(np.median(times)), "rss_mib_median": float(np.median(rss))}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--obstacles", default="10,18,100,1000")
    p.add_argument("--layers", default="1,2")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument(
        "--hosts",
        default="1,2",
        help="worker host counts of the hosts layout, each its own rows (default 1,2: on 2 cores the daemon takes one; two hosts exchange K > 1 messages over the wire)",
    )
    p.add_argument("--processes-up-to", type=int, default=18, help="the processes layout (a process per obstacle) up to this many obstacles")
    p.add_argument("--base-obstacles", type=int, default=10, help="obstacles per tile of the scaled worlds (above 18)")
    p.add_argument("--max-steps", type=int, default=500, help="episode length up to 18 obstacles (the scenario's)")
    p.add_argument("--big-max-steps", type=int, default=100, help="episode length of the scaled worlds")
    p.add_argument("--realtime-obstacles", default="10,18")
    p.add_argument("--realtime-periods", default="2,3,5,10,20,50")
    p.add_argument("--realtime-episodes", type=int, default=20)
    a = p.parse_args()

    def ints(text):
        return [int(x) for x in text.split(",") if x.strip()]

    def show(row: dict) -> None:
        print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}), flush=True)

    daemon = SpawnedDaemon("--no-state")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            show(worker_cli_row(daemon, tmp))
            k1: dict = {}
            for m in ints(a.obstacles):
                layouts = (["processes"] if m <= a.processes_up_to else []) + ["hosts"]
                for layers in ints(a.layers):
                    for layout, hosts in [(x, h) for x in layouts for h in (ints(a.hosts) if x == "hosts" else [m])]:
                        show(lockstep_row(daemon, tmp, m, layers, layout, hosts, a, k1))
            for m in ints(a.realtime_obstacles):
                for layout, hosts in [("processes", m)] + [("hosts", h) for h in ints(a.hosts)]:
                    show(realtime_row(daemon, tmp, m, layout, hosts, a))
    finally:
        daemon.stop()


if __name__ == "__main__":
    main()
