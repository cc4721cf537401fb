"""One zenoh session to an envopt daemon.

Every receive has a deadline and polls in short slices, so Ctrl-C works and nothing hangs;
``close()`` returns promptly. Errors from the daemon become typed exceptions carrying its
message (see :mod:`envopt.errors`).
"""

import threading
import time

import numpy as np
import zenoh

from . import protocol as P
from .errors import DaemonUnavailable, EnvOptError, ProtocolMismatch, Timeout, from_reply

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
_POLL = 0.0005


def zenoh_config(endpoint):
    """Client-mode config connecting to ``endpoint``, multicast scouting off (as the daemon)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["{endpoint}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


class Client:
    """A session to the daemon at ``endpoint`` serving ``namespace``.

    Waits up to ``connect_timeout`` seconds for the daemon (its liveliness token), then does
    the hello handshake; raises :class:`DaemonUnavailable` when nobody answers.
    """

    def __init__(self, endpoint=DEFAULT_ENDPOINT, namespace="default", timeout=5.0, connect_timeout=5.0):
        self.endpoint = endpoint
        self.namespace = namespace
        self.timeout = timeout
        self.session = None
        deadline = time.monotonic() + connect_timeout
        # A client-mode session cannot open while nothing listens: retry until the deadline.
        while self.session is None:
            try:
                self.session = zenoh.open(zenoh_config(endpoint))
            except Exception as e:  # zenoh raises its own ZError
                if time.monotonic() >= deadline:
                    raise DaemonUnavailable(f"no envopt daemon at {endpoint} within {connect_timeout} s: {e}") from None
                time.sleep(0.05)
        try:
            self._wait_for_daemon(max(deadline - time.monotonic(), 0.5))
            self.hello_reply = self.request(P.namespace_ctl(namespace), P.Frame("", 0, 0, {"kind": "hello", "client": "envopt-python", "capabilities": []}))
        except BaseException:
            self.close()
            raise

    # -- plumbing -----------------------------------------------------------------------------

    def _wait_for_daemon(self, timeout):
        deadline = time.monotonic() + timeout
        while True:
            replies = self.session.liveliness().get(P.daemon_token(self.namespace), timeout=0.5)
            if self._first(replies, min(deadline, time.monotonic() + 0.6)) is not None:
                return
            if time.monotonic() >= deadline:
                raise DaemonUnavailable(f"no envopt daemon for namespace {self.namespace!r} at {self.endpoint} within {timeout} s")
            time.sleep(0.02)

    @staticmethod
    def _first(replies, deadline):
        """The first reply before ``deadline``, or None (also when the query completed empty)."""
        while time.monotonic() < deadline:
            try:
                r = replies.try_recv()
            except Exception:  # the channel closed: the query is complete
                return None
            if r is not None:
                return r
            time.sleep(_POLL)
        return None

    def request(self, key, frame, timeout=None):
        """Sends ``frame`` as a query to ``key`` and returns the decoded reply frame."""
        timeout = self.timeout if timeout is None else timeout
        return self._receive(key, self._send(key, frame, timeout), time.monotonic() + timeout + 0.5, timeout)

    def request_many(self, requests, timeout=None):
        """Sends every ``(key, frame)`` before waiting for any reply, so that their round trips
        overlap; returns the replies in order, with the exception in place of a failed one.
        All share one deadline."""
        timeout = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout + 0.5
        pending = [(key, self._send(key, frame, timeout)) for key, frame in requests]
        out = []
        for key, p in pending:
            try:
                out.append(self._receive(key, p, deadline, timeout))
            except EnvOptError as e:
                out.append(e)
        return out

    def _send(self, key, frame, timeout):
        # The first reply is handed over on zenoh's own thread (the callback only stores it and
        # sets an event), which wakes the waiting thread at once; polling a channel costs a
        # sleep slice per request (0.2 ms of a 0.65 ms step). ``Event.wait`` stays
        # interruptible by Ctrl-C.
        got, box = threading.Event(), []

        def on_reply(r):
            if not box:
                box.append(r)
                got.set()

        handler = zenoh.handlers.Callback(on_reply, got.set, indirect=False)
        self.session.get(key, payload=P.encode(frame), timeout=timeout, congestion_control=zenoh.CongestionControl.BLOCK, handler=handler)
        return got, box

    @staticmethod
    def _receive(key, pending, deadline, timeout):
        got, box = pending
        got.wait(max(deadline - time.monotonic(), 0.0))
        reply = box[0] if box else None
        if reply is None:
            raise Timeout(f"no reply from {key} within {timeout} s (is the daemon running?)")
        if reply.ok is None:
            raise DaemonUnavailable(f"{key}: {reply.err.payload.to_bytes()!r}")
        try:
            f = P.decode(reply.ok.payload.to_bytes())
        except P.VersionMismatch as e:
            raise ProtocolMismatch(str(e), "version_mismatch") from None
        except P.DecodeError as e:
            raise ProtocolMismatch(f"undecodable reply: {e}", "malformed") from None
        if f.kind == "error":
            raise from_reply(f.body.get("code"), f.body.get("message", ""))
        return f

    def close(self):
        s = getattr(self, "session", None)
        if s is not None:
            self.session = None
            s.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- requests -----------------------------------------------------------------------------

    def create(self, world, scenario="online_continuous", config=None, mode=None, deadline_ms=None, period_ms=None):
        """Creates a world; returns its spec (a dict)."""
        body = {"kind": "create", "world": world, "scenario": scenario, "config": config, "mode": mode, "deadline_ms": deadline_ms, "period_ms": period_ms}
        return self.request(P.namespace_ctl(self.namespace), P.Frame("", 0, 0, body)).body["spec"]

    def reset(self, world, seed):
        """Starts an episode; returns ``(observations [rows, width], episode)``."""
        f = self.request(P.world_ctl(self.namespace, world), P.Frame(world, 0, 0, {"kind": "reset", "seed": int(seed)}))
        return f.arrays["observations"], f.episode

    def reset_many(self, worlds, seeds):
        """Starts an episode in each world (requests overlapped); returns ``(observations,
        episode)`` per world, or the exception where one failed."""
        replies = self.request_many(
            [(P.world_ctl(self.namespace, w), P.Frame(w, 0, 0, {"kind": "reset", "seed": int(s)})) for w, s in zip(worlds, seeds, strict=True)]
        )
        return [r if isinstance(r, Exception) else (r.arrays["observations"], r.episode) for r in replies]

    def step(self, world, episode, step, actions):
        """Steps one world with ``actions`` [rows, width]; returns ``(observations, rewards, outcome)``."""
        a = np.asarray(actions, dtype=np.float32)
        body = {"kind": "step", "worlds": [{"world": world, "episode": int(episode), "step": int(step)}]}
        f = self.request(
            P.world_ctl(self.namespace, world), P.Frame(world, int(episode), int(step), body, {"actions": a.reshape(-1, a.shape[-1]) if a.ndim else a})
        )
        return f.arrays["observations"], f.arrays["rewards"], f.body["worlds"][0]

    def step_many(self, refs, actions):
        """Steps several worlds in one request. ``refs``: [(world, episode, step)]; ``actions``: [Σ rows, width]."""
        body = {"kind": "step", "worlds": [{"world": w, "episode": int(e), "step": int(s)} for w, e, s in refs]}
        f = self.request(P.namespace_ctl(self.namespace), P.Frame("", 0, 0, body, {"actions": np.asarray(actions, dtype=np.float32)}))
        return f.arrays["observations"], f.arrays["rewards"], f.body["worlds"]

    def spec(self, world):
        return self.request(P.world_ctl(self.namespace, world), P.Frame(world, 0, 0, {"kind": "spec"})).body["spec"]

    def close_world(self, world, timeout=None):
        self.request(P.world_ctl(self.namespace, world), P.Frame(world, 0, 0, {"kind": "close"}), timeout=timeout)

    def worlds(self):
        return self.request(P.namespace_ctl(self.namespace), P.Frame("", 0, 0, {"kind": "list"})).body["worlds"]
