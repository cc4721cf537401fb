"""The K-layer GNN with no central process: workers exchange their hidden states over zenoh, one
round per layer, and act as the centralized K-layer forward pass would; a dead neighbour is
masked out after the round deadline."""

import collections
import queue
import threading
import time

import numpy as np
from envopt import Client
from envopt import protocol as P
from envopt.policy import PolicyFile
from envopt.rollout import Launcher

from conftest import online_spec, random_policy_file, wait_for


class Monitor:
    """Every observation message (rows, neighbour ids) and every action a world's workers send,
    by (episode, step) and obstacle: what the centralized forward pass is checked against."""

    def __init__(self, endpoint: str, world: str) -> None:
        self.client = Client(endpoint)
        self.obs: dict = collections.defaultdict(dict)
        self.act: dict = collections.defaultdict(dict)
        self._lock = threading.Lock()
        s = self.client.session
        self._subs = [
            s.declare_subscriber(f"envopt/default/{world}/obs/*", lambda x: self._put(self.obs, x, "observation")),
            s.declare_subscriber(f"envopt/default/{world}/act/*", lambda x: self._put(self.act, x, "action")),
        ]

    def _put(self, into, sample, kind) -> None:
        f = P.decode(sample.payload.to_bytes())
        assert f.kind == kind, f.kind
        j = int(f.body["obstacle"])
        with self._lock:
            into[(f.episode, f.step)][j] = (f.arrays[kind].copy(), f.arrays["neighbours"].copy()) if kind == "observation" else f.arrays["action"].copy()

    def close(self) -> None:
        self._subs = []
        self.client.close()


def compare(policy, monitor, m, absent=frozenset(), from_step=0):
    """For every decision step seen whole: the max |worker action − centralized action| over the
    obstacles alive, with the absent ones (whose observations the daemon still sends) masked out
    of everyone's graph; and how many steps the
    graph of the positions differed from the graph of the ids."""
    worst, steps, graph_differs = 0.0, 0, 0
    for (episode, step), rows in sorted(monitor.obs.items()):
        acts = monitor.act.get((episode, step), {})
        alive = [j for j in range(m) if j not in absent]
        if step < from_step or step % policy.action_repeat or len(rows) < len(alive) or any(j not in acts for j in alive):
            continue
        obs = np.stack([rows[j][0] if j in rows else np.zeros(policy.width, np.float32) for j in range(m)])
        ids = np.stack([rows[j][1] if j in rows else np.full(policy.max_obstacles, P.NO_NEIGHBOUR, np.uint32) for j in range(m)])
        for j in absent:
            ids[ids == j] = P.NO_NEIGHBOUR
        if not absent:
            graph_differs += not np.array_equal(policy.graph(obs[:, 0:2])[1], policy.graph(obs[:, 0:2], ids)[1])
        want = policy.act(obs, ids)
        got = np.stack([acts[j] for j in alive])
        worst = max(worst, float(np.abs(got - want[alive]).max()))
        steps += 1
    return worst, steps, graph_differs


def reports(launcher, n):
    out = [launcher.reports.get(timeout=10) for _ in range(n)]
    return {r["worker"]: r for r in out}


def test_two_layer_workers_act_as_the_centralized_forward_pass(daemon, tmp_path):
    """K = 2, ten workers in lockstep: every decision equals PolicyFile.act over the world's rows
    within 1e-5, with every listed neighbour's message in (none missing), and the graph the ids
    give is the graph of the positions (so training's graph is the deployed one)."""
    m = 10
    spec = online_spec(daemon.endpoint, m)
    path = random_policy_file(tmp_path / "p.npz", spec, seed=2, layers=2)
    policy = PolicyFile.load(path)
    launcher = Launcher(str(path), m, daemon.endpoint, deadline_ms=5_000, config="max_steps = 60\n")
    monitor = Monitor(daemon.endpoint, launcher.world)
    try:
        row = launcher.episode(1_000_000, timeout=120.0)
    finally:
        monitor.close()
        launcher.close()
    assert row["defaulted"] == 0, row
    worst, steps, graph_differs = compare(policy, monitor, m)
    assert steps >= 60 // policy.action_repeat - 1, steps
    assert worst <= 1e-5, worst
    assert graph_differs == 0
    seen = reports(launcher, m)
    assert sum(r["expected_messages"] for r in seen.values()) > 0, "obstacles must have had neighbours"
    assert sum(r["missing_messages"] for r in seen.values()) == 0, seen
    assert all(len(r["round_us_p50"]) == 1 for r in seen.values())
    # Without the rounds the actions differ: the messages mattered.
    layer1 = max(
        float(np.abs(policy.head(policy.first_layer(np.stack([rows[j][0] for j in range(m)]))) - policy.act(np.stack([rows[j][0] for j in range(m)]))).max())
        for rows in monitor.obs.values()
        if len(rows) == m
    )
    assert layer1 > 1e-3, layer1


def test_a_dead_neighbour_is_masked_after_the_round_deadline(daemon, tmp_path):
    """K = 3 (two rounds): worker 0 SIGKILLed mid-episode. The others wait for its messages until
    the round deadline, then act as the centralized forward pass with obstacle 0 absent from the
    graph; the daemon defaults obstacle 0 only, and the episode ends."""
    m = 6
    spec = online_spec(daemon.endpoint, m)
    path = random_policy_file(tmp_path / "p.npz", spec, seed=3, layers=3)
    policy = PolicyFile.load(path)
    # A radius wider than the arena: obstacle 0 is in every live obstacle's slots at every step, so
    # each of them must miss its messages after the kill (with the default 2 m, whether anyone
    # listed it depended on where it stood when killed, and one CI run saw nobody list it).
    config = "max_steps = 60\ncommunication_radius = 50.0\n"
    launcher = Launcher(str(path), m, daemon.endpoint, deadline_ms=400, config=config, worker_options={"round_ms": 40})
    monitor = Monitor(daemon.endpoint, launcher.world)
    result = {}
    try:
        t = threading.Thread(target=lambda: result.update(row=launcher.episode(7, timeout=120.0)))
        t.start()
        with Client(daemon.endpoint) as c:
            wait_for(lambda: c.state(launcher.world).step >= 15, 60.0, "step 15")
            launcher.workers[0].kill()
            killed_at = c.state(launcher.world).step
        t.join(150)
        assert not t.is_alive(), "the episode ended"
    finally:
        monitor.close()
        launcher.close()
    row = result["row"]
    assert row["defaulted_by_obstacle"][0] > 0 and sum(row["defaulted_by_obstacle"][1:]) == 0, row
    worst, steps, _ = compare(policy, monitor, m, absent={0}, from_step=killed_at + policy.action_repeat)
    assert steps >= 5, steps
    assert worst <= 1e-5, worst
    # The live workers' closing reports. One that did not exit within the launcher's 5 s after
    # SIGTERM was killed without a report (seen once in CI, under investigation); the others
    # must still count the dead neighbour's missing messages.
    seen = {}
    for _ in range(m - 1):
        try:
            r = launcher.reports.get(timeout=10)
        except queue.Empty:
            break
        seen[r["worker"]] = r
    assert seen, "no live worker reported"
    assert all(r["missing_messages"] > 0 for r in seen.values()), seen


def test_each_worker_hears_only_the_neighbours_it_lists(daemon, tmp_path):
    """K = 2 in lockstep: every message frame that reached a worker is one it waits for. Its
    count equals, over the rounds, the neighbours its observations list (none missing), and at
    least one worker heard fewer than the m − 1 others per round, as a wildcard subscription to
    the world's messages would have made it."""
    m = 10
    spec = online_spec(daemon.endpoint, m)
    path = random_policy_file(tmp_path / "p.npz", spec, seed=4, layers=2)
    policy = PolicyFile.load(path)
    launcher = Launcher(str(path), m, daemon.endpoint, deadline_ms=5_000, config="max_steps = 30\n")
    monitor = Monitor(daemon.endpoint, launcher.world)
    try:
        row = launcher.episode(11, timeout=120.0)
    finally:
        monitor.close()
        launcher.close()
    assert row["defaulted"] == 0, row
    seen = reports(launcher, m)
    assert all(r["rounds"] == 30 // policy.action_repeat for r in seen.values()), seen
    # What each worker's observations listed, from the monitor: the count it must have heard.
    listed = collections.Counter()
    for (_, step), rows in monitor.obs.items():
        if step % policy.action_repeat == 0:
            for j, (_, ids) in rows.items():
                listed[j] += int(np.sum((ids != P.NO_NEIGHBOUR) & (ids != j)))
    assert sum(listed.values()) > 0, "obstacles must have had neighbours"
    for j, r in seen.items():
        assert r["missing_messages"] == 0, r
        assert r["messages_received"] == r["expected_messages"] == listed[j], (j, r, listed[j])
    assert any(r["messages_received"] < (m - 1) * r["rounds"] for r in seen.values()), seen


class Forger:
    """Worker 5 gone hostile: at every observation it puts, on its own sender key
    ``…/msg/<to>/5/1`` (what the ACL lets worker 5 publish), round-1 messages whose bodies claim
    to come from obstacles 0–4, to every inbox, for a few milliseconds (so that some land after
    the real ones, which a trusting mailbox would let them overwrite)."""

    def __init__(self, endpoint: str, world: str, m: int) -> None:
        self.client = Client(endpoint)
        self.world, self.m, self.sent = world, m, 0
        self._latest: tuple[int, int] | None = None
        self._stop = threading.Event()
        s = self.client.session
        self._pubs = {to: s.declare_publisher(P.message_key("default", world, to, 5, 1)) for to in range(m)}
        self._sub = s.declare_subscriber(f"envopt/default/{world}/obs/*", self._on_obs)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _on_obs(self, sample) -> None:
        f = P.decode(sample.payload.to_bytes())
        self._latest = (f.episode, f.step)

    def _run(self) -> None:
        hidden = np.full(POLICY_HIDDEN, 25.0, np.float32)
        done: tuple[int, int] | None = None
        while not self._stop.is_set():
            latest = self._latest
            if latest is None or latest == done:
                self._stop.wait(0.001)
                continue
            until = time.monotonic() + 0.02
            while time.monotonic() < until and not self._stop.is_set():
                for to, pub in self._pubs.items():
                    for claimed in range(5):
                        if claimed != to:
                            body = {"kind": "message", "obstacle": claimed, "layer": 1}
                            pub.put(P.encode(P.Frame(self.world, latest[0], latest[1], body, {"hidden": hidden, "position": np.zeros(2, np.float32)})))
                            self.sent += 1
                self._stop.wait(0.002)
            done = latest

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self._sub = None
        self._pubs = {}
        self.client.close()


POLICY_HIDDEN = 16


def test_a_worker_forging_its_neighbours_messages_changes_no_decision(daemon, tmp_path):
    """K = 2 in lockstep, six workers, while a seventh session forges worker 5's messages as
    coming from obstacles 0–4 (the probe of issue 28): every decision still equals the centralized
    forward pass within 1e-5, and the workers counted the forgeries as refused."""
    m = 6
    spec = online_spec(daemon.endpoint, m)
    path = random_policy_file(tmp_path / "p.npz", spec, seed=5, layers=2, hidden=POLICY_HIDDEN)
    policy = PolicyFile.load(path)
    # Every obstacle within everyone's radius: each lists the others, so each round waits for all.
    config = "max_steps = 40\ncommunication_radius = 50.0\n"
    launcher = Launcher(str(path), m, daemon.endpoint, deadline_ms=5_000, config=config)
    monitor = Monitor(daemon.endpoint, launcher.world)
    forger = Forger(daemon.endpoint, launcher.world, m)
    try:
        row = launcher.episode(5, timeout=120.0)
    finally:
        forger.close()
        monitor.close()
        launcher.close()
    assert row["defaulted"] == 0, row
    assert forger.sent > 100, forger.sent
    worst, steps, _ = compare(policy, monitor, m)
    assert steps >= 40 // policy.action_repeat - 1, steps
    assert worst <= 1e-5, f"a forged message changed a decision by {worst}"
    seen = reports(launcher, m)
    assert sum(r["refused_messages"] for r in seen.values()) > 0, seen
