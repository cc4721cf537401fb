"""Env-steps per second of the online scenario through PettingZoo's ParallelEnv (1 world) and
the batched TorchRL EnvOptEnv (1, 16, 64, 256 worlds), against VMAS's `navigation` scenario on
CPU torch with the same numbers of environments and controlled entities, in the same run.
Prints one JSON object per measurement, then the ratios.

python clients/python/bench/env_throughput.py [--obstacles 10] [--seconds 3]
"""

import argparse
import json
import time
import warnings

import numpy as np
import torch

warnings.filterwarnings("ignore")

from envopt.daemon import SpawnedDaemon  # noqa: E402
from envopt.pettingzoo import online_v0  # noqa: E402
from envopt.torchrl import EnvOptEnv  # noqa: E402


def timed(step, seconds):
    """Runs ``step`` (returns env-steps done) for about ``seconds``; env-steps per second."""
    step()  # warm up
    done, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        done += step()
    return done / (time.perf_counter() - t0)


def bench_parallel_env(endpoint, obstacles, seconds):
    env = online_v0.parallel_env(obstacles=obstacles, endpoint=endpoint)
    env.reset(seed=0)
    zero = np.zeros(2, np.float32)

    def step():
        if not env.agents:
            env.reset()
        env.step({a: zero for a in env.agents})
        return 1

    try:
        return timed(step, seconds)
    finally:
        env.close()


def bench_envopt(endpoint, worlds, obstacles, seconds):
    env = EnvOptEnv(num_worlds=worlds, obstacles=obstacles, endpoint=endpoint)
    env.set_seed(0)
    td = env.reset()
    td.set(("obstacles", "action"), torch.zeros(worlds, obstacles, 2))

    def step():
        nonlocal td
        out = env.step(td)
        nxt = out["next"]
        if nxt["done"].any():
            nxt = env.reset(nxt.set("_reset", nxt["done"].clone()))
        td = nxt.set(("obstacles", "action"), torch.zeros(worlds, obstacles, 2))
        return worlds

    try:
        return timed(step, seconds)
    finally:
        env.close()


def bench_vmas(worlds, agents, seconds):
    import vmas

    env = vmas.make_env("navigation", num_envs=worlds, device="cpu", continuous_actions=True, n_agents=agents, seed=0)
    env.reset()
    actions = [torch.zeros(worlds, 2) for _ in range(agents)]

    def step():
        env.step(actions)
        return worlds

    return timed(step, seconds)


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--obstacles", type=int, default=10)
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--worlds", type=int, nargs="*", default=[1, 16, 64, 256])
    a = p.parse_args()
    torch.set_num_threads(2)
    daemon = SpawnedDaemon("--no-state")
    rows = []
    try:
        r = bench_parallel_env(daemon.endpoint, a.obstacles, a.seconds)
        rows.append({"bench": "parallel_env", "worlds": 1, "obstacles": a.obstacles, "env_steps_per_s": round(r, 1)})
        print(json.dumps(rows[-1]), flush=True)
        for w in a.worlds:
            ours = bench_envopt(daemon.endpoint, w, a.obstacles, a.seconds)
            vm = bench_vmas(w, a.obstacles, a.seconds)
            rows.append({"bench": "envopt_env", "worlds": w, "obstacles": a.obstacles, "env_steps_per_s": round(ours, 1), "vmas_navigation_env_steps_per_s": round(vm, 1), "ratio_vs_vmas": round(ours / vm, 3)})
            print(json.dumps(rows[-1]), flush=True)
    finally:
        daemon.stop()


if __name__ == "__main__":
    main()
