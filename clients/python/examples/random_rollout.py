"""A random-policy rollout of the online scenario through PettingZoo.

python clients/python/examples/random_rollout.py [--endpoint tcp/127.0.0.1:7447 | --spawn] [--obstacles 14]
"""

import argparse

import numpy as np

from envopt.pettingzoo import EPISODE_INFO, online_v0


def main(endpoint, spawn, obstacles, seed):
    env = online_v0.parallel_env(obstacles=obstacles, endpoint=endpoint, spawn_daemon=spawn)
    try:
        observations, infos = env.reset(seed=seed)
        total, steps = 0.0, 0
        while env.agents:
            actions = {a: env.action_space(a).sample() for a in env.agents}
            observations, rewards, terminations, truncations, infos = env.step(actions)
            total += sum(rewards.values())
            steps += 1
        # The last step's info carries the episode's summary (a KeyError here means it did not).
        summary = next(iter(infos.values()))[EPISODE_INFO]
        print(f"{steps} steps, total reward {total:.2f}, SPL {summary['spl']:.3f}, PCTSpeed {summary['pct_speed']:.3f}")
    finally:
        env.close()


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447")
    p.add_argument("--spawn", action="store_true", help="start a private daemon")
    p.add_argument("--obstacles", type=int, default=14)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    np.random.seed(a.seed)
    main(a.endpoint, a.spawn, a.obstacles, a.seed)
