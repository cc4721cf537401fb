"""Fixtures: a real daemon (the built `envopt` binary) on a free loopback port per test."""

import os
import pathlib
import signal
import time

import pytest

from envopt.daemon import SpawnedDaemon, free_endpoint  # noqa: F401 (free_endpoint: used by tests)

ROOT = pathlib.Path(__file__).resolve().parents[3]
BINARY = pathlib.Path(os.environ.get("ENVOPT_BIN", ROOT / "target" / "release" / "envopt"))


def stop_process(proc, timeout: float = 5.0) -> None:
    """SIGSTOPs ``proc`` and returns once every one of its threads is stopped. ``kill`` only
    queues the signal: a thread already running on the other core can still answer a request for
    a moment (seen: 2 of 15 runs of a stopped-daemon test got their reply)."""
    proc.send_signal(signal.SIGSTOP)
    tasks = pathlib.Path(f"/proc/{proc.pid}/task")
    deadline = time.monotonic() + timeout
    while True:
        states = []
        for stat in tasks.glob("*/stat"):
            try:
                states.append(stat.read_text().rsplit(")", 1)[1].split()[0])
            except (FileNotFoundError, IndexError):
                continue  # a thread that ended meanwhile
        if states and all(state in ("T", "t") for state in states):
            return
        if time.monotonic() > deadline:
            raise TimeoutError(f"pid {proc.pid} not stopped within {timeout} s (thread states {states})")
        time.sleep(0.001)


def start_daemon(*extra):
    if not BINARY.exists():
        pytest.fail(f"{BINARY} is missing: build it first (make build)")
    return SpawnedDaemon(*extra, binary=BINARY)


@pytest.fixture
def daemon():
    d = start_daemon()
    yield d
    assert d.stop() == 0


@pytest.fixture
def client(daemon):
    from envopt import Client

    c = Client(daemon.endpoint, timeout=5.0, connect_timeout=10.0)
    yield c
    t = time.monotonic()
    c.close()
    assert time.monotonic() - t < 2.0, "close() took too long"
