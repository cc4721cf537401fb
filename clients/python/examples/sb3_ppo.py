"""Stable-Baselines3 PPO on the online scenario through SuperSuit, with no wrapper of envopt's
own: the README's "Use with SB3" recipe, run unchanged by ``clients/python/tests/test_sb3.py``.

python clients/python/examples/sb3_ppo.py [--endpoint tcp/127.0.0.1:7447] [--cpus 0] [--start-method forkserver] [--steps 2048]

``--cpus 0`` steps the copies in this process (SuperSuit's ``ConcatVecEnv``); ``--cpus N``
steps them in N processes (``ProcConcatVec``). zenoh cannot run in a forked child of a process
that has opened a session, so those processes need the ``forkserver`` or ``spawn`` start
method; under ``fork`` the env refuses with ``envopt.ForkedProcess`` rather than hang.
"""

import argparse
import multiprocessing as mp
import time

import supersuit as ss
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed

from envopt.pettingzoo import online_v0


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447")
    p.add_argument("--obstacles", type=int, default=4)
    p.add_argument("--copies", type=int, default=2)
    p.add_argument("--cpus", type=int, default=0)
    p.add_argument("--start-method", default=None, help="forkserver, spawn or fork (default: Python's)")
    p.add_argument("--steps", type=int, default=2048)
    a = p.parse_args()
    if a.start_method:
        mp.set_start_method(a.start_method)
    env = online_v0.parallel_env(obstacles=a.obstacles, endpoint=a.endpoint, max_cycles=50)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)  # one SB3 env per obstacle
    vec = ss.concat_vec_envs_v1(vec, a.copies, num_cpus=a.cpus, base_class="stable_baselines3")
    try:
        # Not PPO(seed=...): it calls the vec env's seed(), which SuperSuit's wrapper lacks.
        set_random_seed(0)
        model = PPO("MlpPolicy", vec, n_steps=64, batch_size=64, n_epochs=2, verbose=0, device="cpu")
        t = time.perf_counter()
        model.learn(total_timesteps=a.steps)
        print(f"learned {model.num_timesteps} steps in {time.perf_counter() - t:.1f} s over {vec.num_envs} envs", flush=True)
    finally:
        vec.close()
        env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
