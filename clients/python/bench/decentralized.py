"""Decentralized rollouts in numbers, in one run: lockstep step latency against the centralized
single-world step, the cost of a communication round, and the shortest realtime period.

0. ``worker_cli``: one bare ``python -m envopt.worker`` (no launcher): exec to its token, and
   its resident memory (medians of 5 starts).
1. ``decentralized_lockstep``, per obstacle count (default 10, 14, 18) and GNN depth K (default
   1 and 2): a lockstep world with one worker process per obstacle (``envopt.rollout.Launcher``),
   and the same policy stepping a centralized world through ``EnvOptEnv(num_worlds=1)`` (K = 1:
   each row alone; K > 1: the K-layer forward over the world's rows); the episodes alternate
   (same seeds). The per-step wall time is the interval between obstacle 0's observation
   messages for the lockstep world (p50, p90), timed around ``env.step`` plus the policy for the
   centralized one. ``ratio`` is lockstep p50 over centralized p50 (``target_met``: ≤ 2 at 10
   obstacles, K = 1). The workers decide every ``action_repeat`` steps and hold in between, so
   the steps at which they decide are reported apart (``lockstep_decision_step_p50_us``); for
   K > 1, ``added_per_round_us`` is that p50 over K = 1's, per communication round, and
   ``round_wait_us_p50`` the workers' own wait for their neighbours in a round, and
   ``messages_per_worker_round`` the message frames that reached a worker per round (its
   neighbours only; ``…_hear_all`` is the m − 1 of a subscription to all). Also the
   workers' start-up time (spawn to liveliness token), resident memory and decision time.
2. ``decentralized_realtime``, per count (default 10 and 18): the shortest of the candidate
   periods at which no worker missed a decision (an answer after its tick, or none) in 20
   episodes of at most 100 steps; the periods tried on the way and their misses.

One JSON line per row.

ENVOPT_BIN=target/release/envopt python clients/python/bench/decentralized.py [--obstacles 10,14,18] [--layers 1,2] [--episodes 3]
    [--realtime-obstacles 10,18] [--realtime-periods 5,10,20,50] [--realtime-episodes 20]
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


def centralized_steps(policy: PolicyFile, endpoint: str, obstacles: int, seeds) -> list[float]:
    """Per-step wall times of EnvOptEnv(num_worlds=1) with the same policy (numpy), the policy's
    forward included at decision steps (as a worker's decision is in the lockstep step)."""
    import torch

    from envopt.torchrl import EnvOptEnv

    torch.set_num_threads(1)
    env = EnvOptEnv(num_worlds=1, obstacles=obstacles, endpoint=endpoint)
    out = []
    try:
        for seed in seeds:
            td = env.reset_worlds([seed])
            step = 0
            while not env._done.all():
                t = time.perf_counter()
                if step % policy.action_repeat == 0:
                    obs = td.get(("obstacles", "observation")).numpy()[0]
                    act = torch.as_tensor(policy.deployed_actions(obs))[None]
                td.set(("obstacles", "action"), act)
                td = env.step(td)["next"]
                out.append(time.perf_counter() - t)
                step += 1
    finally:
        env.close()
    return out


def lockstep_row(daemon, tmp: str, m: int, layers: int, episodes: int, k1_p50: dict) -> dict:
    from conftest import online_spec

    path = random_policy_file(pathlib.Path(tmp) / f"p{m}-{layers}.npz", online_spec(daemon.endpoint, m), seed=m, layers=layers)
    policy = PolicyFile.load(path)
    seeds = [1_000_000 + k for k in range(episodes)]
    t = time.perf_counter()
    launcher = Launcher(str(path), m, daemon.endpoint, deadline_ms=2_000)
    startup = time.perf_counter() - t
    # Step latency: the intervals between obstacle 0's observation messages (one per step,
    # published as the step ends), within each episode.
    arrivals: list = []
    sub = launcher.client.session.declare_subscriber(f"envopt/default/{launcher.world}/obs/0", lambda _s, box=arrivals: box.append(time.perf_counter()))
    intervals, decision_steps = [], []
    try:
        rss = [rss_mib(w.pid) for w in launcher.workers]
        steps, seconds, defaulted = 0, 0.0, 0
        for s in seeds:
            arrivals.clear()
            t = time.perf_counter()
            row = launcher.episode(s)
            seconds += time.perf_counter() - t
            steps += row["steps"]
            defaulted += row["defaulted"]
            gaps = list(np.diff(arrivals))  # gap k: from observation k to k + 1, i.e. step k
            intervals += gaps
            decision_steps += gaps[:: policy.action_repeat]
    finally:
        sub.undeclare()
        launcher.close()
    reports = [launcher.reports.get(timeout=10) for _ in range(m)]
    central = centralized_steps(policy, daemon.endpoint, m, seeds)
    c50, p50 = float(np.median(central)), float(np.median(intervals))
    row = {
        "bench": "decentralized_lockstep",
        "obstacles": m,
        "layers": layers,
        "episodes": episodes,
        "defaulted": defaulted,
        "lockstep_step_mean_us": seconds / max(steps, 1) * 1e6,
        "lockstep_step_p50_us": p50 * 1e6,
        "lockstep_step_p90_us": float(np.percentile(intervals, 90)) * 1e6,
        "lockstep_decision_step_p50_us": float(np.median(decision_steps)) * 1e6,
        "centralized_step_p50_us": c50 * 1e6,
        "centralized_step_p90_us": float(np.percentile(central, 90)) * 1e6,
        "ratio": p50 / c50,
        "workers_startup_s": startup,
        "worker_rss_mib_median": float(np.median(rss)),
        "worker_decision_us_p50": float(np.median([r["decision_us_p50"] for r in reports if r.get("decision_us_p50")])),
    }
    if layers == 1:
        k1_p50[m] = float(np.median(decision_steps))
        if m == 10:
            row["target_met"] = bool(row["ratio"] <= 2.0)
    else:
        waits = [w for r in reports for w in r["round_us_p50"] if w is not None]
        row["round_wait_us_p50"] = float(np.median(waits)) if waits else None
        row["missing_messages"] = sum(r["missing_messages"] for r in reports)
        row["expected_messages"] = sum(r["expected_messages"] for r in reports)
        # Traffic: the message frames that reached a worker per round, against the m − 1 every
        # worker heard while it subscribed to all of its world's messages.
        row["messages_per_worker_round"] = sum(r["messages_received"] for r in reports) / max(sum(r["rounds"] for r in reports), 1)
        row["messages_per_worker_round_hear_all"] = m - 1
        if m in k1_p50:
            row["added_per_round_us"] = (float(np.median(decision_steps)) - k1_p50[m]) / (layers - 1) * 1e6
    return row


def realtime_row(daemon, tmp: str, m: int, periods, episodes: int) -> dict:
    """The shortest candidate period with no missed decision over ``episodes`` episodes."""
    from conftest import online_spec

    path = random_policy_file(pathlib.Path(tmp) / f"r{m}.npz", online_spec(daemon.endpoint, m), seed=m)
    tried = []
    shortest = None
    for period in sorted(periods):
        launcher = Launcher(str(path), m, daemon.endpoint, mode="realtime", period_ms=period, config="max_steps = 100\n")
        try:
            rows = [launcher.episode(1_000_000 + k) for k in range(episodes)]
        finally:
            launcher.close()
        missed, late, steps = sum(r["defaulted"] for r in rows), sum(r["late"] for r in rows), sum(r["steps"] for r in rows)
        tried.append({"period_ms": period, "missed": missed, "stale": late, "decisions": steps * m})
        if missed == 0:
            shortest = period
            break
    return {"bench": "decentralized_realtime", "obstacles": m, "episodes": episodes, "shortest_period_ms": shortest, "tried": tried}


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
    p.add_argument("--obstacles", default="10,14,18")
    p.add_argument("--layers", default="1,2")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--realtime-obstacles", default="10,18")
    p.add_argument("--realtime-periods", default="5,10,20,50")
    p.add_argument("--realtime-episodes", type=int, default=20)
    a = p.parse_args()

    def ints(text):
        return [int(x) for x in text.split(",") if x.strip()]

    daemon = SpawnedDaemon("--no-state")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in worker_cli_row(daemon, tmp).items()}), flush=True)
            k1: dict = {}
            for m in ints(a.obstacles):
                for layers in ints(a.layers):
                    row = lockstep_row(daemon, tmp, m, layers, a.episodes, k1)
                    print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}), flush=True)
            for m in ints(a.realtime_obstacles):
                print(json.dumps(realtime_row(daemon, tmp, m, ints(a.realtime_periods), a.realtime_episodes)), flush=True)
    finally:
        daemon.stop()


if __name__ == "__main__":
    main()
