"""Worker hosts: many obstacles in one process (``python -m envopt.worker --obstacles 0-99``,
``envopt.rollout --obstacles-per-worker N``), one batched forward per step, and on the wire the
same keys and tokens as their obstacles' separate workers."""

import json
import pickle
import subprocess
import threading

from envopt import Client
from envopt.policy import PolicyFile
from envopt.rollout import Launcher, centralized

from conftest import PY, online_spec, printed_worker_commands, random_policy_file, rollout_argv, wait_for
from test_message_passing import Monitor, compare, reports

METRICS = ("spl", "pct_speed", "success_rate", "collisions", "obstacle_travel", "steps", "seed")


def test_hosts_in_lockstep_equal_the_centralized_run(daemon, tmp_path):
    """Ten obstacles in three hosts (4, 4 and 2 obstacles): the same episodes as the policy run
    in one process, nothing defaulted, and each host decided for its obstacles in batches."""
    m = 10
    policy = random_policy_file(tmp_path / "p.npz", online_spec(daemon.endpoint, m), seed=1)
    seeds = [1_000_000, 1_000_001]
    launcher = Launcher(str(policy), m, daemon.endpoint, deadline_ms=5_000, obstacles_per_worker=4)
    try:
        assert launcher.groups == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9]] and len(launcher.workers) == 3
        ours = [launcher.episode(s, timeout=120.0) for s in seeds]
    finally:
        launcher.close()
    reference = centralized(PolicyFile.load(policy), m, seeds, daemon.endpoint)
    for a, b in zip(ours, reference, strict=True):
        assert a["defaulted_by_obstacle"] == [0] * m and a["late"] == 0, a
        for key in METRICS:
            assert a[key] == b[key], (key, a, b)
    seen = reports(launcher, m)
    assert [seen[j]["host_obstacles"] for j in range(m)] == [4] * 8 + [2] * 2, seen
    assert seen[0]["batch_p50"] == 4 and seen[9]["batch_p50"] == 2, seen
    assert all(seen[j]["actions"] >= ours[0]["steps"] for j in range(m)), seen


def test_two_layer_hosts_act_as_the_centralized_forward_pass(daemon, tmp_path):
    """K = 2, ten obstacles in two hosts of five: every decision equals PolicyFile.act within
    1e-5 with no neighbour's message missing; messages between obstacles of one host are handed
    over in the process, the others cross the wire, and both kinds occur."""
    m = 10
    path = random_policy_file(tmp_path / "p.npz", online_spec(daemon.endpoint, m), seed=2, layers=2)
    policy = PolicyFile.load(path)
    launcher = Launcher(str(path), m, daemon.endpoint, deadline_ms=5_000, config="max_steps = 60\n", obstacles_per_worker=5)
    monitor = Monitor(daemon.endpoint, launcher.world)
    try:
        row = launcher.episode(1_000_000, timeout=120.0)
    finally:
        monitor.close()
        launcher.close()
    assert row["defaulted"] == 0, row
    worst, steps, _ = compare(policy, monitor, m)
    assert steps >= 60 // policy.action_repeat - 1, steps
    assert worst <= 1e-5, worst
    seen = reports(launcher, m)
    assert sum(r["expected_messages"] for r in seen.values()) > 0
    assert sum(r["missing_messages"] for r in seen.values()) == 0, seen
    local = sum(r["messages_local"] for r in seen.values())
    wire = sum(r["messages_received"] - r["messages_local"] for r in seen.values())
    assert local > 0 and wire > 0, (local, wire)


def test_a_host_and_single_workers_serve_one_world_together(daemon, tmp_path):
    """K = 2 across the two kinds: an ``--external-workers`` launcher with
    ``--obstacles-per-worker 5`` prints two host command lines (``--obstacles 0-4`` and
    ``--obstacles 5-9``); the first runs as printed, the second's obstacles as five single
    workers. The episodes run with nothing defaulted and no message missing: a host looks on
    the wire like its obstacles' workers."""
    m = 10
    policy = random_policy_file(tmp_path / "p.npz", online_spec(daemon.endpoint, m), seed=4, layers=2)
    argv = rollout_argv(policy, m, "--episodes", "2", "--max-steps", "40", "--obstacles-per-worker", "5", "--deadline-ms", "5000")
    argv += ["--endpoint", daemon.endpoint, "--world", "mix-1", "--external-workers", "--start-timeout-s", "60", "--out", str(tmp_path / "o")]
    launcher = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    workers: list[subprocess.Popen] = []
    try:
        commands = printed_worker_commands(launcher, 2, timeout=60)
        assert [c[c.index("--obstacles") + 1] for c in commands] == ["0-4", "5-9"], commands
        singles = [
            [*commands[1][: commands[1].index("--obstacles")], "--obstacle", str(j), *commands[1][commands[1].index("--obstacles") + 2 :]] for j in range(5, 10)
        ]
        workers = [subprocess.Popen([PY, *c[1:]], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for c in [commands[0], *singles]]
        out, _ = launcher.communicate(timeout=180)
        assert launcher.returncode == 0, out
    finally:
        for p in [launcher, *workers]:
            if p.poll() is None:
                p.terminate()
        outputs = [p.communicate(timeout=20) for p in workers]
    rows = json.loads((tmp_path / "o" / "results.json").read_text())["episodes"][str(m)]["learned"]
    assert len(rows) == 2 and all(r["defaulted"] == 0 for r in rows), rows
    lines = [json.loads(x) for o, _ in outputs for x in o.strip().splitlines()]
    assert sorted(r["worker"] for r in lines) == list(range(m)), [e[-500:] for _, e in outputs]
    assert [r["host_obstacles"] for r in sorted(lines, key=lambda r: r["worker"])] == [5] * 5 + [1] * 5
    assert sum(r["expected_messages"] for r in lines) > 0 and sum(r["missing_messages"] for r in lines) == 0, lines
    # Messages crossed between the host and the single workers, both ways.
    assert sum(r["messages_received"] - r["messages_local"] for r in lines if r["worker"] < 5) > 0, lines
    assert sum(r["messages_received"] for r in lines if r["worker"] >= 5) > 0, lines


def test_a_killed_host_defaults_its_obstacles_only_and_rejoins(daemon, tmp_path):
    """Six obstacles in two hosts of three, lockstep with a 100 ms deadline: the host of obstacles
    3–5 SIGKILLed mid-episode; the daemon defaults obstacles 3, 4 and 5 and no others; the
    restarted host rejoins, and the next episode has nothing defaulted."""
    m = 6
    policy = random_policy_file(tmp_path / "p.npz", online_spec(daemon.endpoint, m))
    launcher = Launcher(str(policy), m, daemon.endpoint, deadline_ms=100, config="max_steps = 200\n", obstacles_per_worker=3)
    try:
        result = {}
        # The client is open before the episode starts: an episode is ~100 steps of ~5 ms, and a
        # client opened meanwhile once saw step 93 first, with too little of the episode left.
        # The step is read before the kill, so the kill comes at killed_at or later.
        with Client(daemon.endpoint) as c:
            t = threading.Thread(target=lambda: result.update(row=launcher.episode(5, timeout=120.0)))
            t.start()
            wait_for(lambda: c.state(launcher.world).step >= 20, 60.0, "step 20", every=0.005)
            killed_at = c.state(launcher.world).step
            launcher.workers[launcher.host_of(4)].kill()
            launcher.restart_worker(4)
        t.join(150)
        assert not t.is_alive(), "the episode ended"
        row = result["row"]
        missed = row["defaulted_by_obstacle"]
        assert missed[:3] == [0, 0, 0], row
        assert all(missed[j] > 0 for j in (3, 4, 5)), row
        assert max(missed[3:]) < row["steps"] - killed_at, f"the restarted host rejoined: {row}"
        # The restarted host may come back after the episode ended: the next one starts when
        # every worker's token is there again (it once began before, with steps defaulted).
        wait_for(lambda: launcher.present() == m, 60.0, "the restarted host's workers")
        again = launcher.episode(6, timeout=120.0)
        assert again["defaulted"] == 0, again
    finally:
        launcher.close()


def test_hosts_with_obstacles_auto_claim_distinct_obstacles(daemon, tmp_path):
    """Two ``--obstacles auto:2`` hosts started together claim the four obstacles of a world
    between them, two each, and its episode runs with nothing defaulted."""
    m = 4
    policy = random_policy_file(tmp_path / "p.npz", online_spec(daemon.endpoint, m), seed=5)
    argv = rollout_argv(policy, m, "--episodes", "1", "--max-steps", "30")
    argv += ["--endpoint", daemon.endpoint, "--world", "auto-h", "--external-workers", "--start-timeout-s", "90", "--out", str(tmp_path / "o")]
    host = [PY, "-m", "envopt.worker", "--policy", str(policy), "--world", "auto-h", "--obstacles", "auto:2", "--endpoint", daemon.endpoint]
    hosts = [subprocess.Popen(host, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    launcher = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _, err = launcher.communicate(timeout=180)
        assert launcher.returncode == 0, err[-2000:]
    finally:
        for p in [launcher, *hosts]:
            if p.poll() is None:
                p.terminate()
        outputs = [p.communicate(timeout=20) for p in hosts]
    claimed = [sorted(json.loads(x)["worker"] for x in o.strip().splitlines()) for o, _ in outputs]
    assert all(len(c) == 2 for c in claimed) and sorted(claimed[0] + claimed[1]) == [0, 1, 2, 3], (claimed, [e[-500:] for _, e in outputs])
    rows = json.loads((tmp_path / "o" / "results.json").read_text())["episodes"][str(m)]["learned"]
    assert all(r["defaulted"] == 0 for r in rows), rows


def test_bad_obstacle_lists_are_refused_by_name(tmp_path):
    """``--obstacles`` that is not a list of indices and ranges: exit 2 and one line naming it."""
    policy = tmp_path / "none.npz"
    for bad, said in (
        ("5-2", "runs backwards"),
        ("x", "'x' is not an index"),
        ("auto:0", "auto:N"),
        ("1,-3", "'-3' is not an index"),
        ("0-999999999", "more than"),
    ):
        out = subprocess.run(
            [PY, "-m", "envopt.worker", "--policy", str(policy), "--world", "w", "--obstacles", bad], check=False, capture_output=True, text=True, timeout=60
        )
        assert out.returncode == 2 and said in out.stderr and "Traceback" not in out.stderr, (bad, out.stderr)
    both = subprocess.run(
        [PY, "-m", "envopt.worker", "--policy", str(policy), "--world", "w", "--obstacle", "1", "--obstacles", "2"],
        check=False,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert both.returncode == 2 and "not allowed with" in both.stderr, both.stderr


def test_message_publishers_the_obstacles_moved_away_from_are_undeclared(daemon, tmp_path):
    """A host keeps a declared publisher per (sender, listener, round) while it is used, and
    undeclares it once no decision used it for ``PRUNE_AFTER`` batches."""
    import zenoh
    from envopt.client import open_session, zenoh_config
    from envopt.decentralized.worker import PRUNE_AFTER
    from envopt.worker import Worker

    path = random_policy_file(tmp_path / "p.npz", online_spec(daemon.endpoint, 4), layers=2)
    worker = Worker(PolicyFile.load(path), "w", [0, 1], daemon.endpoint)
    session = open_session(zenoh_config(daemon.endpoint, None))
    try:
        worker._session = session
        kept = worker._publisher(0, 2, 1)
        worker._publisher(1, 3, 1)
        assert isinstance(kept, zenoh.Publisher) and len(worker._messages) == 2
        for _ in range(PRUNE_AFTER - 1):
            worker._decisions += 1
            worker._publisher(0, 2, 1)
        assert worker._prune() == 0, "not unused for long enough yet"
        worker._decisions += 1
        assert worker._prune() == 1 and list(worker._messages) == [(0, 2, 1)], worker._messages
        assert worker._publisher(0, 2, 1) is kept
    finally:
        worker._messages, worker._session = {}, None
        session.close()


def test_a_host_of_500_obstacles_exits_with_every_report_read(daemon, tmp_path):
    """A scaled world (``scale = 50``, 500 obstacles) served by one host: its 500 closing rows,
    one queue item each, are more than the queue's pipe holds, so the host exits only once the
    launcher has read them (it blocked on a full pipe and was SIGKILLed before the launcher
    drained the queue while its workers exit). Every row arrives, and the host exits by itself
    (0), not by the launcher's SIGKILL."""
    m = 500
    policy = random_policy_file(tmp_path / "p.npz", online_spec(daemon.endpoint, 10), seed=3)
    launcher = Launcher(str(policy), m, daemon.endpoint, deadline_ms=5_000, config="max_steps = 6\n", obstacles_per_worker=m, scale=50)
    hosts = list(launcher.workers)
    try:
        assert len(hosts) == 1
        row = launcher.episode(1_000_000, timeout=120.0)
    finally:
        launcher.close()
    assert row["defaulted"] == 0, row
    assert [p.exitcode for p in hosts] == [0], "the host exited by itself"
    seen = reports(launcher, m)
    assert sorted(seen) == list(range(m))
    assert sum(len(pickle.dumps(r)) for r in seen.values()) > 2 * 65_536, "the rows are more than a pipe buffer"


def test_hosts_in_the_tile_frame_equal_the_centralized_run_in_it(daemon, tmp_path):
    """A scaled world (``scale = 2``: 20 obstacles, x up to 20 m) with the workers' own position
    read within its 10 m tile (``tile_width``, as ``envopt.rollout --tile-width``): the episodes
    equal the centralized run in the same frame, and differ from the absolute frame's."""
    m, seeds = 20, [1_000_000]
    policy = random_policy_file(tmp_path / "p.npz", online_spec(daemon.endpoint, 10), seed=5)
    launcher = Launcher(str(policy), m, daemon.endpoint, deadline_ms=5_000, obstacles_per_worker=10, scale=2, worker_options={"tile_width": 10.0})
    try:
        assert "--tile-width 10.0" in launcher.worker_command(0)
        ours = [launcher.episode(s, timeout=120.0) for s in seeds]
    finally:
        launcher.close()
    tiled = centralized(PolicyFile.load(policy), m, seeds, daemon.endpoint, scale=2, tile_width=10.0)
    absolute = centralized(PolicyFile.load(policy), m, seeds, daemon.endpoint, scale=2)
    for a, b in zip(ours, tiled, strict=True):
        assert a["defaulted"] == 0, a
        for key in METRICS:
            assert a[key] == b[key], (key, a, b)
    assert [a["obstacle_travel"] for a in ours] != [b["obstacle_travel"] for b in absolute], "the frame changed the actions"


def test_a_host_answers_each_obstacles_newest_well_formed_observation(daemon, tmp_path):
    """The host's inbox keeps every sample of an obstacle since it last looked (as bytes: the
    callbacks only store them). Decoded in the host's thread, the newest well-formed one is
    answered, and malformed ones (garbage, another obstacle's, a wrong width) are refused and
    counted, without hiding a well-formed one that came before or after them."""
    import io

    import numpy as np
    from envopt import protocol as P
    from envopt.worker import Worker

    path = random_policy_file(tmp_path / "p.npz", online_spec(daemon.endpoint, 4))
    policy = PolicyFile.load(path)
    log = io.StringIO()
    worker = Worker(policy, "w", [0, 1, 2], daemon.endpoint, log=log)

    def obs(j: int, step: int, width: int = policy.width, said: int | None = None) -> bytes:
        arrays = {"observation": np.full(width, step, np.float32), "neighbours": np.zeros(2, np.uint32), "listeners": np.zeros(0, np.uint32)}
        return P.encode(P.Frame("w", 1, step, {"kind": "observation", "obstacle": j if said is None else said}, arrays))

    got = worker._newest({0: [obs(0, 3), b"garbage"], 1: [b"EO", obs(1, 4), obs(1, 5)], 2: [obs(2, 6), obs(2, 7, said=1), obs(2, 8, width=3)]})
    assert {j: f.step for j, f in got.items()} == {0: 3, 1: 5, 2: 6}
    assert [worker.counts[j]["refused"] for j in (0, 1, 2)] == [1, 1, 2]
    assert [worker.counts[j]["observations"] for j in (0, 1, 2)] == [1, 2, 1]
    assert log.getvalue().count("refused a message") == 4
    assert worker._newest({0: [b"garbage"]}) == {}
