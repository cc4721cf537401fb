"""env-steps/s of one ``EnvOptEnv`` with its worlds on one daemon against the same worlds spread
over two daemons, measured in the same run.

Each daemon may be pinned to a core of its own (``taskset``, when there are at least two
cores and the tool exists). The client runs beside them: on 2 cores the client and the two
daemons share the machine, so this measures what spreading gains there, not on a larger
host. Blocks of ``--steps`` steps alternate between the two set-ups (``--rounds`` of each), so
that the machine's noise hits both alike. Prints one JSON line per block and a summary line
with the medians and their ratio.

ENVOPT_BIN=target/release/envopt python clients/python/bench/shards.py [--worlds 64] [--obstacles 10] [--rounds 5] [--steps 200]
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import time
import warnings

import torch

warnings.filterwarnings("ignore")

from envopt.daemon import SpawnedDaemon  # noqa: E402
from envopt.torchrl import EnvOptEnv  # noqa: E402


def daemon(core: int | None) -> SpawnedDaemon:
    d = SpawnedDaemon("--no-state")
    d.wait_ready()
    if core is not None:
        # Every thread of the daemon (``-a``), the runtime's included.
        subprocess.run(["taskset", "-a", "-cp", str(core), str(d.proc.pid)], check=True, capture_output=True, timeout=10)
    return d


def steps_per_s(env: EnvOptEnv, steps: int) -> float:
    B, M = env.batch_size[0], env.num_obstacles
    high = float(env.world_spec["action"]["high"])
    g = torch.Generator().manual_seed(0)
    td = env.reset()
    t = time.perf_counter()
    for _ in range(steps):
        td.set(("obstacles", "action"), (torch.rand((B, M, 2), generator=g) * 2 - 1) * high)
        td = env.step(td)["next"]
        if td["done"].any():
            td = env.reset(td.set("_reset", td["done"].clone()))
    return steps * B / (time.perf_counter() - t)


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--worlds", type=int, default=64)
    p.add_argument("--obstacles", type=int, default=10)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--no-pin", action="store_true", help="leave the daemons to the scheduler")
    a = p.parse_args()
    cores = sorted(os.sched_getaffinity(0))
    pin = not a.no_pin and len(cores) >= 2 and shutil.which("taskset") is not None
    daemons = [daemon(cores[k] if pin else None) for k in range(2)]
    try:
        one = EnvOptEnv(num_worlds=a.worlds, obstacles=a.obstacles, endpoint=daemons[0].endpoint)
        two = EnvOptEnv(num_worlds=a.worlds, obstacles=a.obstacles, endpoints=[d.endpoint for d in daemons])
        results: dict[str, list[float]] = {"one": [], "two": []}
        try:
            for r in range(a.rounds):
                for name, env in (("one", one), ("two", two)):
                    v = steps_per_s(env, a.steps)
                    results[name].append(v)
                    print(json.dumps({"round": r, "daemons": 1 if name == "one" else 2, "env_steps_per_s": round(v, 1)}), flush=True)
        finally:
            one.close()
            two.close()
    finally:
        for d in daemons:
            d.stop()
    m1, m2 = statistics.median(results["one"]), statistics.median(results["two"])
    print(
        json.dumps(
            {
                "bench": "shards",
                "worlds": a.worlds,
                "obstacles": a.obstacles,
                "cores": len(cores),
                "daemons_pinned": pin,
                "one_daemon_p50": round(m1, 1),
                "two_daemons_p50": round(m2, 1),
                "ratio": round(m2 / m1, 3),
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
