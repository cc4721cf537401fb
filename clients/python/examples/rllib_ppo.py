"""RLlib PPO on the online scenario through RLlib's own PettingZoo wrapper
(``ParallelPettingZooEnv``), with no wrapper of envopt's own: RLlib's multi-agent recipe with
only the env line changed, every obstacle acting by one shared policy. Run unchanged by
``clients/python/tests/test_rllib.py``, with the ``rllib`` extra's overlay on the path (RLlib
wants gymnasium 1.2: ``make rllib-overlay``).

PYTHONPATH=target/rllib-overlay python clients/python/examples/rllib_ppo.py [--endpoint tcp/127.0.0.1:7447] [--iterations 1]
"""

import argparse
import time

import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.tune.registry import register_env

from envopt.pettingzoo import online_v0


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447")
    p.add_argument("--obstacles", type=int, default=4)
    p.add_argument("--iterations", type=int, default=1)
    p.add_argument("--batch", type=int, default=200, help="env steps per iteration")
    a = p.parse_args()
    # The env line: envopt's PettingZoo env instead of RLlib's example one.
    register_env("envopt_online", lambda config: ParallelPettingZooEnv(online_v0.parallel_env(obstacles=a.obstacles, endpoint=a.endpoint, max_cycles=50)))
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    config = (
        PPOConfig()
        .environment("envopt_online")
        .multi_agent(policies={"obstacles"}, policy_mapping_fn=lambda agent_id, episode, **kwargs: "obstacles")
        .env_runners(num_env_runners=0)
        .training(train_batch_size_per_learner=a.batch, minibatch_size=a.batch // 2, num_epochs=1)
        .debugging(seed=0)
    )
    algo = config.build_algo()
    try:
        t = time.perf_counter()
        for _ in range(a.iterations):
            result = algo.train()
        steps = int(result["num_env_steps_sampled_lifetime"])
        print(f"trained {steps} env steps in {a.iterations} iterations in {time.perf_counter() - t:.1f} s", flush=True)
    finally:
        algo.stop()
        ray.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
