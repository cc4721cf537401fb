"""SB3 and SuperSuit recipes, unchanged: PPO through ``pettingzoo_env_to_vec_env_v1`` and
``concat_vec_envs_v1``, in one process and in several; the env pickles into an independent
copy; a forked child refuses with a clear error instead of hanging."""

import pathlib
import pickle
import subprocess
import sys

import numpy as np
import pytest

from envopt import Client
from envopt.pettingzoo import online_v0

pytest.importorskip("stable_baselines3")
pytest.importorskip("supersuit")
RECIPE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "sb3_ppo.py"


def recipe(endpoint, *args, timeout=240):
    return subprocess.run([sys.executable, str(RECIPE), "--endpoint", endpoint, *args], capture_output=True, text=True, timeout=timeout)


def test_the_env_pickles_into_a_copy_with_its_own_world(daemon):
    env = online_v0.parallel_env(obstacles=3, endpoint=daemon.endpoint, max_cycles=7)
    try:
        copy = pickle.loads(pickle.dumps(env))
        try:
            assert copy.world != env.world and copy.possible_agents == env.possible_agents
            with Client(daemon.endpoint, owner=False) as c:
                assert sorted(c.worlds()) == sorted([env.world, copy.world])
            a, _ = env.reset(seed=3)
            b, _ = copy.reset(seed=3)
            assert all(np.array_equal(a[k], b[k]) for k in a), "the copy is the same env"
            for _ in range(7):
                copy.step({k: np.zeros(2, np.float32) for k in copy.agents})
            assert copy.agents == [] and env.agents, "the copy's max_cycles is its own; the original is untouched"
        finally:
            copy.close()
    finally:
        env.close()


def test_sb3_ppo_through_supersuit_in_one_process(daemon):
    daemon.wait_ready()
    out = recipe(daemon.endpoint, "--cpus", "0")
    assert out.returncode == 0 and "learned 2048 steps" in out.stdout, out.stderr[-3000:]


def test_sb3_ppo_through_supersuit_in_several_processes(daemon):
    daemon.wait_ready()
    out = recipe(daemon.endpoint, "--cpus", "2", "--start-method", "forkserver")
    assert out.returncode == 0 and "learned 2048 steps" in out.stdout, out.stderr[-3000:]


def test_a_forked_child_refuses_with_the_fix_instead_of_hanging(daemon):
    daemon.wait_ready()
    out = recipe(daemon.endpoint, "--cpus", "2", "--start-method", "fork", timeout=120)
    assert out.returncode != 0 and "ForkedProcess" in out.stderr and "forkserver" in out.stderr, (out.stdout, out.stderr[-3000:])
