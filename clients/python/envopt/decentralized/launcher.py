"""The launcher of a decentralized rollout, and the centralized reference it is compared with;
used by :mod:`envopt.decentralized.rollout` and :mod:`envopt.decentralized.sweep`.

:class:`Launcher` creates one world, starts one :mod:`envopt.decentralized.worker` per obstacle
(``multiprocessing`` with the spawn start method: a fresh interpreter and its own zenoh session
each), or one per ``obstacles_per_worker`` obstacles (worker hosts), or waits for workers
started elsewhere, until every worker's liveliness token is present;
then :meth:`Launcher.episode` resets the world with a seed and waits for the episode's summary on
``…/episode``. :func:`centralized` runs the same policy file in this one process, stepping the
world through its control key.
"""

import collections
import multiprocessing
import os
import queue
import time
import uuid
from collections.abc import Sequence
from multiprocessing.process import BaseProcess
from typing import Any, TextIO

import numpy as np
import zenoh

from .. import protocol as P
from ..client import DEFAULT_ENDPOINT, Client
from ..errors import DaemonUnavailable, EnvOptError
from ..policy import PolicyFile
from ..protocol import worker_token
from ..results import episode_row
from .worker import GATHER_MS, ROUND_MS, obstacles_text
from .worker_cli import run_in_process


def online_config(obstacles: int, scale: int = 1) -> str:
    """The world config of ``envopt.evaluate``'s online trials (rewards do not change the
    motion); with ``scale`` k > 1, ``obstacles`` in all over k tiles of the arena side by side
    (``online.scale``: k times the area, the agents and the obstacles, at the same density)."""
    obstacles, scale = int(obstacles), int(scale)
    if scale < 1 or obstacles % scale:
        raise ValueError(f"--scale {scale}: must be positive and divide --obstacles {obstacles}")
    if scale == 1:
        return f"[online]\nobstacles = {obstacles}\n"
    return f"[online]\nobstacles = {obstacles // scale}\nscale = {scale}\n"


def _episode_row(summary: P.JSONObject, late: int = 0) -> dict[str, Any]:
    """An ``envopt.evaluate`` episode row, with the steps the daemon stepped an obstacle without
    an action of its own (``defaulted``: in all, and ``defaulted_by_obstacle``) and the actions
    it refused as stale (``late``)."""
    out: dict[str, Any] = dict(episode_row(summary))
    out["steps"] = int(summary["steps"])
    by_obstacle = [int(d) for d in summary.get("defaulted", [])]
    out["defaulted"], out["defaulted_by_obstacle"], out["late"] = sum(by_obstacle), by_obstacle, int(late)
    return out


def round_deadline_ms(layers: int, mode: str, deadline_ms: int | None, period_ms: int | None) -> float:
    """How long a worker waits for its neighbours in one communication round: the default
    (``worker.ROUND_MS``), but in realtime all K − 1 rounds within half a period, and in lockstep
    within half the step deadline (the daemon's defaults: 50 and 500 ms)."""
    budget = (period_ms or 50) if mode == "realtime" else (deadline_ms or 500)
    return min(float(ROUND_MS), budget / 2 / max(layers - 1, 1))


class Reports:
    """The workers' closing reports (one row per obstacle), from the multiprocessing queue they
    put on. A child cannot exit before what it put has been read (with hundreds of obstacles'
    rows the pipe fills), so the launcher drains it while its workers exit (:meth:`drain`);
    :meth:`get` hands out what was drained first."""

    def __init__(self, ctx: Any) -> None:  # noqa: ANN401 (a multiprocessing context)
        self.queue = ctx.Queue()
        self._got: collections.deque[dict] = collections.deque()

    def drain(self, wait: float = 0.0) -> None:
        """Moves what has arrived (waiting up to ``wait`` s for the first row) to the buffer."""
        try:
            self._got.append(self.queue.get(timeout=wait) if wait > 0 else self.queue.get_nowait())
            while True:
                self._got.append(self.queue.get_nowait())
        except queue.Empty:
            return

    def get(self, timeout: float | None = None) -> dict:
        if self._got:
            return self._got.popleft()
        return self.queue.get(timeout=timeout)


def host_groups(obstacles: int, per_worker: int) -> list[list[int]]:
    """The obstacles of each of the ⌈obstacles / per_worker⌉ worker processes, in order."""
    if per_worker < 1:
        raise ValueError(f"--obstacles-per-worker {per_worker}: must be positive")
    return [list(range(k, min(k + per_worker, obstacles))) for k in range(0, obstacles, per_worker)]


def obstacles_arg(group: list[int]) -> str:
    """The worker's command-line flag for ``group``: ``--obstacle J`` or ``--obstacles A-B``."""
    return f"--obstacle{'' if len(group) == 1 else 's'} {obstacles_text(group)}"


class Launcher:
    """A world of ``obstacles`` obstacles and its worker processes, one per obstacle or one per
    ``obstacles_per_worker`` (hosts): spawned here, or, with ``spawn_workers=False``, started by
    the user anywhere that reaches the router (the launcher waits ``start_timeout`` for the
    obstacles' liveliness tokens). ``workers`` holds the processes, ``groups`` their
    obstacles."""

    def __init__(
        self,
        policy_path: str,
        obstacles: int,
        endpoint: str = DEFAULT_ENDPOINT,
        namespace: str = "default",
        mode: str = "lockstep",
        deadline_ms: int | None = None,
        period_ms: int | None = None,
        timeout: float = 10.0,
        start_timeout: float = 120.0,
        config: str = "",
        worker_options: dict | None = None,
        world: str | None = None,
        spawn_workers: bool = True,
        log: TextIO | None = None,
        obstacles_per_worker: int = 1,
        scale: int = 1,
    ) -> None:
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode {mode!r}: lockstep or realtime")
        if obstacles < 1:
            raise ValueError(f"--obstacles must be positive, got {obstacles}")
        self.policy_path, self.policy = str(policy_path), PolicyFile.load(policy_path)
        # Checked here, before any session (a bad width is the caller's error, not a worker's that dies at start).
        self.policy.in_tiles((worker_options or {}).get("tile_width"))
        self.obstacles, self.endpoint, self.namespace, self.mode = int(obstacles), endpoint, namespace, mode
        self.client = Client(endpoint, namespace, timeout=timeout)
        self.world = P.check_id("world", world) if world is not None else f"ro-{uuid.uuid4().hex[:10]}"
        self.spawn_workers, self.log = bool(spawn_workers), log
        self.reports: Reports | None = None
        self.worker_options = dict(worker_options or {})
        if self.policy.layers > 1 and "round_ms" not in self.worker_options:
            self.worker_options["round_ms"] = round_deadline_ms(self.policy.layers, mode, deadline_ms, period_ms)
        self.groups = host_groups(self.obstacles, int(obstacles_per_worker))
        if len(self.groups[0]) > 1 and "gather_ms" not in self.worker_options and mode == "realtime":
            # A host must answer within the period: wait for its obstacles' rows a quarter of it at most.
            self.worker_options["gather_ms"] = min(float(GATHER_MS), (period_ms or 50) / 4)
        self.workers: list = []
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        try:
            self._create_args = (self.world, "online_continuous", online_config(obstacles, scale) + config, mode, deadline_ms, period_ms)
            self.spec = self.client.create(*self._create_args)
            if int(self.spec["obstacles"]) != self.obstacles:
                raise ValueError(f"the world has {self.spec['obstacles']} obstacles, not the {self.obstacles} asked for")
            if int(self.spec["observation"]["width"]) != self.policy.width:
                raise ValueError(
                    f"the policy reads observations of width {self.policy.width}, the world sends {self.spec['observation']['width']} (another layout)"
                )
            s = self.client.open_session
            self._declared = [
                s.declare_subscriber(P.episode_key(namespace, self.world), lambda x: self._events.put(("episode", x.payload.to_bytes()))),
                s.declare_subscriber(f"envopt/{namespace}/{self.world}/events", lambda x: self._events.put(("event", x.payload.to_bytes()))),
                # With history: the daemon's token is there already, and only a subscriber that saw
                # it is told when it goes.
                s.liveliness().declare_subscriber(P.daemon_token(namespace), self._on_daemon, history=True),
            ]
            if self.spawn_workers:
                self._start_workers(start_timeout)
            else:
                self._await_workers(start_timeout)
        except BaseException:
            self.close()
            raise

    def _on_daemon(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            self._events.put(("daemon_gone", b""))

    def _start_workers(self, timeout: float) -> None:
        # One BLAS thread per worker: M workers with a thread per core each would only compete.
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        self._ctx = multiprocessing.get_context("spawn")
        self.reports = Reports(self._ctx)
        self.workers = [self._spawn(k) for k in range(len(self.groups))]
        deadline = time.monotonic() + timeout
        while (present := self.present()) < self.obstacles:
            dead = [k for k, p in enumerate(self.workers) if p.exitcode is not None]
            if dead:
                raise RuntimeError(
                    f"workers of obstacles {[obstacles_text(self.groups[k]) for k in dead]} exited "
                    f"(status {[self.workers[k].exitcode for k in dead]}) before the rollout began"
                )
            if time.monotonic() > deadline:
                raise TimeoutError(f"{present} of {self.obstacles} workers were up after {timeout} s")
            time.sleep(0.05)

    def worker_command(self, k: int) -> str:
        """The command line that starts worker ``k`` (of obstacle ``k``, or of host ``k``'s
        obstacles) on another machine."""
        extra = "".join(f" --{o.replace('_', '-')} {v}" for o, v in self.worker_options.items())
        which = obstacles_arg(self.groups[k])
        return (
            f"python -m envopt.worker --policy {self.policy_path} --world {self.world} {which} --endpoint {self.endpoint} --namespace {self.namespace}{extra}"
        )

    def _await_workers(self, timeout: float) -> None:
        if self.log is not None:
            hosts = f" in {len(self.groups)} hosts" if len(self.groups) < self.obstacles else ""
            print(f"envopt.rollout: world {self.world} is up; waiting {timeout:.0f} s for its {self.obstacles} workers{hosts}:", file=self.log, flush=True)
            for k in range(len(self.groups)):
                print(f"  {self.worker_command(k)}", file=self.log, flush=True)
        deadline = time.monotonic() + timeout
        while (present := self.present()) < self.obstacles:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{present} of {self.obstacles} workers of world {self.world} were up after {timeout} s")
            time.sleep(0.1)

    def recover(self, timeout: float = 60.0) -> None:
        """After the daemon went away: waits for it (or its successor on the same endpoint) and
        creates the world again under the same name. The workers follow by themselves: zenoh
        reconnects their sessions and their subscriptions name the same keys."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.client._wait_for_daemon(max(deadline - time.monotonic(), 0.5))
                self.client.create(*self._create_args)
                break
            except EnvOptError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        while not self._events.empty():  # the old daemon's last words
            self._events.get_nowait()
        wait_until = time.monotonic() + timeout
        while self.present() < self.obstacles:
            if time.monotonic() > wait_until:
                raise TimeoutError(f"{self.present()} of {self.obstacles} workers came back within {timeout} s")
            time.sleep(0.05)

    def _spawn(self, k: int) -> BaseProcess:
        group = self.groups[k]
        which = group[0] if len(group) == 1 else group
        assert self.reports is not None  # made by _start_workers, the only caller's caller
        p = self._ctx.Process(
            target=run_in_process,
            args=(self.policy_path, self.world, which, self.endpoint, self.namespace, self.reports.queue, self.worker_options),
            daemon=True,
        )
        p.start()
        return p

    def host_of(self, j: int) -> int:
        """The index in ``workers`` of the process that serves obstacle ``j``."""
        return next(k for k, g in enumerate(self.groups) if j in g)

    def restart_worker(self, j: int) -> None:
        """Starts obstacle ``j``'s worker again (after it died or was killed): its host's, with
        all the host's obstacles."""
        if not self.spawn_workers:
            raise RuntimeError("this launcher does not run the workers: restart it where it runs")
        k = self.host_of(j)
        old = self.workers[k]
        if old.is_alive():
            old.terminate()
        self._join([old])
        self.workers[k] = self._spawn(k)

    def present(self) -> int:
        """How many workers' liveliness tokens the router knows."""
        replies = self.client.open_session.liveliness().get(worker_token(self.namespace, self.world, "*"), timeout=1.0)
        return len({str(r.ok.key_expr) for r in replies if r.ok is not None})

    def episode(self, seed: int, timeout: float | None = None) -> dict:
        """Runs one episode from ``seed``; its row (metrics, defaulted and late decisions)."""
        _, episode = self.client.reset(self.world, seed)
        spec = self.spec
        if timeout is None:  # every step at its deadline, and then some
            per_step = max(float(spec.get("time_step", 0.1)), 0.5) + 0.5
            timeout = 30.0 + int(spec["max_steps"]) * per_step
        deadline = time.monotonic() + timeout
        late = 0
        while True:
            try:
                kind, payload = self._events.get(timeout=min(max(deadline - time.monotonic(), 0.0), 0.5))
            except queue.Empty:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"episode {episode} of {self.world} did not end within {timeout:.0f} s") from None
                continue
            if kind == "daemon_gone":
                raise DaemonUnavailable(f"the daemon at {self.endpoint} went away during episode {episode}")
            f = P.decode(payload)
            if f.episode != episode:
                continue  # a message of an earlier episode
            if kind == "event":
                # The event's fields sit in the body: {"kind": "event", "event": "rejected", "code": …}.
                if f.body.get("event") == "rejected" and f.body.get("code") == "stale_message":
                    late += 1
            elif kind == "episode":
                return _episode_row(f.body["summary"], late)

    def _join(self, processes: list[BaseProcess], timeout: float = 10.0) -> None:
        """Waits for ``processes`` to exit, reading their reports meanwhile; SIGKILLs those still
        alive after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while any(p.is_alive() for p in processes) and time.monotonic() < deadline:
            if self.reports is not None:
                self.reports.drain(wait=0.05)
            else:
                time.sleep(0.05)
        for p in processes:
            if p.is_alive():
                p.kill()
            p.join(5.0)
        if self.reports is not None:
            self.reports.drain()

    def close(self) -> None:
        for p in self.workers:
            if p.is_alive():
                p.terminate()  # SIGTERM: the worker exits 0 within a second
        self._join(self.workers)
        self.workers = []
        c = getattr(self, "client", None)
        if c is not None:
            try:
                c.close_world(self.world, timeout=2.0)
            except EnvOptError:
                pass
            self._declared = []
            c.close()
            del self.client  # closed: getattr above makes close idempotent


def centralized(
    policy: PolicyFile,
    obstacles: int,
    seeds: Sequence[int],
    endpoint: str,
    namespace: str = "default",
    config: str = "",
    scale: int = 1,
    tile_width: float | None = None,
) -> list[dict]:
    """The same policy in one process: every ``action_repeat`` steps the world's actions from its
    observation rows as the workers compute them (``PolicyFile.deployed_actions``), held in between.
    ``tile_width``: as the workers' option (:meth:`PolicyFile.in_tiles`; None leaves ``policy``
    as it is)."""
    if tile_width is not None:
        policy.in_tiles(tile_width)
    client = Client(endpoint, namespace)
    world = f"rc-{uuid.uuid4().hex[:10]}"
    rows = []
    try:
        spec = client.create(world, "online_continuous", online_config(obstacles, scale) + config)
        m = int(spec["obstacles"])
        for seed in seeds:
            obs, episode = client.reset(world, seed)
            step, actions = 0, np.zeros((m, 2), np.float32)
            while True:
                if step % policy.action_repeat == 0:
                    actions = policy.deployed_actions(obs)
                obs, _, outcome = client.step(world, episode, step, actions)
                step = outcome["step"]
                if outcome["terminated"] or outcome["truncated"]:
                    summary = outcome["info"]["episode"]
                    assert summary is not None  # the daemon sends it with an episode's last step
                    rows.append(_episode_row(summary))
                    break
        client.close_world(world)
    finally:
        client.close()
    return rows
