"""The client against a real daemon over zenoh (loopback)."""

import os
import threading
import time

import numpy as np
import pytest

from conftest import free_endpoint, start_daemon
from envopt import Client, DaemonUnavailable, InvalidAction, WorldNotFound
from envopt.errors import EnvOptError, Timeout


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


def test_no_daemon_gives_daemon_unavailable_within_the_timeout():
    t = time.monotonic()
    with pytest.raises(DaemonUnavailable):
        Client(free_endpoint(), connect_timeout=1.0)
    assert time.monotonic() - t < 4.0


def test_killing_the_daemon_mid_episode_gives_a_typed_error_quickly():
    d = start_daemon()
    c = Client(d.endpoint, timeout=2.0, connect_timeout=10.0)
    try:
        c.create("k")
        _, ep = c.reset("k", seed=2)
        c.step("k", ep, 0, np.zeros((10, 2), np.float32))
        d.proc.kill()
        d.proc.wait(5)
        t = time.monotonic()
        with pytest.raises(EnvOptError) as e:
            c.step("k", ep, 1, np.zeros((10, 2), np.float32))
        assert isinstance(e.value, (Timeout, DaemonUnavailable))
        assert time.monotonic() - t < 5.0
    finally:
        c.close()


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
