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


def test_a_failed_reset_keeps_the_batch_consistent(endpoint):
    from envopt import WorldNotFound

    env = EnvOptEnv(num_worlds=3, endpoint=endpoint)
    try:
        env.set_seed(5)
        td = env.reset()
        first = td["obstacles", "observation"].clone()
        td["obstacles", "observation"].zero_()  # the caller's copy: the env does not see this
        env.client.close_world(env.worlds[1])
        seeds_before = env._seeds.bit_generator.state
        with pytest.raises(WorldNotFound):
            env.reset()
        # The failed reset's seeds are given back, so that its retry draws the same ones.
        assert env._seeds.bit_generator.state == seeds_before
        # Worlds 0 and 2 did reset (their second episode); world 1 is done and is not stepped.
        assert env._episodes.tolist() == [2, 1, 2] and env._done.tolist() == [False, True, False]
        out = env.step(td.set(("obstacles", "action"), torch.zeros(3, 10, 2)))["next"]
        assert env._steps.tolist() == [1, 0, 1]
        assert torch.equal(out["obstacles", "observation"][1], first[1]) and out["done"][1].item()
    finally:
        env.close()


def test_closing_against_a_hung_daemon_returns_promptly():
    import os
    import signal
    import time

    from conftest import start_daemon

    d = start_daemon()
    try:
        env = EnvOptEnv(num_worlds=8, endpoint=d.endpoint)
        env.reset()
        os.kill(d.proc.pid, signal.SIGSTOP)
        t = time.monotonic()
        env.close()
        # One shared 1 s deadline for the 8 world closes (plus the session's close).
        assert time.monotonic() - t < 3.0
    finally:
        os.kill(d.proc.pid, signal.SIGCONT)
        d.stop()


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
