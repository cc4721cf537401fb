"""The torch-free policy (``envopt.policy.PolicyFile``) and its export (``python -m envopt.export``):
the same actions as the torch actor on real daemon observations, one obstacle's communication
rounds, loading without torch, refused files and checkpoints."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from envopt.policy import FORMAT, META, PolicyFile, weight_shapes

WIDTH = 98  # 6 + 4 × 9 + 8 × 7: the daemon's online layout


def meta(layers, hidden):
    return {
        "format": FORMAT,
        "scenario": "online",
        "layers": layers,
        "hidden": hidden,
        "action_repeat": 5,
        "high": 0.1,
        "layout": {"max_agents": 4, "max_obstacles": 8, "width": WIDTH},
        "scales": {"radius": 2.0, "speed": 0.1, "center": [5.0, 5.0], "extent": 5.0},
        "world_spec": {},
        "frames": 0,
    }


def random_policy(layers=1, hidden=8, seed=0):
    """A PolicyFile with random weights, built without torch."""
    rng = np.random.default_rng(seed)
    weights = {k: (rng.standard_normal(s) * 0.3).astype(np.float32) for k, s in weight_shapes(hidden, layers).items()}
    return PolicyFile(weights, meta(layers, hidden))


def random_rows(m=10, seed=0):
    """Observation rows with random features and masks, positions in the 10 m world."""
    rng = np.random.default_rng(seed)
    obs = rng.standard_normal((m, WIDTH)).astype(np.float32)
    k = 6 + 4 * 8
    obs[:, k : k + 4] = rng.random((m, 4)) < 0.5
    k += 4 + 8 * 6
    obs[:, k : k + 8] = rng.random((m, 8)) < 0.5
    obs[:, 0:2] = rng.random((m, 2)) * 6
    return obs


def daemon_observations(endpoint, obstacles, seed, steps=15):
    """The world spec and every observation [M, D] of a reset and ``steps`` random steps."""
    from envopt import Client

    rng = np.random.default_rng(seed)
    world = f"w{obstacles}"
    with Client(endpoint, timeout=5.0, connect_timeout=10.0) as c:
        spec = c.create(world, "online_continuous", f"[online]\nobstacles = {obstacles}\n")
        obs, episode = c.reset(world, seed)
        seen = [obs.copy()]
        high = float(spec["action"]["high"])
        for t in range(steps):
            obs, _, outcome = c.step(world, episode, t, rng.uniform(-high, high, (obstacles, 2)).astype(np.float32))
            seen.append(obs.copy())
            if outcome["terminated"] or outcome["truncated"]:
                break
        c.close_world(world)
    return spec, seen


def write_checkpoint(path, spec, layers, hidden=16, seed=0, scenario="online"):
    """A checkpoint as ``envopt.train`` writes it, with random weights (the actor's head, zero
    at initialization, drawn too so that the actions are not all zero)."""
    torch = pytest.importorskip("torch")
    from envopt.learn import config as C
    from envopt.learn.checkpoint import build_networks

    config = C.defaults(scenario).update({"layers": layers, "hidden": hidden} if scenario == "online" else {}, "test")
    if scenario == "online":
        config.action_repeat = 3
    torch.manual_seed(seed)
    policy, critic = build_networks(config.validate(), spec)
    if scenario == "online":
        with torch.no_grad():
            policy.head.weight.normal_(0.0, 0.5)
            policy.head.bias[:2].normal_(0.0, 0.2)
    state = {"format": "envopt-checkpoint-1", "config": config.as_dict(), "world_spec": spec, "policy": policy.state_dict(), "critic": critic.state_dict()}
    torch.save(state | {"frames": 1234, "iteration": 7}, path)
    return policy


def torch_actions(actor, obs, high):
    """The online actor's deterministic action, as training and evaluation compute it."""
    import torch

    from envopt.learn.models import distribution

    with torch.no_grad():
        loc, scale = actor(torch.as_tensor(obs))
        return distribution(loc, scale, high).deterministic_sample.numpy()


@pytest.mark.parametrize("layers", [1, 2])
def test_exported_policy_acts_as_the_torch_actor_on_daemon_observations(daemon, tmp_path, capsys, layers):
    torch = pytest.importorskip("torch")
    from envopt import export

    spec10, seen10 = daemon_observations(daemon.endpoint, 10, seed=3)
    _, seen14 = daemon_observations(daemon.endpoint, 14, seed=4)
    actor = write_checkpoint(tmp_path / "checkpoint.pt", spec10, layers)
    assert export.main([str(tmp_path / "checkpoint.pt"), str(tmp_path / "policy.npz")]) == 0
    line = capsys.readouterr().out.strip()
    assert re.fullmatch(rf"wrote {re.escape(str(tmp_path / 'policy.npz'))}: K={layers}, action_repeat=3, \d+ bytes", line), line
    policy = PolicyFile.load(tmp_path / "policy.npz")
    assert (policy.layers, policy.hidden, policy.action_repeat, policy.high, policy.width) == (layers, 16, 3, 0.1, WIDTH)
    assert policy.meta["world_spec"] == spec10 and policy.meta["frames"] == 1234
    assert policy.meta["scales"] == {"radius": 2.0, "speed": 0.1, "center": [5.0, 5.0], "extent": 5.0}
    high = float(spec10["action"]["high"])
    agents = edges = 0
    for obs in seen10 + seen14:
        want = torch_actions(actor, obs, high)
        got = policy.act(obs)
        assert got.shape == (len(obs), 2)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
        assert np.abs(got).max() > 0.01 * high and np.abs(got).max() <= high
        with torch.no_grad():
            np.testing.assert_allclose(policy.first_layer(obs), actor.gnn.local(torch.as_tensor(obs)).numpy(), rtol=0, atol=1e-5)
        agents += obs[:, 38:42].sum()
        edges += policy.graph(obs[:, 0:2])[1].sum()
    assert agents > 0 and edges > 0, "the observations must have neighbours (agents, and obstacles within the radius)"
    # The same file from the checkpoint directly.
    np.testing.assert_array_equal(PolicyFile.from_checkpoint(tmp_path / "checkpoint.pt").act(seen14[-1]), policy.act(seen14[-1]))


def test_one_obstacle_per_round_gets_the_world_forward():
    """What a worker runs: its first layer, then per round its neighbours' states (those its
    observation lists: within the radius, the nearest max_obstacles) through layer(), then the head."""
    for layers in (1, 2, 3):
        policy = random_policy(layers, seed=layers)
        obs = random_rows(12, seed=layers)
        obs[0, 0:2] = [9.5, 9.5]  # far from the others: no neighbours at all
        want = policy.act(obs)
        pos = obs[:, 0:2].astype(np.float64)
        h = policy.first_layer(obs)
        for index in range(1, layers):
            new = []
            for i in range(len(obs)):
                near = sorted((np.sum(((pos[j] - pos[i]) / 2.0) ** 2), j) for j in range(len(obs)) if j != i)
                js = [j for d2, j in near if d2 <= 1.0][: policy.max_obstacles]
                new.append(policy.layer(index, h[i], h[js], pos[js] - pos[i], np.ones(len(js))))
            h = np.stack(new)
        np.testing.assert_allclose(policy.head(h), want, rtol=0, atol=1e-12)
        if layers > 1:
            assert not np.allclose(policy.head(policy.first_layer(obs)), want), "the rounds must matter"
        else:
            np.testing.assert_allclose(np.stack([policy.act_local(row) for row in obs]), want, rtol=0, atol=1e-12)


def test_the_graph_is_the_observations_neighbour_lists():
    """Row i hears the obstacles i's observation lists: within the radius, the nearest
    max_obstacles (ties by index). From positions, and from the ids an observation message
    carries, the same graph; torch's training graph is the same too."""
    policy = random_policy(2, seed=7)
    pos = random_rows(14, seed=7)[:, 0:2].astype(np.float64) / 2  # crowded: 14 obstacles in 3 m × 3 m
    pos[3] = pos[4]  # a tie: equal distances from everyone, the lower index first
    ids = np.full((14, policy.max_obstacles), np.iinfo(np.uint32).max, dtype=np.uint32)
    crowded = 0
    for i in range(14):
        near = sorted((np.sum(((pos[j] - pos[i]) / 2.0) ** 2), j) for j in range(14) if j != i)
        inside = [j for d2, j in near if d2 <= 1.0]
        crowded += len(inside) > policy.max_obstacles
        listed = inside[: policy.max_obstacles]
        ids[i, : len(listed)] = listed
    assert crowded > 0, "some obstacle must have more neighbours within the radius than slots"
    offsets, from_positions = policy.graph(pos)
    _, from_ids = policy.graph(pos, ids)
    np.testing.assert_array_equal(from_positions, from_ids)
    assert from_ids.sum(1).max() == policy.max_obstacles
    torch = pytest.importorskip("torch")
    from envopt.policy import within_graph

    np.testing.assert_array_equal(within_graph(torch.as_tensor(offsets / 2.0), policy.max_obstacles).numpy(), from_ids.astype(bool))
    # The torch actor trained on that graph acts as the numpy policy on crowded rows.
    from envopt.learn.models import GNNActor, Layout, Scales

    actor = GNNActor(Layout(4, 8), Scales(2.0, 0.1, (5.0, 5.0), 5.0), hidden=policy.hidden, layers=2)
    actor.load_state_dict({k: torch.as_tensor(v) for k, v in policy.weights.items()})
    rows = random_rows(14, seed=7)
    rows[:, 0:2] = pos
    np.testing.assert_allclose(torch_actions(actor, rows, policy.high), policy.act(rows), rtol=0, atol=1e-6)


def test_act_local_needs_one_layer_and_one_row():
    with pytest.raises(ValueError, match="1-layer"):
        random_policy(2).act_local(random_rows(1)[0])
    with pytest.raises(ValueError, match=r"shape \[D\]"):
        random_policy(1).act_local(random_rows(3))
    with pytest.raises(ValueError, match="width 97"):
        random_policy(1).act(np.zeros((3, 97)))
    with pytest.raises(ValueError, match="out of range"):
        random_policy(2).layer(2, np.zeros(8), np.zeros((1, 8)), np.zeros((1, 2)), np.ones(1))


def test_in_tiles_reads_the_own_position_within_its_tile():
    """A scaled world's obstacle 30 m along x (tile 3) acts, in the tile frame, as the same
    obstacle at the same place in tile 0; without it, its own x is out of the trained range and
    the action differs. Only the own x changes: y and the (relative) neighbours do not."""
    policy, rows = random_policy(1, seed=4), random_rows(6, seed=4)
    shifted = rows.copy()
    shifted[:, 0] += 30.0
    base = policy.act(rows)
    assert not np.allclose(policy.act(shifted), base, atol=1e-6), "the absolute x is an input"
    policy.in_tiles(10.0)
    assert policy.tile_width == 10.0
    # (x + 30 in float32, as the daemon sends it, is rounded: 1e-9 here)
    np.testing.assert_allclose(policy.act(shifted), base, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(policy.act(rows), base)
    flipped = rows.copy()
    flipped[:, 1] += 30.0
    assert not np.allclose(policy.act(flipped), base, atol=1e-6), "y is not wrapped"
    assert policy.in_tiles(None).tile_width is None
    for bad in (0.0, -10.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="tile width"):
            random_policy(1).in_tiles(bad)


def test_loading_and_acting_need_no_torch(tmp_path):
    policy = random_policy(2, seed=5)
    policy.save(tmp_path / "p.npz")
    obs = random_rows(9, seed=5)
    np.save(tmp_path / "obs.npy", obs)
    code = """
import sys
sys.modules["torch"] = None  # any import of torch raises
import numpy as np
import zenoh  # noqa: F401 (a worker talks to the daemon)
from envopt.policy import PolicyFile, load_checkpoint
policy = PolicyFile.load(sys.argv[1])
np.save(sys.argv[3], policy.act(np.load(sys.argv[2])))
try:
    load_checkpoint("x.pt")
except ImportError:
    print("checkpoints need torch")
"""
    done = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "p.npz"), str(tmp_path / "obs.npy"), str(tmp_path / "out.npy")], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "checkpoints need torch"
    np.testing.assert_array_equal(np.load(tmp_path / "out.npy"), policy.act(obs))


def test_bad_policy_files_are_refused_by_name(tmp_path):
    good = random_policy(2)
    good.save(tmp_path / "good.npz")
    loaded = PolicyFile.load(tmp_path / "good.npz")
    assert loaded.meta == good.meta and loaded.weights.keys() == good.weights.keys()

    def write(name, weights, info):
        path = tmp_path / name
        with open(path, "wb") as fh:
            np.savez(fh, **weights, **({} if info is None else {META: np.frombuffer(json.dumps(info).encode(), np.uint8)}))
        return path

    w, m = dict(good.weights), good.meta
    cases = [
        (write("missing.npz", {k: v for k, v in w.items() if k != "gnn.messages.0.edge.weight"}, m), r"missing \['gnn.messages.0.edge.weight'\]"),
        (write("format.npz", w, m | {"format": "envopt-policy-0"}), "format 'envopt-policy-0', expected 'envopt-policy-1'"),
        (write("shape.npz", w | {"head.weight": np.zeros((4, 9), np.float32)}, m), r"wrong weight shapes .*'head.weight': \(\(4, 9\), \(4, 8\)\)"),
        (write("layers.npz", w, m | {"layers": 1}), r"unexpected \['gnn.messages.0"),
        (write("dtype.npz", w | {"head.bias": np.zeros(4)}, m), r"float32, these are not: \['head.bias'\]"),
        (write("nometa.npz", w, None), "no __meta__"),
        (write("width.npz", w, m | {"layout": m["layout"] | {"width": 99}}), "width 99"),
    ]
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    cases.append((tmp_path / "junk.npz", "not a readable policy file"))
    for path, problem in cases:
        with pytest.raises(ValueError, match=re.escape(str(path)) + ".*" + problem):
            PolicyFile.load(path)
    with pytest.raises(FileNotFoundError, match="no policy file"):
        PolicyFile.load(tmp_path / "absent.npz")


def test_export_refuses_bad_input_with_status_2(tmp_path, capsys):
    pytest.importorskip("torch")
    from envopt import export
    from envopt import policy as P
    from envopt.train import build_networks, load_checkpoint  # still importable from train

    assert (build_networks, load_checkpoint) == (P.build_networks, P.load_checkpoint)
    assert export.main([str(tmp_path / "missing.pt"), str(tmp_path / "p.npz")]) == 2
    assert f"no checkpoint at {tmp_path / 'missing.pt'}" in capsys.readouterr().err
    offline_spec = {"observation": {"width": 4 * 8 * 8}}
    write_checkpoint(tmp_path / "offline.pt", offline_spec, 1, scenario="offline")
    with pytest.raises(ValueError, match=rf"{re.escape(str(tmp_path / 'offline.pt'))} is a checkpoint of the offline scenario .*only online"):
        P.PolicyFile.from_checkpoint(tmp_path / "offline.pt")  # an offline one exports as a designer (test_shipped_policies.py)
    (tmp_path / "junk.pt").write_bytes(b"junk")
    assert export.main([str(tmp_path / "junk.pt"), str(tmp_path / "p.npz")]) == 2
    assert "not a readable envopt checkpoint" in capsys.readouterr().err
    spec = {
        "max_observed_agents": 4,
        "max_observed_obstacles": 8,
        "observation": {"width": WIDTH},
        "action": {"high": 0.1},
        "communication_radius": 2.0,
        "bounds": [0, 0, 10, 10],
    }
    write_checkpoint(tmp_path / "online.pt", spec, 1)
    out = tmp_path / "no-such-folder" / "p.npz"
    assert export.main([str(tmp_path / "online.pt"), str(out)]) == 2
    assert f"cannot write {out}" in capsys.readouterr().err
    assert not (tmp_path / "p.npz").exists() and not (tmp_path / "no-such-folder").exists()
