"""How the client fails: no daemon, a daemon killed or stopped mid-request, a malformed
endpoint, error codes. Each failure has its own exception type and arrives promptly."""

import signal
import threading
import time

import numpy as np
import pytest

from conftest import free_endpoint, start_daemon, stop_process
from envopt import Client, DaemonUnavailable, EnvOptError, LimitExceeded, Overloaded, ProtocolMismatch, Timeout, WorldState
from envopt import protocol as P
from envopt.errors import from_reply

ZERO = np.zeros((10, 2), np.float32)


def _no_rust_paths(message):
    assert ".rs:" not in message and ".cargo" not in message, message


@pytest.fixture
def episode():
    """A private daemon (this test may kill or stop it), a client and a running episode."""
    d = start_daemon()
    c = Client(d.endpoint, timeout=5.0, connect_timeout=10.0)
    try:
        c.create("k")
        _, ep = c.reset("k", seed=2)
        c.step("k", ep, 0, ZERO)
        yield d, c, ep
    finally:
        if d.proc.poll() is None:
            d.proc.send_signal(signal.SIGCONT)
        c.close()
        d.stop()


def test_no_daemon_gives_daemon_unavailable_within_the_timeout():
    t = time.monotonic()
    with pytest.raises(DaemonUnavailable) as e:
        Client(free_endpoint(), connect_timeout=1.0)
    assert time.monotonic() - t < 4.0
    _no_rust_paths(str(e.value))


def test_a_daemon_killed_before_a_request_is_unavailable_at_once(episode):
    d, c, ep = episode
    d.proc.kill()
    d.proc.wait(5)
    t = time.monotonic()
    with pytest.raises(DaemonUnavailable) as e:
        c.step("k", ep, 1, ZERO)
    assert time.monotonic() - t < 1.0, "the client waited for its timeout instead of seeing the daemon gone"
    assert "went away" in str(e.value)
    _no_rust_paths(str(e.value))


def test_a_daemon_killed_mid_request_is_unavailable_at_once(episode):
    d, c, ep = episode
    # Stopped, the daemon holds the request unanswered; killed 0.3 s later, its route goes away.
    stop_process(d.proc)
    killer = threading.Timer(0.3, d.proc.kill)
    killer.start()
    t = time.monotonic()
    try:
        with pytest.raises(DaemonUnavailable):
            c.step("k", ep, 1, ZERO)
        elapsed = time.monotonic() - t
    finally:
        killer.join(5)
        d.proc.wait(5)
    assert d.proc.returncode == -signal.SIGKILL, "the request ended before the daemon was killed"
    assert 0.25 < elapsed < 2.0, f"{elapsed:.2f} s (the request timeout is 5 s)"


def test_a_stopped_daemon_gives_timeout_after_the_timeout(episode):
    d, c, ep = episode
    stop_process(d.proc)
    t = time.monotonic()
    with pytest.raises(Timeout) as e:
        c.request(P.world_ctl("default", "k"), P.Frame("k", 0, 0, {"kind": "spec"}), timeout=1.0)
    elapsed = time.monotonic() - t
    assert 0.9 < elapsed < 2.5, f"{elapsed:.2f} s for a 1.0 s timeout"
    assert "within 1.0 s" in str(e.value)
    d.proc.send_signal(signal.SIGCONT)
    assert c.spec("k")["obstacles"] == 10, "the daemon did not recover after SIGCONT"


def test_a_key_no_daemon_serves_is_unavailable_at_once(client):
    t = time.monotonic()
    with pytest.raises(DaemonUnavailable):
        client.request(P.namespace_ctl("nobody-here"), P.Frame("", 0, 0, {"kind": "list"}))
    assert time.monotonic() - t < 1.0
    assert client.worlds() == [], "the daemon itself still answers"


@pytest.mark.parametrize(
    "endpoint", ["nonsense", "tcp/host", "tcp/127.0.0.1:", "tcp/127.0.0.1:99999", "tcp/:7447", "/127.0.0.1:7447", "", 'tcp/127.0.0.1:7447"]']
)
def test_a_malformed_endpoint_is_a_value_error_naming_it(endpoint):
    t = time.monotonic()
    with pytest.raises(ValueError) as e:
        Client(endpoint, connect_timeout=3.0)
    assert time.monotonic() - t < 0.5, "a malformed endpoint was retried like a missing daemon"
    assert repr(endpoint) in str(e.value)
    _no_rust_paths(str(e.value))


@pytest.mark.parametrize(
    ("code", "cls"), [("limit_exceeded", LimitExceeded), ("too_large", LimitExceeded), ("overloaded", Overloaded), ("shutting_down", DaemonUnavailable)]
)
def test_error_codes_map_to_their_exceptions(code, cls):
    e = from_reply(code, f"{code}: max_worlds = 4")
    assert type(e) is cls and isinstance(e, EnvOptError)
    assert (e.code, e.message, str(e)) == (code, f"{code}: max_worlds = 4", f"{code}: max_worlds = 4")
    assert type(from_reply("something_new", "m")) is EnvOptError


def test_a_state_reply_of_the_wrong_shape_is_a_protocol_mismatch():
    agents = np.zeros((2, 7), np.float32)
    ok = WorldState.from_frame(P.Frame("w", 1, 2, {"kind": "state"}, {"agents": agents, "obstacles": np.zeros((3, 6), np.float32)}))
    assert (ok.episode, ok.step, ok.obstacles.shape) == (1, 2, (3, 6))
    with pytest.raises(ProtocolMismatch):
        WorldState.from_frame(P.Frame("w", 1, 2, {"kind": "state"}, {"agents": agents, "obstacles": np.zeros((3, 5), np.float32)}))
    with pytest.raises(ProtocolMismatch):
        WorldState.from_frame(P.Frame("w", 1, 2, {"kind": "state"}, {"agents": agents}))


@pytest.mark.parametrize(
    "argv",
    [
        ["envopt.train", "--spawn-daemon", "--frames", "160"],
        ["envopt.evaluate", "--spawn-daemon", "--trials", "1"],
        ["envopt.rollout", "--spawn-daemon", "--policy", "p.npz", "--obstacles", "3"],
        ["envopt.energy", "--spawn-daemon", "--frames", "160"],
    ],
)
def test_spawn_daemon_without_a_binary_is_one_line_not_a_traceback(argv, tmp_path):
    import os
    import subprocess
    import sys

    env = {**os.environ, "ENVOPT_BIN": str(tmp_path / "no-envopt")}
    out = subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr and out.stderr.strip().count("\n") == 0, out.stderr
    assert "no envopt binary" in out.stderr and "ENVOPT_BIN" in out.stderr, out.stderr


def test_a_request_beyond_the_daemons_limit_is_refused_before_it_is_sent():
    """The hello reply carries --max-request-bytes; a larger request (2 MiB of config against
    1 MiB, and 65 MiB, beyond zenoh's own message limit, which used to time out after the client's
    timeout) is a LimitExceeded without waiting for a reply, with the daemon's message; the daemon
    never saw it."""
    import envopt

    d = start_daemon("--max-request-bytes", str(1 << 20))
    try:
        # A 20 s timeout: a request that went out and got no reply would take that long.
        with Client(d.endpoint, owner=False, timeout=20.0) as c:
            assert c.max_request_bytes == 1 << 20
            for size in (2 << 20, 65 << 20):
                config = "#" * size
                t = time.monotonic()
                with pytest.raises(LimitExceeded) as e:
                    c.create("big", "online_continuous", config=config)
                # Encoding 65 MiB takes about a second on a loaded machine; no reply was waited for.
                assert time.monotonic() - t < 5.0
                assert "--max-request-bytes = 1048576" in str(e.value) and "before sending" in str(e.value), e.value
            # Just under the limit reaches the daemon (a config of comments only is valid TOML).
            c.create("fits", "online_continuous", config="#" * ((1 << 20) - 4096))
            assert c.worlds() == ["fits"]
            # A client that does not know the limit (an older daemon's hello) sends, and the
            # daemon refuses it by the same message.
            c.max_request_bytes = envopt.protocol.MAX_FRAME_BYTES
            with pytest.raises(LimitExceeded) as e:
                c.create("big", "online_continuous", config="#" * (2 << 20))
            assert "--max-request-bytes = 1048576" in str(e.value) and "before sending" not in str(e.value), e.value
    finally:
        assert d.stop() == 0
