"""One zenoh session to an envopt daemon.

Every receive has a deadline and polls in short slices, so Ctrl-C works and nothing hangs;
``close()`` returns promptly. Errors from the daemon become typed exceptions carrying its
message (see :mod:`envopt.errors`). A query that zenoh completes without any reply means that
no daemon serves its key any more (it was killed, or its route went away): that is
:class:`DaemonUnavailable`, raised at once; :class:`Timeout` is kept for a daemon that is there
but did not answer in time.
"""

import json
import os
import re
import threading
import time
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np
import zenoh
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    # A query sent by Client._send: the event its first reply (or its completion) sets, and the box that reply lands in.
    _Pending = tuple[threading.Event, list["_Received"]]

from . import protocol as P
from .errors import DaemonUnavailable, EnvOptError, ForkedProcess, LimitExceeded, ProtocolMismatch, ReplyLost, Timeout, from_reply
from .state import WorldState

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
_POLL = 0.0005
# Locators whose address is ``host:port`` (zenoh's other transports, e.g. unix sockets, take a path).
_HOST_PORT_PROTOCOLS = {"tcp", "udp", "tls", "quic", "ws"}
# zenoh appends the Rust source location to its errors (" at /…/orchestrator.rs:447."): not for users.
_RUST_LOCATION = re.compile(r"\s*\bat \S+\.rs:\d+\.?")
# The payload zenoh puts in the error reply it delivers when a query's own timeout expires.
_ZENOH_TIMEOUT = b"Timeout"
# Requests that give the same reply when sent again: a step the daemon already answered is
# answered again from its last reply (the same episode, step and actions), and the rest only read.
_REPEATABLE = frozenset({"step", "spec", "state", "list", "hello"})


def payload_bytes(payload: zenoh.ZBytes) -> bytes | None:
    """The bytes of a received payload, or None when they came through shared memory whose
    buffer was reclaimed before they were copied out.

    zenoh hands large payloads (from 3 KB) between processes of one host through shared memory.
    The sender takes a buffer back once the receiver's watchdog has not confirmed it for about
    100 ms: a receiver that is stopped (SIGSTOP, a debugger) or starved of CPU while holding a
    reply may then copy out bytes that are already another message's. The buffer is checked
    after the copy: if it is still valid, the copy was made before any reuse."""
    data = payload.to_bytes()
    shm = payload.as_shm()
    return None if shm is not None and not shm.is_valid() else data


class _Received:
    """A reply, copied out on zenoh's thread as soon as it arrives (see :func:`payload_bytes`)."""

    __slots__ = ("err", "ok", "reclaimed")

    def __init__(self, r: zenoh.Reply) -> None:
        self.ok = self.err = None
        if r.ok is not None:
            self.ok = payload_bytes(r.ok.payload)
        elif r.err is not None:
            self.err = r.err.payload.to_bytes()
        self.reclaimed = self.ok is None and self.err is None


# Whether a zenoh session was opened in this process, and whether this process is a fork of one
# in which a session had been opened (zenoh's runtime threads are not copied by fork: a
# session opened or closed in such a child hangs).
_opened = False
_forked = False
# Sessions inherited through fork that their clients let go of: never closed nor collected here.
_inherited: list[tuple[zenoh.Session, zenoh.LivelinessToken | None]] = []


def _after_fork_in_child() -> None:
    global _forked
    _forked = _forked or _opened


os.register_at_fork(after_in_child=_after_fork_in_child)


def open_session(conf: zenoh.Config) -> zenoh.Session:
    """``zenoh.open(conf)``, refused with :class:`ForkedProcess` in a forked child of a process
    that had opened a session (where zenoh would hang)."""
    global _opened
    if _forked:
        raise ForkedProcess(
            "this process was forked from one that had opened a zenoh session, and zenoh cannot run in such a child "
            "(it hangs). Start the processes with the 'forkserver' or 'spawn' method instead: "
            "multiprocessing.set_start_method('forkserver') before SuperSuit's concat_vec_envs_v1(..., num_cpus=N), "
            "or SubprocVecEnv(..., start_method='forkserver')"
        )
    session = zenoh.open(conf)
    _opened = True
    return session


def zenoh_reason(error: BaseException | str) -> str:
    """A zenoh error's message without the Rust source paths zenoh appends to it."""
    return " ".join(_RUST_LOCATION.sub("", str(error)).split())


def check_endpoint(endpoint: str) -> str:
    """``endpoint`` if it is a zenoh locator (``<protocol>/<address>[?<metadata>][#<config>]``,
    with ``host:port`` for tcp, udp, tls, quic and ws); raises ``ValueError`` naming it otherwise.
    zenoh itself cannot tell a malformed address from an unreachable one."""
    protocol, slash, rest = str(endpoint).partition("/")
    address = rest.split("?", 1)[0].split("#", 1)[0]
    if not slash or not protocol or not address:
        raise ValueError(f"endpoint {endpoint!r} is not of the form <protocol>/<address>, e.g. {DEFAULT_ENDPOINT}")
    if protocol in _HOST_PORT_PROTOCOLS:
        host, colon, port = address.rpartition(":")
        if not colon or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
            raise ValueError(f"endpoint {endpoint!r}: a {protocol} address is <host>:<port> with a port in 1..65535, e.g. {DEFAULT_ENDPOINT}")
    return endpoint


# A zenoh configuration file (JSON5) every client of this process starts from, when none is given.
ZENOH_CONFIG_ENV = "ENVOPT_ZENOH_CONFIG"
# zenoh's link lease (transport/link/tx/lease) this client announces, in ms (zenoh's default:
# 10 000). The daemon's router drops a client's liveliness tokens, and so starts the lease grace
# of its worlds, once the client has been silent for this long (a SIGSTOP, a debugger's break):
# a world then outlives a pause of this lease plus the daemon's --lease-grace-ms.
ZENOH_LEASE_ENV = "ENVOPT_ZENOH_LEASE_MS"


def _insert_json5(conf: zenoh.Config, key: str, value: str) -> None:
    conf.insert_json5(key, value)  # pyright: ignore[reportUnknownMemberType] -- zenoh's stub leaves its return (None) unannotated


def zenoh_config(endpoint: str, config_file: "str | os.PathLike[str] | None" = None) -> zenoh.Config:
    """Client-mode config connecting to ``endpoint``, multicast scouting off (as the daemon);
    raises ``ValueError`` for a malformed endpoint or an unreadable file.

    ``config_file`` (default: the ``ENVOPT_ZENOH_CONFIG`` environment variable) is a zenoh
    configuration in zenoh's own JSON5 format, the base for TLS (``transport/link/tls``:
    the CA that signs the daemon's certificate, this client's own certificate and key) and
    anything else zenoh configures. The mode (client), the endpoint and multicast scouting
    (off) are set over it."""
    check_endpoint(endpoint)
    config_file = os.environ.get(ZENOH_CONFIG_ENV) or None if config_file is None else config_file
    if config_file is not None:
        try:
            conf = zenoh.Config.from_file(os.fspath(config_file))
        except zenoh.ZError as e:
            raise ValueError(f"zenoh configuration {os.fspath(config_file)!r}: {zenoh_reason(e)}") from None
    else:
        conf = zenoh.Config()
    _insert_json5(conf, "mode", '"client"')
    try:
        _insert_json5(conf, "connect/endpoints", json.dumps([endpoint]))
    except zenoh.ZError as e:
        raise ValueError(f"endpoint {endpoint!r}: {zenoh_reason(e)}") from None
    _insert_json5(conf, "scouting/multicast/enabled", "false")
    lease = os.environ.get(ZENOH_LEASE_ENV)
    if lease:
        if not lease.isdigit() or int(lease) < 100:
            raise ValueError(f"${ZENOH_LEASE_ENV} = {lease!r}: the link lease must be a whole number of milliseconds, at least 100")
        _insert_json5(conf, "transport/link/tx/lease", lease)
    return conf


_config = zenoh_config  # the constructor's parameter of the same name shadows it


class Client:
    """A session to the daemon at ``endpoint`` serving ``namespace``.

    Waits up to ``connect_timeout`` seconds for the daemon (its liveliness token), then does
    the hello handshake; raises :class:`DaemonUnavailable` when nobody answers, ``ValueError``
    at once for a malformed endpoint or configuration file.

    ``zenoh_config``: a zenoh configuration file for TLS and the like (see :func:`zenoh_config`).

    Leases: the worlds this client creates belong to ``owner`` (default: this session's zenoh
    id). The client holds the liveliness token ``envopt/<ns>/owner/<owner>/<zid>`` while its
    session is open; once no session holds a token of that owner, the daemon closes the
    owner's worlds after its grace period (``serve --lease-grace-ms``, 30 s by default). A
    process that restarts with the same ``owner`` within the grace period keeps them. A paused
    process (SIGSTOP, a debugger) loses its token once zenoh's link lease runs out
    (``$ENVOPT_ZENOH_LEASE_MS``, 10 s by default), and its worlds the grace period after; a step
    on one of them then raises :class:`LeaseExpired`.
    ``owner=False`` creates worlds without a lease: they live until closed.
    """

    def __init__(
        self,
        endpoint: str = DEFAULT_ENDPOINT,
        namespace: str = "default",
        timeout: float = 5.0,
        connect_timeout: float = 5.0,
        zenoh_config: "str | os.PathLike[str] | None" = None,
        owner: str | bool | None = None,
    ) -> None:
        self.endpoint = endpoint
        self.namespace = namespace
        self.timeout = timeout
        self.session: zenoh.Session | None = None
        self._pid = os.getpid()
        self.owner: str | None = None
        self._owner_token: zenoh.LivelinessToken | None = None
        self._held: list[zenoh.LivelinessToken] = []  # tokens that live as long as this client (hold)
        # The largest request sent (the daemon's, from its hello reply; the frame limit before).
        self.max_request_bytes = P.MAX_FRAME_BYTES
        if owner is not None and owner is not False and (error := P.id_error("owner", owner)) is not None:
            raise ValueError(error)
        conf = _config(endpoint, zenoh_config)  # a malformed endpoint is a ValueError, not a missing daemon
        deadline = time.monotonic() + connect_timeout
        # A client-mode session cannot open while nothing listens: retry until the deadline.
        while self.session is None:
            try:
                self.session = open_session(conf)
            except zenoh.ZError as e:
                if time.monotonic() >= deadline:
                    raise DaemonUnavailable(f"no envopt daemon at {endpoint} within {connect_timeout} s: {zenoh_reason(e)}") from None
                time.sleep(0.05)
        try:
            if owner is not False:
                self.owner = owner if isinstance(owner, str) else str(self.session.zid())
                self._owner_token = self.session.liveliness().declare_token(P.owner_token(namespace, self.owner, str(self.session.zid())))
            self._wait_for_daemon(max(deadline - time.monotonic(), 0.5))
            hello = P.Frame("", 0, 0, {"kind": "hello", "client": "envopt-python", "capabilities": []})
            self.hello_reply: P.Frame = self.request(P.namespace_ctl(namespace), hello)
            # The daemon's --max-request-bytes (older daemons do not say: the frame limit).
            self.max_request_bytes = int(self.hello_reply.body.get("max_request_bytes") or P.MAX_FRAME_BYTES)
        except BaseException:
            self.close()
            raise

    # -- plumbing -----------------------------------------------------------------------------

    @property
    def open_session(self) -> zenoh.Session:
        """The zenoh session, for subscribers and tokens of the caller's own; DaemonUnavailable once
        the client is closed."""
        if self.session is None:
            raise DaemonUnavailable(f"the client of {self.endpoint} is closed")
        return self.session

    def hold(self, token: zenoh.LivelinessToken) -> None:
        """Keeps ``token`` declared for as long as this client's session is open."""
        self._held.append(token)

    def _wait_for_daemon(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        assert self.session is not None  # called by __init__ once the session is open
        while True:
            replies = self.session.liveliness().get(P.daemon_token(self.namespace), timeout=0.5)
            if self._first(replies, min(deadline, time.monotonic() + 0.6)) is not None:
                return
            if time.monotonic() >= deadline:
                raise DaemonUnavailable(
                    f"no envopt daemon for namespace {self.namespace!r} at {self.endpoint} within {timeout} s (none serves it, or the router's access control hides it)"
                )
            time.sleep(0.02)

    @staticmethod
    def _first(replies: "zenoh.handlers.Handler[zenoh.Reply]", deadline: float) -> zenoh.Reply | None:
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

    def request(self, key: str, frame: P.Frame, timeout: float | None = None) -> P.Frame:
        """Sends ``frame`` as a query to ``key`` and returns the decoded reply frame.

        Raises :class:`Timeout` when no reply came within ``timeout`` seconds (default: the
        client's), :class:`DaemonUnavailable` as soon as the query completes without a reply
        (no daemon serves ``key``: it went away), or the exception of the daemon's error reply.
        A reply lost in shared memory (:class:`ReplyLost`) is asked for once more when the
        request gives the same reply again (a step, spec, state, list or hello)."""
        timeout = self.timeout if timeout is None else timeout
        try:
            return self._receive(key, self._send(key, frame, timeout), time.monotonic() + timeout + 0.5, timeout)
        except ReplyLost:
            if frame.body.get("kind") not in _REPEATABLE:
                raise
            return self._receive(key, self._send(key, frame, timeout), time.monotonic() + timeout + 0.5, timeout)

    def request_many(self, requests: Iterable[tuple[str, P.Frame]], timeout: float | None = None) -> list[P.Frame | EnvOptError]:
        """Sends every ``(key, frame)`` before waiting for any reply, so that their round trips
        overlap; returns the replies in order, with the exception in place of a failed one.
        All share one deadline."""
        return request_across([(self, key, frame) for key, frame in requests], timeout)

    def _send(self, key: str, frame: P.Frame, timeout: float) -> "_Pending":
        # The first reply is handed over on zenoh's own thread (the callback only stores it and
        # sets an event), which wakes the waiting thread at once; polling a channel costs a
        # sleep slice per request (0.2 ms of a 0.65 ms step). ``Event.wait`` stays
        # interruptible by Ctrl-C. The drop callback runs when zenoh completes the query: with
        # the box still empty, that is a query nobody answered.
        got = threading.Event()
        box: list[_Received] = []

        def on_reply(r: zenoh.Reply) -> None:
            if not box:
                box.append(_Received(r))
                got.set()

        handler = zenoh.handlers.Callback(on_reply, got.set, indirect=False)
        if self.session is None:
            raise DaemonUnavailable(f"{key}: the client is closed")
        payload = P.encode(frame)
        if len(payload) > self.max_request_bytes:
            # Refused here, with the daemon's own message: beyond zenoh's message limit a request
            # would be dropped on the way, and the caller would only see a timeout.
            raise LimitExceeded(
                f"request size in bytes: {len(payload)} is beyond the daemon's limit --max-request-bytes = {self.max_request_bytes}"
                " (refused before sending: use smaller batches)",
                "limit_exceeded",
            )
        self.session.get(key, payload=payload, timeout=timeout, congestion_control=zenoh.CongestionControl.BLOCK, handler=handler)
        return got, box

    @staticmethod
    def _receive(key: str, pending: "_Pending", deadline: float, timeout: float) -> P.Frame:
        got, box = pending
        completed = got.wait(max(deadline - time.monotonic(), 0.0))
        reply = box[0] if box else None
        if reply is None:
            if completed:
                raise DaemonUnavailable(
                    f"no daemon answered {key}: the query completed without a reply (the daemon went away, none serves this key, or the router's access control refused the query)"
                )
            raise Timeout(f"no reply from {key} within {timeout} s")
        if reply.reclaimed:
            raise ReplyLost(
                f"the reply from {key} came through shared memory, and its buffer was taken back before this process read it:"
                " the process did not run for over ~100 ms (stopped, or starved of CPU); the request may have been carried out"
            )
        if reply.ok is None:
            reason = reply.err or b""
            if reason == _ZENOH_TIMEOUT:  # zenoh's own deadline for the query (the same timeout)
                raise Timeout(f"no reply from {key} within {timeout} s")
            raise DaemonUnavailable(f"{key}: {zenoh_reason(reason.decode(errors='replace'))}")
        try:
            f = P.decode(reply.ok)
        except P.VersionMismatch as e:
            raise ProtocolMismatch(str(e), "version_mismatch") from None
        except P.DecodeError as e:
            raise ProtocolMismatch(f"undecodable reply: {e}", "malformed") from None
        if f.kind == "error":
            raise from_reply(f.body.get("code"), f.body.get("message", ""))
        return f

    def close(self) -> None:
        """Closes the session (idempotent); the daemon and its worlds live on."""
        s = getattr(self, "session", None)
        if s is not None:
            self.session = None
            if os.getpid() != getattr(self, "_pid", os.getpid()):
                # Inherited through fork: closing it would hang; it is kept from the collector.
                _inherited.append((s, self._owner_token))
                self._owner_token = None
                return
            self._owner_token = None  # undeclared with the session
            s.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- requests -----------------------------------------------------------------------------

    def create_request(
        self,
        world: str,
        scenario: str = "online_continuous",
        config: str | None = None,
        mode: str | None = None,
        deadline_ms: int | None = None,
        period_ms: int | None = None,
    ) -> tuple[str, P.Frame]:
        """The ``(key, frame)`` of :meth:`create` (for :func:`request_across`)."""
        body = {"kind": "create", "world": world, "scenario": scenario, "config": config, "mode": mode, "deadline_ms": deadline_ms, "period_ms": period_ms}
        if self.owner is not None:
            # On the owner's own key: a daemon that binds owners to keys (--bind-owners, under
            # the ACL of envopt.acl) takes an owner's create only there.
            body["owner"] = self.owner
            return P.owner_ctl(self.namespace, self.owner), P.Frame("", 0, 0, body)
        return P.namespace_ctl(self.namespace), P.Frame("", 0, 0, body)

    def create(
        self,
        world: str,
        scenario: str = "online_continuous",
        config: str | None = None,
        mode: str | None = None,
        deadline_ms: int | None = None,
        period_ms: int | None = None,
    ) -> P.JSONObject:
        """Creates a world; returns its spec (a dict). ``config``: TOML text for the scenario;
        ``mode``: ``"lockstep"`` or ``"realtime"`` (default: the daemon's)."""
        return self.request(*self.create_request(world, scenario, config, mode, deadline_ms, period_ms)).body["spec"]

    def reset(self, world: str, seed: int) -> tuple[NDArray[np.float32], int]:
        """Starts an episode; returns ``(observations [rows, width], episode)``."""
        f = self.request(P.world_ctl(self.namespace, world), P.Frame(world, 0, 0, {"kind": "reset", "seed": int(seed)}))
        return f.arrays["observations"], f.episode

    def reset_many(self, worlds: Sequence[str], seeds: Sequence[int]) -> list[tuple[NDArray[np.float32], int] | EnvOptError]:
        """Starts an episode in each world (requests overlapped); returns ``(observations,
        episode)`` per world, or the exception where one failed."""
        return self.reset_replies(self.request_many([self.reset_request(w, s) for w, s in zip(worlds, seeds, strict=True)]))

    @staticmethod
    def reset_replies(replies: Sequence[P.Frame | EnvOptError]) -> list[tuple[NDArray[np.float32], int] | EnvOptError]:
        """``(observations, episode)`` of each reset reply frame, the exception in place of a failed one."""
        return [r if isinstance(r, Exception) else (r.arrays["observations"], r.episode) for r in replies]

    def reset_request(self, world: str, seed: int) -> tuple[str, P.Frame]:
        """The ``(key, frame)`` of :meth:`reset`."""
        return P.world_ctl(self.namespace, world), P.Frame(world, 0, 0, {"kind": "reset", "seed": int(seed)})

    def step(self, world: str, episode: int, step: int, actions: ArrayLike) -> tuple[NDArray[np.float32], NDArray[np.float32], P.StepOutcome]:
        """Steps one world with ``actions`` [rows, width]; returns ``(observations, rewards, outcome)``."""
        a = np.asarray(actions, dtype=np.float32)
        body = {"kind": "step", "worlds": [{"world": world, "episode": int(episode), "step": int(step)}]}
        f = self.request(
            P.world_ctl(self.namespace, world), P.Frame(world, int(episode), int(step), body, {"actions": a.reshape(-1, a.shape[-1]) if a.ndim else a})
        )
        return f.arrays["observations"], f.arrays["rewards"], P.StepReply(f)[0]

    def step_many(self, refs: Iterable[tuple[str, int, int]], actions: ArrayLike) -> tuple[NDArray[np.float32], NDArray[np.float32], P.StepReply]:
        """Steps several worlds in one request. ``refs``: [(world, episode, step)]; ``actions``: [Σ rows, width].
        Returns ``(observations, rewards, outcomes)``: ``outcomes`` holds every world's values
        as arrays, and ``outcomes[k]`` is world ``k``'s outcome as a dict (:class:`protocol.StepReply`)."""
        refs = list(refs)
        worlds, episodes, steps = zip(*refs, strict=True) if refs else ((), (), ())
        return self.step_batch(worlds, episodes, steps, actions)

    def step_batch(
        self, worlds: Sequence[str], episodes: "P.IntSequence", steps: "P.IntSequence", actions: ArrayLike
    ) -> tuple[NDArray[np.float32], NDArray[np.float32], P.StepReply]:
        """:meth:`step_many` with the worlds' ids, episodes and steps as three sequences (or
        integer arrays): what a batched env holds already."""
        return self.step_reply(self.request(*self.step_batch_request(worlds, episodes, steps, actions)))

    def step_batch_request(self, worlds: Sequence[str], episodes: "P.IntSequence", steps: "P.IntSequence", actions: ArrayLike) -> tuple[str, P.Frame]:
        """The ``(key, frame)`` of :meth:`step_batch`."""
        frame = P.step_request(worlds, episodes, steps, actions)
        frame.world, frame.episode, frame.step = "", 0, 0  # the namespace key: a batch of any size
        return P.namespace_ctl(self.namespace), frame

    @staticmethod
    def step_reply(f: P.Frame) -> tuple[NDArray[np.float32], NDArray[np.float32], P.StepReply]:
        """``(observations, rewards, outcomes)`` of a step reply frame."""
        return f.arrays["observations"], f.arrays["rewards"], P.StepReply(f)

    def spec(self, world: str) -> P.JSONObject:
        """The world's spec (a dict, as :meth:`create` returned it)."""
        return self.request(P.world_ctl(self.namespace, world), P.Frame(world, 0, 0, {"kind": "spec"})).body["spec"]

    def state(self, world: str) -> WorldState:
        """A snapshot of the world: its episode and step, every agent and every obstacle."""
        return WorldState.from_frame(self.request(P.world_ctl(self.namespace, world), P.Frame(world, 0, 0, {"kind": "state"})))

    def close_world(self, world: str, timeout: float | None = None) -> None:
        """Closes the world on the daemon."""
        self.request(P.world_ctl(self.namespace, world), P.Frame(world, 0, 0, {"kind": "close"}), timeout=timeout)

    def worlds(self) -> list[str]:
        """The ids of the namespace's worlds."""
        return self.request(P.namespace_ctl(self.namespace), P.Frame("", 0, 0, {"kind": "list"})).body["worlds"]


def request_across(requests: Iterable[tuple["Client", str, P.Frame]], timeout: float | None = None) -> list[P.Frame | EnvOptError]:
    """Sends every ``(client, key, frame)``, each on its own client's session, before waiting for
    any reply: the daemons behind several clients work at the same time. Returns the replies
    in order, with the exception in place of a failed one. All share one deadline (``timeout``,
    default: the largest of the clients')."""
    requests = list(requests)
    if timeout is None:
        timeout = max((c.timeout for c, _, _ in requests), default=5.0)
    deadline = time.monotonic() + timeout + 0.5
    pending = [(c, key, frame, c._send(key, frame, timeout)) for c, key, frame in requests]  # pyright: ignore[reportPrivateUsage] -- Client's own plumbing, shared across clients
    out: list[P.Frame | EnvOptError] = []
    for c, key, frame, p in pending:
        try:
            try:
                out.append(c._receive(key, p, deadline, timeout))  # pyright: ignore[reportPrivateUsage] -- as _send above
            except ReplyLost:
                if frame.body.get("kind") not in _REPEATABLE:
                    raise
                out.append(c.request(key, frame, timeout))  # once more, on its own (as Client.request)
        except EnvOptError as e:
            out.append(e)
    return out
