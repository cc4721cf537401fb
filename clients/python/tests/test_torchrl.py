"""TorchRL: spec checks on both environments, a collector run, TorchRL's ParallelEnv, and the
multi-agent conventions (n_agents, group_map as PettingZooWrapper's, render)."""

import functools
import warnings

import numpy as np
import pytest
import torch

warnings.filterwarnings("ignore", message=".*PettingZoo.*")
torch.set_num_threads(1)  # 2 shared cores

from torchrl.collectors import Collector  # noqa: E402
from torchrl.envs import ParallelEnv, PettingZooWrapper, StepCounter, TransformedEnv  # noqa: E402
from torchrl.envs.utils import MarlGroupMapType, check_env_specs  # noqa: E402

from envopt.pettingzoo import online_v0  # noqa: E402
from envopt.pettingzoo.render import COLORS  # noqa: E402
from envopt.torchrl import EnvOptEnv, OfflineEnvOptEnv  # noqa: E402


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


# TorchRL's multi-agent conventions: n_agents, agent_names, group_map as PettingZooWrapper's
# and VmasEnv's, render() as VMAS's.


@pytest.mark.parametrize("group_map", [MarlGroupMapType.ALL_IN_ONE_GROUP, MarlGroupMapType.ONE_GROUP_PER_AGENT], ids=lambda g: g.name)
def test_groups_and_keys_are_pettingzoo_wrappers(endpoint, group_map):
    env = EnvOptEnv(num_worlds=2, obstacles=3, endpoint=endpoint, group_map=group_map)
    pz = online_v0.parallel_env(obstacles=3, endpoint=endpoint)
    wrapped = PettingZooWrapper(pz, group_map=group_map, categorical_actions=False)
    try:
        assert env.n_agents == 3 == len(pz.possible_agents) and env.agent_names == pz.possible_agents
        assert env.group_map == wrapped.group_map
        if group_map is MarlGroupMapType.ALL_IN_ONE_GROUP:
            assert env.group_map == {"agents": pz.possible_agents}
            assert (env.reward_key, env.action_key) == (("agents", "reward"), ("agents", "action"))

        def leaves(spec):
            return {k: (tuple(s.shape), s.dtype) for k, s in spec.items(True, True)}

        # The same per-group observation, action and reward (the wrapper's observation bounds
        # are finite, envopt's unbounded; its extra per-group done flags are not compared).
        for kind in ("observation", "action", "reward"):
            assert leaves(getattr(env, f"full_{kind}_spec_unbatched")) == leaves(getattr(wrapped, f"full_{kind}_spec_unbatched")), kind
        env.set_seed(0)
        check_env_specs(env)
    finally:
        wrapped.close()
        env.close()


def test_n_agents_and_the_default_group(endpoint):
    env = EnvOptEnv(num_worlds=2, obstacles=4, endpoint=endpoint, max_steps=5)
    try:
        assert env.n_agents == 4 and env.group_map == {"obstacles": [f"obstacle_{j}" for j in range(4)]}
        assert TransformedEnv(env, StepCounter()).n_agents == 4  # reached through transforms
        env.set_seed(0)
        td = env.rollout(5, break_when_any_done=False)
        # max_steps: every world is truncated at its 5th step.
        assert td["next", "truncated"][:, -1].all() and not td["next", "truncated"][:, :-1].any()
    finally:
        env.close()


def test_a_split_group_map_routes_each_obstacles_rows(endpoint):
    split = {"a": ["obstacle_2", "obstacle_0"], "b": ["obstacle_1", "obstacle_3"]}
    rows = {"a": [2, 0], "b": [1, 3]}
    whole = EnvOptEnv(num_worlds=2, obstacles=4, endpoint=endpoint)
    parts = EnvOptEnv(num_worlds=2, obstacles=4, endpoint=endpoint, group_map=split)
    try:
        check_env_specs(parts)
        w, p = whole.reset_worlds([7, 8]), parts.reset_worlds([7, 8])
        for g, r in rows.items():
            assert torch.equal(p[g, "observation"], w["obstacles", "observation"][:, r])
        gen = torch.Generator().manual_seed(0)
        for _ in range(3):
            action = 0.1 * (2 * torch.rand(2, 4, 2, generator=gen) - 1)
            w = whole.step(w.set(("obstacles", "action"), action))["next"]
            for g, r in rows.items():
                p.set((g, "action"), action[:, r])
            p = parts.step(p)["next"]
            for g, r in rows.items():
                assert torch.equal(p[g, "observation"], w["obstacles", "observation"][:, r]), g
                assert torch.equal(p[g, "reward"], w["obstacles", "reward"][:, r]), g
    finally:
        parts.close()
        whole.close()


def test_a_bad_group_map_is_refused_before_any_request():
    unreachable = "tcp/127.0.0.1:9"  # no daemon: the checks come first
    with pytest.raises(ValueError, match="wasn't found in any group"):
        EnvOptEnv(obstacles=3, endpoint=unreachable, group_map={"agents": ["obstacle_0", "obstacle_1"]})
    with pytest.raises(ValueError, match="root key"):
        EnvOptEnv(obstacles=2, endpoint=unreachable, group_map={"done": ["obstacle_0", "obstacle_1"]})
    with pytest.raises(TypeError):
        EnvOptEnv(obstacles=2, endpoint=unreachable, group_map="agents")


def test_render_draws_the_chosen_world(endpoint):
    env = EnvOptEnv(num_worlds=2, obstacles=6, endpoint=endpoint)
    try:
        env.reset_worlds([1, 2])
        first, second = env.render(), env.render(mode="rgb_array", env_index=1)
        assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[-1] == 3 and max(first.shape[:2]) == 400
        colours = {tuple(int(v) for v in c) for c in np.unique(first.reshape(-1, 3), axis=0)}
        assert {COLORS["obstacle"], COLORS["agent"], COLORS["goal"]} <= colours
        assert not np.array_equal(first, second), "two seeds, two drawings"
        assert max(env.render(size=100).shape[:2]) == 100
        with pytest.raises(ValueError):
            env.render(mode="human")
        with pytest.raises(IndexError):
            env.render(env_index=2)
    finally:
        env.close()


def test_the_offline_env_renders_too(endpoint):
    env = OfflineEnvOptEnv(num_worlds=1, endpoint=endpoint)
    try:
        env.reset()
        img = env.render()
        assert img.dtype == np.uint8 and img.shape[-1] == 3
    finally:
        env.close()
