"""Leases and quotas against a real daemon: a learner killed with SIGKILL loses its worlds a
grace period later unless its owner comes back; going over a quota is a typed error that
leaves the daemon and the other namespaces alone; and the daemon's memory stays bounded while
a client creates and closes worlds for a minute."""

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from envopt import Client, LimitExceeded

from conftest import Daemon, wait_for

HOLDER = Path(__file__).with_name("holder.py")
GRACE_S = 2.0


def holder(endpoint: str, owner: str, n: int, prefix: str, *extra: str, env: dict | None = None) -> subprocess.Popen:
    stdin = subprocess.PIPE if extra else None
    p = subprocess.Popen([sys.executable, str(HOLDER), endpoint, owner, str(n), prefix, *extra], stdin=stdin, stdout=subprocess.PIPE, text=True, env=env)
    assert p.stdout.readline().strip() == "ready"
    return p


def test_a_paused_learner_finds_its_worlds_closed_by_a_typed_lease_expired(leased):
    """SIGSTOP for longer than the learner's zenoh link lease (1 s here) plus the grace (2 s):
    its worlds are closed meanwhile, and after SIGCONT its step gets LeaseExpired, naming the
    owner and --lease-grace-ms; a pause within the link lease loses nothing."""
    import os
    import signal

    env = {**os.environ, "ENVOPT_ZENOH_LEASE_MS": "1000"}
    p = holder(leased.endpoint, "paused", 2, "p", "--commands", env=env)
    watcher = Client(leased.endpoint, owner=False)

    def step() -> str:
        p.stdin.write("step\n")
        p.stdin.flush()
        return p.stdout.readline().strip()

    try:
        assert step() == "ok"
        p.send_signal(signal.SIGSTOP)
        time.sleep(0.5)
        p.send_signal(signal.SIGCONT)
        assert step() == "ok", "a pause within the link lease loses nothing"
        p.send_signal(signal.SIGSTOP)
        wait_for(lambda: watcher.worlds() == [], 1.0 + GRACE_S + 5.0, "the paused learner's worlds closed")
        p.send_signal(signal.SIGCONT)
        said = step()
        assert said.startswith("LeaseExpired: "), said
        assert "'paused'" in said or '"paused"' in said, said
        assert "lease grace of 2000 ms" in said and "--lease-grace-ms" in said, said
    finally:
        watcher.close()
        p.kill()
        p.wait(10)


@pytest.fixture
def leased(endpoint, tmp_path):
    d = Daemon(endpoint, "--lease-grace-ms", str(int(GRACE_S * 1000)), log=tmp_path / "daemon.log")
    yield d
    d.stop()


def test_a_killed_learners_worlds_are_closed_after_the_grace_period(leased):
    watcher = Client(leased.endpoint, owner=False)
    try:
        p = holder(leased.endpoint, "-", 16, "k")
        assert len(watcher.worlds()) == 16
        p.kill()
        p.wait(10)
        killed = time.monotonic()
        time.sleep(GRACE_S / 2)
        assert len(watcher.worlds()) == 16, "not before the grace period"
        wait_for(lambda: watcher.worlds() == [], GRACE_S + 5.0, "the killed learner's worlds closed")
        assert time.monotonic() - killed >= GRACE_S
    finally:
        watcher.close()


def test_an_owner_that_comes_back_within_the_grace_period_keeps_its_worlds(leased):
    p = holder(leased.endpoint, "trainer-a", 3, "a")
    p.kill()
    p.wait(10)
    back = Client(leased.endpoint, owner="trainer-a")  # the restarted learner, same owner
    try:
        time.sleep(GRACE_S * 2)
        assert back.worlds() == ["a0", "a1", "a2"]
        obs, episode = back.reset("a1", 0)
        back.step("a1", episode, 0, np.zeros((obs.shape[0], 2), np.float32))
        # Worlds without a lease (owner=False) outlive their creator.
        with Client(leased.endpoint, owner=False) as c:
            c.create("free", "online_continuous")
    finally:
        back.close()
    with Client(leased.endpoint, owner=False) as watcher:
        wait_for(lambda: watcher.worlds() == ["free"], GRACE_S + 5.0, "trainer-a's worlds closed once it left for good")


def test_a_quota_is_a_typed_error_and_other_namespaces_are_unaffected(endpoint, tmp_path):
    d = Daemon(endpoint, "--namespace", "a", "--namespace", "b", "--max-owner-worlds", "2", "--max-worlds", "3", log=tmp_path / "d.log")
    try:
        with Client(endpoint, "a", owner="alice") as alice, Client(endpoint, "a", owner="bob") as bob, Client(endpoint, "b", owner=False) as other:
            alice.create("w1", "online_continuous")
            alice.create("w2", "online_continuous")
            with pytest.raises(LimitExceeded, match="--max-owner-worlds = 2"):
                alice.create("w3", "online_continuous")
            bob.create("w3", "online_continuous")
            with pytest.raises(LimitExceeded, match="--max-worlds = 3"):
                bob.create("w4", "online_continuous")
            # Namespace b is not touched by a's being full (worlds without an owner have no owner quota).
            for k in range(3):
                other.create(f"w{k}", "online_continuous")
            assert alice.worlds() == ["w1", "w2", "w3"] and other.worlds() == ["w0", "w1", "w2"]
            alice.close_world("w1")
            alice.create("w4", "online_continuous")
        assert d.proc.poll() is None, "the daemon is up"
    finally:
        d.stop()


def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


def test_memory_stays_bounded_while_worlds_are_created_and_closed_for_a_minute(endpoint, tmp_path):
    """New names every time (so closed names are pruned at --max-worlds), a reset and a step
    in each, and a new client (a new owner token) every 50 worlds."""
    d = Daemon(endpoint, "--max-worlds", "64", log=tmp_path / "d.log")
    samples: list[tuple[float, int]] = []
    try:
        start = time.monotonic()
        n, client = 0, None
        while time.monotonic() - start < 60.0:
            if n % 50 == 0:
                if client is not None:
                    client.close()
                client = Client(endpoint)
            w = f"m{n}"
            client.create(w, "online_continuous")
            obs, episode = client.reset(w, n)
            client.step(w, episode, 0, np.zeros((obs.shape[0], 2), np.float32))
            client.close_world(w)
            n += 1
            if n % 25 == 0:
                samples.append((time.monotonic() - start, rss_kib(d.proc.pid)))
        client.close()
    finally:
        d.stop()
    warm = [kib for t, kib in samples if 10.0 <= t <= 20.0]
    late = [kib for t, kib in samples if t >= 50.0]
    assert warm and late, samples
    growth = max(late) - max(warm)
    print(f"memory: {n} worlds in 60 s; RSS {max(warm)} KiB at 10-20 s, {max(late)} KiB at 50-60 s, growth {growth} KiB")
    assert growth < 4096, f"RSS grew by {growth} KiB between 10-20 s and 50-60 s over {n} worlds: {samples}"
