"""Worlds spread over several daemons: the same seeds and actions give the same observations,
rewards and episodes as one daemon, and every daemon holds its share of the worlds."""

import numpy as np
import pytest
import torch

from conftest import start_daemon
from envopt import Client
from envopt.torchrl import EnvOptEnv

SHORT = "max_steps = 25\n"  # episodes end inside the run, so resets of done worlds are covered


def policy(td):
    """Deterministic in the observation: the same trajectories take the same actions."""
    obs = td.get(("obstacles", "observation"))
    td.set(("obstacles", "action"), 0.1 * torch.tanh(obs[..., :2] * 3.0 + obs[..., 2:4]))
    return td


def trajectory(env: EnvOptEnv, steps: int = 60):
    env.set_seed(11)
    td = env.reset_worlds([100 + k for k in range(env.batch_size[0])])
    out = env.rollout(steps, policy, auto_reset=False, tensordict=td, break_when_any_done=False)
    return out, sorted((k, s["seed"], s["spl"], s["steps"]) for k, s in env.finished)


def assert_same(a, b):
    for key in [("obstacles", "observation"), ("next", "obstacles", "reward"), ("next", "obstacles", "observation"), ("next", "done")]:
        x, y = a.get(key), b.get(key)
        assert torch.equal(x, y), f"{key}: max difference {(x.float() - y.float()).abs().max()}"


@pytest.mark.parametrize("spread", ["endpoints", "namespaces"])
def test_the_same_seeds_on_one_daemon_and_on_two_give_identical_results(spread):
    one = start_daemon()
    if spread == "endpoints":
        two = [start_daemon(), start_daemon()]
        where = {"endpoints": [d.endpoint for d in two]}
    else:
        two = [start_daemon("--namespace", "x", "--namespace", "y")]
        where = {"endpoint": two[0].endpoint, "namespaces": ["x", "y"]}
    try:
        for d in [one, *two]:
            d.wait_ready()
        single = EnvOptEnv(num_worlds=5, obstacles=4, endpoint=one.endpoint, config=SHORT)
        spread_env = EnvOptEnv(num_worlds=5, obstacles=4, config=SHORT, **where)
        try:
            # 3 worlds on the first daemon, 2 on the second.
            if spread == "endpoints":
                held = [len(Client(d.endpoint, owner=False).worlds()) for d in two]
            else:
                held = [len(Client(two[0].endpoint, ns, owner=False).worlds()) for ns in ("x", "y")]
            assert held == [3, 2], held
            a, finished_a = trajectory(single)
            b, finished_b = trajectory(spread_env)
            assert_same(a, b)
            assert finished_a == finished_b and len(finished_a) >= 5, (finished_a, finished_b)
            # The last world lives on the second daemon; its snapshot is the single daemon's.
            last = single.client_of(4).state(single.worlds[4]), spread_env.client_of(4).state(spread_env.worlds[4])
            assert spread_env.client_of(4) is spread_env.clients[1]
            assert np.array_equal(last[0].agents, last[1].agents) and np.array_equal(last[0].obstacles, last[1].obstacles)
        finally:
            single.close()
            spread_env.close()
    finally:
        for d in [one, *two]:
            d.stop()


def test_bad_spreads_are_refused_with_the_reason(daemon):
    daemon.wait_ready()
    with pytest.raises(ValueError, match="fewer than the 2 daemons"):
        EnvOptEnv(num_worlds=1, endpoints=[daemon.endpoint, daemon.endpoint])
    with pytest.raises(TypeError, match="lists"):
        EnvOptEnv(num_worlds=2, endpoints=daemon.endpoint)
    with pytest.raises(ValueError, match="2 endpoints and 3 namespaces"):
        EnvOptEnv(num_worlds=4, endpoints=[daemon.endpoint] * 2, namespaces=["a", "b", "c"])
    with pytest.raises(ValueError, match="spawn_daemon"):
        EnvOptEnv(num_worlds=2, endpoints=[daemon.endpoint] * 2, spawn_daemon=True)
