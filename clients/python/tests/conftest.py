"""Fixtures: a real daemon (the built `envopt` binary) on a free loopback port per test."""

import os
import pathlib
import signal
import socket
import subprocess
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[3]
BINARY = pathlib.Path(os.environ.get("ENVOPT_BIN", ROOT / "target" / "release" / "envopt"))


def free_endpoint():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


class Daemon:
    def __init__(self, endpoint, proc):
        self.endpoint = endpoint
        self.proc = proc

    def stop(self, timeout=5.0):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout)
        return self.proc.returncode


def start_daemon(*extra):
    if not BINARY.exists():
        pytest.fail(f"{BINARY} is missing: build it first (make build)")
    endpoint = free_endpoint()
    proc = subprocess.Popen([str(BINARY), "serve", "--listen", endpoint, *extra], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return Daemon(endpoint, proc)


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
