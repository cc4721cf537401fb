"""Fixtures: a real daemon (the built `envopt` binary) on a free loopback port per test."""

import os
import pathlib
import time

import pytest

from envopt.daemon import SpawnedDaemon, free_endpoint  # noqa: F401 (free_endpoint: used by tests)

ROOT = pathlib.Path(__file__).resolve().parents[3]
BINARY = pathlib.Path(os.environ.get("ENVOPT_BIN", ROOT / "target" / "release" / "envopt"))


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
