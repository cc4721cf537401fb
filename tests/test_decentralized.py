"""Decentralized rollouts with real processes: one worker process per obstacle, the launcher,
the daemon binary; equality with the centralized run, worker life cycle, faults, record/replay."""

import json
import os
import signal
import subprocess
import threading
import time

import numpy as np
from envopt import Client
from envopt.policy import PolicyFile
from envopt.rollout import Launcher, centralized
from envopt.worker import worker_token

from conftest import BIN, PY, Daemon, online_spec, printed_worker_commands, random_checkpoint, random_policy_file, rollout_argv, wait_for

SHORT = "max_steps = 80\n"  # short episodes keep faulty runs (deadline waits) short


def test_lockstep_rollout_equals_the_centralized_run(daemon, tmp_path):
    """Ten worker processes in lockstep give the same episodes as the same policy run in one
    process: identical metrics and step counts, no decision defaulted."""
    spec = online_spec(daemon.endpoint, 10)
    policy = random_policy_file(tmp_path / "p.npz", spec, seed=1)
    seeds = [1_000_000, 1_000_001]
    launcher = Launcher(str(policy), 10, daemon.endpoint, deadline_ms=5_000)
    try:
        ours = [launcher.episode(s, timeout=120.0) for s in seeds]
    finally:
        launcher.close()
    reference = centralized(PolicyFile.load(policy), 10, seeds, daemon.endpoint)
    for a, b in zip(ours, reference, strict=True):
        assert a["defaulted"] == 0 and a["late"] == 0, a
        assert a["defaulted_by_obstacle"] == [0] * 10, a
        for key in (
            "spl",
            "pct_speed",
            "success_rate",
            "collisions",
            "obstacle_travel",
            "steps",
            "seed",
        ):
            assert a[key] == b[key], (key, a, b)
    assert ours[0]["steps"] > 3 * PolicyFile.load(policy).action_repeat, "long enough for several held decisions"


def test_lockstep_rollout_of_an_export_equals_envopt_evaluate(daemon, tmp_path):
    """The proof that the decentralized path is the trained policy: a torch checkpoint evaluated
    by ``envopt.evaluate`` and its export run by ten worker processes in lockstep give identical
    episodes on the same trial seeds."""
    from envopt.evaluate import LearnedPolicy

    spec = online_spec(daemon.endpoint, 10)
    checkpoint = random_checkpoint(tmp_path / "c.pt", spec, seed=3)
    PolicyFile.from_checkpoint(checkpoint).save(tmp_path / "p.npz")
    seeds = [1_000_000, 1_000_001]
    launcher = Launcher(str(tmp_path / "p.npz"), 10, daemon.endpoint, deadline_ms=5_000)
    try:
        ours = [launcher.episode(s, timeout=120.0) for s in seeds]
    finally:
        launcher.close()
    evaluated, _ = LearnedPolicy(checkpoint).rollout(10, seeds, daemon.endpoint)
    assert len(evaluated) == 2
    for a, b in zip(ours, evaluated, strict=True):
        assert a["defaulted"] == 0, a
        for key in ("spl", "pct_speed", "success_rate", "collisions", "obstacle_travel", "seed"):
            assert a[key] == b[key], (key, a, b)
    assert ours[0]["obstacle_travel"] > 1.0, "the policy must move the obstacles"


def test_rollout_command_writes_the_evaluate_table(tmp_path):
    """``python -m envopt.rollout --spawn-daemon`` prints the evaluate table and writes its
    results.json (trial seeds from envopt.evaluate's default)."""
    from envopt.daemon import SpawnedDaemon

    d = SpawnedDaemon("--no-state", binary=BIN)
    try:
        policy = random_policy_file(tmp_path / "p.npz", online_spec(d.endpoint, 6))
    finally:
        d.stop()
    env = {**os.environ, "ENVOPT_BIN": str(BIN)}
    out = subprocess.run(
        rollout_argv(policy, 6, "--episodes", "2", "--spawn-daemon", "--out", str(tmp_path / "o")),
        check=False,
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert out.returncode == 0, out.stderr
    assert "| obstacles | method | SPL | PCTSpeed |" in out.stdout and "| 6 | learned |" in out.stdout, out.stdout
    r = json.loads((tmp_path / "o" / "results.json").read_text())
    assert r["mode"] == "lockstep" and r["seed"] == 1_000_000 and r["trials"] == 2
    rows = r["episodes"]["6"]["learned"]
    assert [e["seed"] for e in rows] == [1_000_000, 1_000_001]
    assert set(r["results"]["6"]["learned"]) >= {
        "trials",
        "spl",
        "pct_speed",
        "success_rate",
    }


def _worker(policy, world, obstacle, endpoint, *extra_env):
    env = dict(os.environ)
    return subprocess.Popen(
        [
            PY,
            "-m",
            "envopt.worker",
            "--policy",
            str(policy),
            "--world",
            world,
            "--obstacle",
            str(obstacle),
            "--endpoint",
            endpoint,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _present(endpoint, world, obstacle):
    with Client(endpoint) as c:
        replies = c.session.liveliness().get(worker_token("default", world, obstacle), timeout=1.0)
        return any(r.ok is not None for r in replies)


def create_one_obstacle_world(client, world):
    """A lockstep world of one obstacle with short episodes and a generous deadline."""
    client.create(world, "online_continuous", "[online]\nobstacles = 1\n" + SHORT, mode="lockstep", deadline_ms=5_000)


def test_worker_declares_its_token_and_ends_on_sigterm_within_a_second(daemon, tmp_path):
    policy = random_policy_file(tmp_path / "p.npz", online_spec(daemon.endpoint, 4))
    w = _worker(policy, "w", 2, daemon.endpoint)
    try:
        wait_for(
            lambda: _present(daemon.endpoint, "w", 2),
            60.0,
            "the worker's liveliness token",
        )
        t = time.monotonic()
        w.send_signal(signal.SIGTERM)
        status = w.wait(10)
        took = time.monotonic() - t
    finally:
        if w.poll() is None:
            w.kill()
    out, err = w.communicate(timeout=10)
    assert status == 0, err
    assert took < 1.0, f"exit took {took:.2f} s"
    report = json.loads(out.strip().splitlines()[-1])
    assert report["worker"] == 2 and report["world"] == "w"


def test_worker_runs_without_torch(daemon, tmp_path):
    """The worker imports numpy and zenoh only: with torch made unimportable it still answers a
    lockstep world's every step."""
    policy = random_policy_file(tmp_path / "p.npz", online_spec(daemon.endpoint, 1))
    code = "import sys; sys.modules['torch'] = None; from envopt.worker import main; sys.exit(main(sys.argv[1:]))"
    w = subprocess.Popen(
        [
            PY,
            "-c",
            code,
            "--policy",
            str(policy),
            "--world",
            "nt",
            "--obstacle",
            "0",
            "--endpoint",
            daemon.endpoint,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        with Client(daemon.endpoint) as c:
            create_one_obstacle_world(c, "nt")
            wait_for(lambda: _present(daemon.endpoint, "nt", 0), 60.0, "the worker's token")
            rows = _episode_via_summary(c, "nt", seed=3)
            assert rows["defaulted"] == [0], rows
    finally:
        w.terminate()
        _, err = w.communicate(timeout=10)
    assert w.returncode == 0, err
    assert "torch" not in err


def _episode_via_summary(client, world, seed, timeout=120.0):
    """Resets ``world`` and waits for its episode summary."""
    got = []
    sub = client.session.declare_subscriber(f"envopt/default/{world}/episode", lambda s: got.append(s.payload.to_bytes()))
    try:
        _, episode = client.reset(world, seed)
        from envopt import protocol as P

        def summary():
            for b in got:
                f = P.decode(b)
                if f.episode == episode:
                    return f.body["summary"]
            return None

        return wait_for(summary, timeout, f"the summary of episode {episode}")
    finally:
        sub.undeclare()


def test_worker_rides_through_a_daemon_restart(endpoint, tmp_path):
    """The daemon is SIGKILLed and started again on the same endpoint: the worker, never
    restarted, answers the re-created world's next episode."""
    first = Daemon(endpoint, log=tmp_path / "d1.log")
    policy = random_policy_file(tmp_path / "p.npz", online_spec(endpoint, 1))
    w = _worker(policy, "rr", 0, endpoint)
    second = None
    try:
        with Client(endpoint) as c:
            create_one_obstacle_world(c, "rr")
            wait_for(lambda: _present(endpoint, "rr", 0), 60.0, "the worker's token")
            assert _episode_via_summary(c, "rr", seed=1)["defaulted"] == [0]
        first.kill()
        time.sleep(1.0)
        assert w.poll() is None, "the worker outlives the daemon"
        second = Daemon(endpoint, log=tmp_path / "d2.log")
        with Client(endpoint) as c:
            create_one_obstacle_world(c, "rr")
            wait_for(
                lambda: _present(endpoint, "rr", 0),
                30.0,
                "the worker back on the new daemon",
            )
            assert _episode_via_summary(c, "rr", seed=2)["defaulted"] == [0]
    finally:
        w.terminate()
        _, err = w.communicate(timeout=10)
        for d in (first, second):
            if d is not None:
                d.stop()
    assert w.returncode == 0, err
    assert "went away" in err, err


def test_killed_worker_is_defaulted_and_the_recorded_episode_replays(endpoint, tmp_path):
    """A worker SIGKILLed mid-episode: the daemon steps on at the deadline with the default action
    and the summary says which obstacle it defaulted for how many steps; a restarted worker
    rejoins; the recorded episode replays bit for bit, and a changed action is caught at its step."""
    record = tmp_path / "rec"
    d = Daemon(endpoint, "--record", str(record), log=tmp_path / "d.log")
    try:
        policy = random_policy_file(tmp_path / "p.npz", online_spec(endpoint, 4))
        launcher = Launcher(str(policy), 4, endpoint, deadline_ms=100, config="max_steps = 200\n")
        try:
            result = {}
            t = threading.Thread(target=lambda: result.update(row=launcher.episode(5, timeout=120.0)))
            t.start()
            with Client(endpoint) as c:
                wait_for(lambda: c.state(launcher.world).step >= 20, 60.0, "step 20")
                launcher.workers[1].kill()
                killed_at = c.state(launcher.world).step
                launcher.restart_worker(1)
            t.join(150)
            assert not t.is_alive(), "the episode ended"
            row = result["row"]
            missed = row["defaulted_by_obstacle"]
            assert missed[1] > 0, row
            assert missed[0] == missed[2] == missed[3] == 0, row
            assert missed[1] < row["steps"] - killed_at, f"the restarted worker rejoined: {row}"
            again = launcher.episode(6, timeout=120.0)
            assert again["defaulted"] == 0, again
        finally:
            launcher.close()
    finally:
        d.stop()
    files = sorted(record.glob("*.eorec"))
    assert len(files) >= 2, files
    faulty = next(f for f in files if f.name.endswith(".000001.eorec"))
    ok = subprocess.run(
        [str(BIN), "replay", str(faulty), "--trajectory", str(tmp_path / "t.jsonl")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert ok.returncode == 0, ok.stderr
    replayed = json.loads(ok.stdout)
    assert replayed["seed"] == 5 and replayed["steps"] == row["steps"] and replayed["spl"] == row["spl"], (replayed, row)
    lines = (tmp_path / "t.jsonl").read_text().splitlines()
    assert json.loads(lines[0])["type"] == "episode" and len(lines) == 2 + row["steps"]
    # Change one recorded action: the replay fails at that step.
    from envopt import protocol as P

    chunks = P.read_recording(faulty)
    f = chunks[0]
    assert f.step == 0 and f.arrays["actions"].shape[0] > 7, (f.step, f.arrays["actions"].shape)
    actions = f.arrays["actions"].copy()
    actions[7, 0, 0] = np.float32(-actions[7, 0, 0] if actions[7, 0, 0] else 0.05)
    f.arrays["actions"] = actions
    tampered = tmp_path / "tampered.eorec"
    P.write_recording(tampered, [f, *chunks[1:]])
    bad = subprocess.run([str(BIN), "replay", str(tampered)], check=False, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 1, (bad.stdout, bad.stderr)
    assert "step 7" in bad.stderr, bad.stderr


def test_a_killed_daemon_is_reported_within_five_seconds_and_the_rollout_goes_on(endpoint, tmp_path):
    """The daemon SIGKILLed mid-episode: the launcher raises DaemonUnavailable within 5 s; once a
    daemon is back on the endpoint it re-creates the world, the workers follow by themselves, and
    the next episode runs with nothing defaulted."""
    from envopt import DaemonUnavailable

    first = Daemon(endpoint, log=tmp_path / "d1.log")
    second = None
    try:
        policy = random_policy_file(tmp_path / "p.npz", online_spec(endpoint, 3))
        launcher = Launcher(str(policy), 3, endpoint, deadline_ms=5_000, config="max_steps = 400\n")
        try:
            failure = {}

            def run():
                try:
                    launcher.episode(1, timeout=120.0)
                except Exception as e:  # noqa: BLE001 (the test inspects it)
                    failure["error"], failure["at"] = e, time.monotonic()

            t = threading.Thread(target=run)
            t.start()
            with Client(endpoint) as c:
                wait_for(lambda: c.state(launcher.world).step >= 5, 60.0, "step 5")
            killed = time.monotonic()
            first.kill()
            t.join(30)
            assert isinstance(failure.get("error"), DaemonUnavailable), failure
            assert failure["at"] - killed < 5.0, f"reported after {failure['at'] - killed:.1f} s"
            second = Daemon(endpoint, log=tmp_path / "d2.log")
            launcher.recover(timeout=60.0)
            row = launcher.episode(2, timeout=120.0)
            assert row["defaulted"] == 0 and row["seed"] == 2, row
            assert all(p.is_alive() for p in launcher.workers), "the workers were never restarted"
        finally:
            launcher.close()
    finally:
        for d in (first, second):
            if d is not None:
                d.stop()


def test_a_stopped_worker_does_not_hold_up_a_realtime_world(daemon, tmp_path):
    """Realtime, 20 ms period: one worker SIGSTOPped for 5 s. The world keeps its period, the
    other obstacles' actions keep arriving, and the stopped obstacle's missed ticks are counted
    in the episode summary."""
    policy = random_policy_file(tmp_path / "p.npz", online_spec(daemon.endpoint, 3))
    # Slow agents: the episode outlasts the 5 s stop (600 ticks of 20 ms).
    slow = "max_steps = 600\nagent_max_speed = 0.02\nagent_pref_speed = 0.02\n"
    launcher = Launcher(str(policy), 3, daemon.endpoint, mode="realtime", period_ms=20, config=slow)
    try:
        result = {}
        t = threading.Thread(target=lambda: result.update(row=launcher.episode(9, timeout=120.0)))
        t.start()
        with Client(daemon.endpoint) as c:
            wait_for(lambda: c.state(launcher.world).step >= 30, 60.0, "step 30")
            pid = launcher.workers[1].pid
            os.kill(pid, signal.SIGSTOP)
            before, t0 = c.state(launcher.world).step, time.monotonic()
            time.sleep(5.0)
            after, t1 = c.state(launcher.world).step, time.monotonic()
            os.kill(pid, signal.SIGCONT)
        t.join(150)
        assert not t.is_alive(), "the episode ended"
        period_ms = (t1 - t0) * 1000 / max(after - before, 1)
        assert after - before >= 0.5 * (t1 - t0) * 1000 / 20, f"{after - before} steps in {t1 - t0:.1f} s ({period_ms:.1f} ms per step)"
        missed = result["row"]["defaulted_by_obstacle"]
        assert missed[1] >= 0.9 * (after - before), result["row"]
        assert max(missed[0], missed[2]) < missed[1] / 2, result["row"]
    finally:
        launcher.close()


def test_the_launcher_drives_workers_started_elsewhere(daemon, tmp_path):
    """``--external-workers``: the launcher starts none, prints each worker's command line, and
    runs the episodes once the workers started from those lines (separate processes, as on other
    machines) are up; they answer in lockstep, nothing is defaulted."""
    policy = random_policy_file(tmp_path / "p.npz", online_spec(daemon.endpoint, 3), seed=5)
    argv = rollout_argv(policy, 3, "--episodes", "2", "--max-steps", "40")
    argv += ["--endpoint", daemon.endpoint, "--world", "ext-1", "--external-workers", "--start-timeout-s", "60", "--out", str(tmp_path / "o")]
    launcher = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    workers = []
    try:
        commands = printed_worker_commands(launcher, 3, timeout=60)
        assert [c[c.index("--obstacle") + 1] for c in commands] == ["0", "1", "2"] and all(c[c.index("--world") + 1] == "ext-1" for c in commands)
        workers = [subprocess.Popen([PY, *c[1:]], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True) for c in commands]
        out, _ = launcher.communicate(timeout=180)
        assert launcher.returncode == 0, out
    finally:
        for p in [launcher, *workers]:
            if p.poll() is None:
                p.terminate()
                p.wait(10)
    record = json.loads((tmp_path / "o" / "results.json").read_text())
    rows = record["episodes"]["3"]["learned"]
    assert [r["seed"] for r in rows] == [1_000_000, 1_000_001] and all(r["defaulted"] == 0 for r in rows), rows
    reports = [json.loads(p.stdout.read().strip().splitlines()[-1]) for p in workers]
    assert all(r["actions"] >= 40 and r["world"] == "ext-1" for r in reports), reports


def test_external_workers_that_never_come_are_a_timeout(daemon, tmp_path):
    policy = random_policy_file(tmp_path / "p.npz", online_spec(daemon.endpoint, 2))
    argv = rollout_argv(policy, 2, "--endpoint", daemon.endpoint, "--external-workers", "--start-timeout-s", "1")
    out = subprocess.run(argv, check=False, capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and "TimeoutError: 0 of 2 workers" in out.stderr, out.stderr
    bad = subprocess.run([*argv, "--world", "no/slash"], check=False, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "world 'no/slash'" in bad.stderr and "Traceback" not in bad.stderr, bad.stderr


def test_workers_with_obstacle_auto_claim_distinct_obstacles(daemon, tmp_path):
    """Three ``--obstacle auto`` workers started together (as compose's replicas are) claim
    obstacles 0, 1 and 2, one each, and the launcher's episodes run with nothing defaulted."""
    policy = random_policy_file(tmp_path / "p.npz", online_spec(daemon.endpoint, 3), seed=5)
    argv = rollout_argv(policy, 3, "--episodes", "1", "--max-steps", "30")
    argv += ["--endpoint", daemon.endpoint, "--world", "auto-1", "--external-workers", "--start-timeout-s", "60", "--out", str(tmp_path / "o")]
    worker = [PY, "-m", "envopt.worker", "--policy", str(policy), "--world", "auto-1", "--obstacle", "auto", "--endpoint", daemon.endpoint]
    # The workers first: they wait for the world, then race for its obstacles.
    workers = [subprocess.Popen(worker, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(3)]
    launcher = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = launcher.communicate(timeout=180)
        assert launcher.returncode == 0, err[-2000:]
    finally:
        for p in [launcher, *workers]:
            if p.poll() is None:
                p.terminate()
        outputs = [p.communicate(timeout=20) for p in workers]
    claimed = sorted(json.loads(o.strip().splitlines()[-1])["worker"] for o, _ in outputs)
    assert claimed == [0, 1, 2], [e[-500:] for _, e in outputs]
    rows = json.loads((tmp_path / "o" / "results.json").read_text())["episodes"]["3"]["learned"]
    assert all(r["defaulted"] == 0 for r in rows), rows


def test_an_auto_claim_yields_to_a_rival_with_a_lower_zid(daemon):
    """Two claimants of the same obstacle at once: the lower zid keeps it, the other takes the
    next free one (a rival claim of obstacle 0 under the zid "0" appears while ours waits)."""
    from envopt import Client
    from envopt.worker import claim_obstacle

    with Client(daemon.endpoint) as c:
        c.create("auto-2", "online_continuous", "[online]\nobstacles = 3\n")
        held = []

        def rival():
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                if any(r.ok is not None for r in c.session.liveliness().get("envopt/default/auto-2/claim/0/*", timeout=1.0)):
                    held.append(c.session.liveliness().declare_token("envopt/default/auto-2/claim/0/0"))
                    return
                time.sleep(0.005)

        t = threading.Thread(target=rival)
        t.start()
        obstacle, claim = claim_obstacle(daemon.endpoint, "default", "auto-2", timeout=30)
        t.join(30)
        claim.close()
        assert held, "the rival never saw our claim"
        assert obstacle == 1, f"claimed {obstacle} although a lower zid claimed 0 at the same time"
        c.close_world("auto-2")
