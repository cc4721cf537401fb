"""TorchRL: spec checks on both environments, a collector run, and TorchRL's ParallelEnv."""

import functools
import warnings

import pytest
import torch

warnings.filterwarnings("ignore", message=".*PettingZoo.*")

from torchrl.collectors import Collector  # noqa: E402
from torchrl.envs import ParallelEnv, PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from envopt.pettingzoo import online_v0  # noqa: E402
from envopt.torchrl import EnvOptEnv  # noqa: E402


@pytest.fixture
def endpoint(daemon):
    return daemon.endpoint


def test_native_batched_env_passes_check_env_specs(endpoint):
    env = EnvOptEnv(num_worlds=4, obstacles=12, endpoint=endpoint)
    try:
        env.set_seed(0)
        check_env_specs(env)
        td = env.rollout(30, break_when_any_done=False)
        assert td.batch_size == torch.Size([4, 30])
        assert td["next", "obstacles", "reward"].shape == (4, 30, 12, 1)
        # The worlds differ (different seeds) and move.
        obs = td["obstacles", "observation"]
        assert not torch.equal(obs[0], obs[1])
        assert not torch.equal(obs[:, 0], obs[:, -1])
    finally:
        env.close()


def test_pettingzoo_wrapper_with_obstacles_in_one_group(endpoint):
    pz = online_v0.parallel_env(obstacles=10, endpoint=endpoint)
    env = PettingZooWrapper(pz, group_map={"obstacles": list(pz.possible_agents)}, categorical_actions=False)
    try:
        check_env_specs(env)
        assert env.action_spec[("obstacles", "action")].shape[-2:] == (10, 2)
    finally:
        env.close()


def test_collector_run(endpoint):
    env = EnvOptEnv(num_worlds=2, endpoint=endpoint)
    try:
        env.set_seed(1)
        collector = Collector(env, policy=None, frames_per_batch=40, total_frames=120)
        frames = 0
        for batch in collector:
            frames += batch.numel()
            assert ("next", "obstacles", "reward") in batch.keys(True)
        collector.shutdown()
        assert frames == 120
    finally:
        env.close()


def test_torchrl_parallel_env(endpoint):
    env = ParallelEnv(2, functools.partial(EnvOptEnv, num_worlds=2, endpoint=endpoint))
    try:
        env.set_seed(3)
        td = env.rollout(10, break_when_any_done=False)
        assert td.batch_size == torch.Size([2, 2, 10])
    finally:
        env.close()
