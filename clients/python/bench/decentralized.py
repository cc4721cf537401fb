"""Decentralized lockstep step latency against the centralized single-world step, in one run.

For each obstacle count (default 10, 14, 18): a lockstep world with one worker process per
obstacle (``envopt.rollout.Launcher``), and the same policy stepping a centralized world
through ``EnvOptEnv(num_worlds=1)``; the episodes alternate (same seeds), and the per-step
wall time is the interval between obstacle 0's observation messages for the lockstep world
(p50, p90; and the mean over the episodes) and timed around ``env.step`` for the centralized one. Also the workers' start-up time
(spawn to liveliness token), their resident memory and their decision time. Prints one JSON
line per count; ``ratio`` is lockstep p50 over centralized p50, ``target_met``: ≤ 2 at 10 obstacles.

ENVOPT_BIN=target/release/envopt python clients/python/bench/decentralized.py [--obstacles 10,14,18] [--episodes 3]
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
    """Per-step wall times of EnvOptEnv(num_worlds=1) with the same policy (numpy, per row)."""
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
                if step % policy.action_repeat == 0:
                    obs = td.get(("obstacles", "observation")).numpy()[0]
                    act = torch.as_tensor(np.stack([policy.act_local(o) for o in obs]).astype(np.float32))[None]
                td.set(("obstacles", "action"), act)
                t = time.perf_counter()
                td = env.step(td)["next"]
                out.append(time.perf_counter() - t)
                step += 1
    finally:
        env.close()
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--obstacles", default="10,14,18")
    p.add_argument("--episodes", type=int, default=3)
    a = p.parse_args()
    daemon = SpawnedDaemon("--no-state")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for m in [int(x) for x in a.obstacles.split(",")]:
                from conftest import online_spec

                path = random_policy_file(pathlib.Path(tmp) / f"p{m}.npz", online_spec(daemon.endpoint, m), seed=m)
                policy = PolicyFile.load(path)
                seeds = [1_000_000 + k for k in range(a.episodes)]
                t = time.perf_counter()
                launcher = Launcher(str(path), m, daemon.endpoint, deadline_ms=2_000)
                startup = time.perf_counter() - t
                # Step latency: the intervals between obstacle 0's observation messages (one per
                # step, published as the step ends), within each episode.
                arrivals: list = []
                sub = launcher.client.session.declare_subscriber(
                    f"envopt/default/{launcher.world}/obs/0", lambda _s, box=arrivals: box.append(time.perf_counter())
                )
                intervals = []
                try:
                    rss = [rss_mib(w.pid) for w in launcher.workers]
                    steps, seconds = 0, 0.0
                    for s in seeds:
                        arrivals.clear()
                        t = time.perf_counter()
                        row = launcher.episode(s)
                        seconds += time.perf_counter() - t
                        steps += row["steps"]
                        intervals += list(np.diff(arrivals))
                finally:
                    sub.undeclare()
                    launcher.close()
                reports = []
                while not launcher.reports.empty():
                    reports.append(launcher.reports.get())
                central = centralized_steps(policy, daemon.endpoint, m, seeds)
                lock_step = seconds / max(steps, 1)
                c50 = float(np.median(central))
                row = {
                    "bench": "decentralized_lockstep",
                    "obstacles": m,
                    "episodes": a.episodes,
                    "lockstep_step_mean_us": lock_step * 1e6,
                    "lockstep_step_p50_us": float(np.median(intervals)) * 1e6 if intervals else None,
                    "lockstep_step_p90_us": float(np.percentile(intervals, 90)) * 1e6 if intervals else None,
                    "centralized_step_p50_us": c50 * 1e6,
                    "centralized_step_p90_us": float(np.percentile(central, 90)) * 1e6,
                    "ratio": (float(np.median(intervals)) if intervals else lock_step) / c50,
                    "workers_startup_s": startup,
                    "worker_rss_mib_median": float(np.median(rss)),
                    "worker_decision_us_p50": float(np.median([r["decision_us_p50"] for r in reports if r.get("decision_us_p50")])) if reports else None,
                }
                if m == 10:
                    row["target_met"] = bool(row["ratio"] <= 2.0)
                print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}), flush=True)
    finally:
        daemon.stop()


if __name__ == "__main__":
    main()
