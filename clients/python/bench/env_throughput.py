"""Env-steps per second of the online scenario through PettingZoo's ParallelEnv (1 world) and
the batched TorchRL EnvOptEnv (1, 16, 64, 256, 1024 worlds), against VMAS's `navigation` scenario on
CPU torch with the same numbers of environments and controlled entities, in the same run:
samples of the two alternate, and each line gives their medians and the ratio. Prints one JSON
object per measurement.

python clients/python/bench/env_throughput.py [--obstacles 10] [--seconds 1] [--rounds 5] [--big-rounds 3]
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
    done, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        done += step()
    return done / (time.perf_counter() - t0)


def interleaved(steps, rounds, seconds):
    """Median env-steps/s of each stepper, sampled alternately (``rounds`` samples of
    ``seconds`` each), so that the machine's noise hits them alike."""
    for step in steps:
        step()  # warm up
    samples = [[] for _ in steps]
    for _ in range(rounds):
        for out, step in zip(samples, steps, strict=True):
            out.append(timed(step, seconds))
    return [float(np.median(s)) for s in samples]


def parallel_env_stepper(endpoint, obstacles):
    env = online_v0.parallel_env(obstacles=obstacles, endpoint=endpoint)
    env.reset(seed=0)
    zero = np.zeros(2, np.float32)

    def step():
        if not env.agents:
            env.reset()
        env.step({a: zero for a in env.agents})
        return 1

    return env, step


def envopt_stepper(endpoint, worlds, obstacles):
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

    return env, step


def vmas_stepper(worlds, agents):
    import vmas

    env = vmas.make_env("navigation", num_envs=worlds, device="cpu", continuous_actions=True, n_agents=agents, seed=0)
    env.reset()
    actions = [torch.zeros(worlds, 2) for _ in range(agents)]

    def step():
        env.step(actions)
        return worlds

    return step


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--obstacles", type=int, default=10)
    p.add_argument("--seconds", type=float, default=1.0, help="length of one sample")
    p.add_argument("--rounds", type=int, default=5, help="samples per stepper (medians are reported)")
    p.add_argument("--worlds", type=int, nargs="*", default=[1, 16, 64, 256, 1024])
    # 1024 worlds is VMAS's best case on CPU (vectorised torch over the envs). A sample there
    # holds only ~30 steps of either, and creating the worlds and the first steps cost a few
    # seconds, so it takes fewer samples to keep `make bench` short.
    p.add_argument("--big-rounds", type=int, default=3, help="samples per stepper from 1024 worlds up")
    a = p.parse_args()
    torch.set_num_threads(2)
    daemon = SpawnedDaemon("--no-state")
    try:
        env, step = parallel_env_stepper(daemon.endpoint, a.obstacles)
        try:
            (r,) = interleaved([step], a.rounds, a.seconds)
        finally:
            env.close()
        print(json.dumps({"bench": "parallel_env", "worlds": 1, "obstacles": a.obstacles, "env_steps_per_s": round(r, 1)}), flush=True)
        for w in a.worlds:
            env, step = envopt_stepper(daemon.endpoint, w, a.obstacles)
            try:
                rounds = a.big_rounds if w >= 1024 else a.rounds
                ours, vm = interleaved([step, vmas_stepper(w, a.obstacles)], rounds, a.seconds)
            finally:
                env.close()
            row = {
                "bench": "envopt_env",
                "worlds": w,
                "obstacles": a.obstacles,
                "env_steps_per_s": round(ours, 1),
                "vmas_navigation_env_steps_per_s": round(vm, 1),
                "ratio_vs_vmas": round(ours / vm, 3),
                "samples": rounds,
            }
            print(json.dumps(row), flush=True)
    finally:
        daemon.stop()


if __name__ == "__main__":
    main()
