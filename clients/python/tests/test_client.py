"""The client against a real daemon over zenoh (loopback)."""

import os
import threading
import time

import numpy as np
import pytest

from conftest import start_daemon
from envopt import Client, InvalidAction, WorldNotFound, WorldState


def test_hello_create_reset_step(client):
    assert client.hello_reply.body["namespace"] == "default"
    spec = client.create("w0")
    assert spec["obstacles"] == 10 and spec["action"]["width"] == 2
    obs, episode = client.reset("w0", seed=3)
    assert obs.shape == (10, spec["observation"]["width"]) and obs.dtype == np.float32
    assert episode == 1
    hashes = []
    for t in range(20):
        obs, rewards, outcome = client.step("w0", episode, t, np.zeros((10, 2), np.float32))
        assert rewards.shape == (10,)
        assert outcome["step"] == t + 1
        hashes.append(outcome["info"]["state_hash"])
    assert len(set(hashes)) == 20, "the world did not move"
    assert "w0" in client.worlds()


def test_the_same_seed_and_actions_give_the_same_trajectory(client):
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.1, 0.1, size=(15, 10, 2)).astype(np.float32)
    runs = []
    for w in ("a", "b"):
        client.create(w)
        _, ep = client.reset(w, seed=11)
        runs.append([client.step(w, ep, t, actions[t])[2]["info"]["state_hash"] for t in range(15)])
    assert runs[0] == runs[1]


def test_overlapped_resets_equal_one_by_one_and_report_each_failure(client):
    worlds = ["m0", "m1", "m2"]
    for w in worlds:
        client.create(w)
    one_by_one = [client.reset(w, seed=s)[0] for w, s in zip(worlds, (5, 6, 7), strict=True)]
    replies = client.reset_many(worlds[:2] + ["missing"] + worlds[2:], [5, 6, 0, 7])
    assert isinstance(replies[2], WorldNotFound) and "missing" in str(replies[2])
    for (obs, episode), expected in zip(replies[:2] + replies[3:], one_by_one, strict=True):
        assert episode == 2
        np.testing.assert_array_equal(obs, expected)


def test_state_reports_the_episode_step_agents_and_obstacles(client):
    spec = client.create("st")
    _, ep = client.reset("st", seed=4)
    first = client.state("st")
    assert isinstance(first, WorldState)
    assert (first.world, first.episode, first.step) == ("st", ep, 0)
    assert first.agents.shape == (spec["agents"], 7) and first.agents.dtype == np.float32
    assert first.obstacles.shape == (spec["obstacles"], 6) and first.obstacles.dtype == np.float32
    x0, y0, x1, y1 = spec["bounds"]
    for bodies in (first.agents, first.obstacles):
        assert ((x0 <= bodies[:, 0]) & (bodies[:, 0] <= x1) & (y0 <= bodies[:, 1]) & (bodies[:, 1] <= y1)).all()
    assert (first.agents[:, 4] > 0).all(), "agent radii"
    assert (first.obstacles[:, 4:6] > 0).all(), "obstacle half extents"
    push = np.full((spec["obstacles"], 2), spec["action"]["high"], np.float32)
    for t in range(3):
        client.step("st", ep, t, push)
    later = client.state("st")
    assert (later.episode, later.step) == (ep, 3)
    assert not np.array_equal(later.agents[:, :2], first.agents[:, :2]), "the agents did not move"
    assert (later.obstacles[:, 2:4] != 0).any(), "the pushed obstacles report no velocity"
    np.testing.assert_array_equal(later.agents[:, 4:], first.agents[:, 4:], err_msg="radius and goal are fixed within an episode")
    # The arrays are the caller's own: editing one does not touch the next snapshot.
    later.agents[:] = -1.0
    assert (client.state("st").agents[:, 4] > 0).all()


def _batched_rollout(endpoint, worlds=24, steps=12):
    """Observations, rewards and state hashes of a batched rollout (replies of ~100 KB)."""
    rng = np.random.default_rng(3)
    with Client(endpoint, timeout=5.0, connect_timeout=10.0) as c:
        names = [f"s{k}" for k in range(worlds)]
        for w in names:
            c.create(w)
        episodes = [e for _, e in c.reset_many(names, range(worlds))]
        out = []
        for t in range(steps):
            obs, rew, outcomes = c.step_many(
                [(w, e, t) for w, e in zip(names, episodes, strict=True)], rng.uniform(-0.1, 0.1, (worlds * 10, 2)).astype(np.float32)
            )
            out.append((obs.copy(), rew.copy(), [o["info"]["state_hash"] for o in outcomes]))
        return out


def _maps_shared_memory(d):
    with open(f"/proc/{d.proc.pid}/maps") as f:
        return any("/dev/shm/" in line and line.rstrip().endswith(".zenoh") for line in f)


@pytest.mark.skipif(not os.path.exists("/proc/self/maps"), reason="needs Linux /proc")
def test_shared_memory_and_socket_replies_are_identical(daemon):
    socket_only = start_daemon("--no-shared-memory")
    try:
        plain = _batched_rollout(socket_only.endpoint)
        assert not _maps_shared_memory(socket_only)
    finally:
        assert socket_only.stop() == 0
    shared = _batched_rollout(daemon.endpoint)
    assert _maps_shared_memory(daemon), "the daemon sent its replies without shared memory"
    for (o1, r1, h1), (o2, r2, h2) in zip(plain, shared, strict=True):
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        assert h1 == h2


def test_invalid_actions_raise_with_the_daemons_reason(client):
    client.create("w1")
    _, ep = client.reset("w1", seed=1)
    bad = np.zeros((10, 2), np.float32)
    bad[4, 1] = np.nan
    with pytest.raises(InvalidAction) as e:
        client.step("w1", ep, 0, bad)
    assert "obstacle 4" in str(e.value)
    with pytest.raises(InvalidAction):
        client.step("w1", ep, 0, np.zeros((9, 2), np.float32))
    with pytest.raises(WorldNotFound):
        client.reset("nope", seed=0)
    # The world is untouched: step 0 is still next.
    client.step("w1", ep, 0, np.zeros((10, 2), np.float32))


def test_fifty_open_step_close_cycles_leak_no_threads(daemon):
    def cycle(k):
        with Client(daemon.endpoint, connect_timeout=10.0) as c:
            w = f"c{k}"
            c.create(w)
            _, ep = c.reset(w, seed=k)
            c.step(w, ep, 0, np.zeros((10, 2), np.float32))
            c.close_world(w)

    cycle(0)
    baseline = threading.active_count()
    t = time.monotonic()
    for k in range(1, 51):
        cycle(k)
    assert threading.active_count() <= baseline + 2, f"{threading.active_count()} threads after 50 cycles (baseline {baseline})"
    assert time.monotonic() - t < 60


def test_a_trajectory_through_python_equals_the_rust_simulation(client, tmp_path):
    """Zero obstacle actions through the daemon = the `none` controller of `envopt simulate`."""
    import json
    import subprocess

    from conftest import BINARY
    from envopt import protocol as P

    seed = 9
    traj = tmp_path / "t.jsonl"
    out = subprocess.run(
        [str(BINARY), "simulate", "--scenario", "online_continuous", "--controller", "none", "--seed", str(seed), "--json", "--trajectory", str(traj)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    rust_metrics = json.loads(out.stdout.splitlines()[0])
    frames = [json.loads(line) for line in traj.read_text().splitlines() if '"frame"' in line]
    client.create("cmp")
    _, ep = client.reset("cmp", seed=seed)
    step, summary = 0, None
    while summary is None:
        state = client.request(P.world_ctl("default", "cmp"), P.Frame("cmp", 0, 0, {"kind": "state"}))
        expect = np.array(frames[step]["agents"])
        np.testing.assert_allclose(state.arrays["agents"][:, :2], expect, atol=2e-6, err_msg=f"step {step}")
        _, _, outcome = client.step("cmp", ep, step, np.zeros((10, 2), np.float32))
        step = outcome["step"]
        summary = outcome["info"].get("episode")
    assert step == rust_metrics["steps"] == len(frames) - 1
    for k in ("spl", "pct_speed", "success_rate", "obstacle_travel"):
        assert summary[k] == rust_metrics[k], k
