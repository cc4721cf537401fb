"""Obstacles' policies in a process of their own, one obstacle or many (a worker host): numpy and
zenoh only (no torch). The command line is :mod:`envopt.decentralized.worker_cli`.

For each obstacle j it serves, a worker opens, in its one zenoh session, a subscription to the
obstacle's observation key (``envopt/<ns>/<world>/obs/<j>``) and nothing else of the world's,
and answers every observation on ``envopt/<ns>/<world>/act/<j>``, tagged with the episode and
step it answers. A decision is held for the policy's ``action_repeat`` steps, counted from the
episode's first step, as the centralized evaluation holds it. While it runs it declares the
liveliness token ``envopt/<ns>/<world>/worker/<j>`` of each of its obstacles. So on the wire a
host of obstacles 0–99 is its hundred obstacles' separate processes: the same keys, the same
tokens, and when it dies every one of its tokens goes and the daemon defaults those obstacles.

**Batches.** A host answers its obstacles' observations of one step together: after the first
observation of a step it waits for those of the other obstacles it expects (the ones that came
at the step before; at first, all of them), at most ``gather_ms``, and then computes the
decisions of all of them in one numpy forward ([n, D] rows instead of n forwards of one row).
Each obstacle still decides from its own observation and its neighbours' messages only: the
forward is row by row in what it computes, and only the matrix products are shared. An
obstacle whose observation did not come within ``gather_ms`` is answered on its own when it
comes, and expected again from then on.

It rides through a daemon restart: zenoh reconnects its session to the router and re-declares the
subscriptions, and the worker answers again from the next observation on (a new episode of a
re-created world included). The daemon's coming and going is reported on stderr.

**K > 1: message passing.** Each layer after the first is one communication round. At a decision
step obstacle j computes its layer-1 state from its observation and puts it, once per listener i
(the obstacles whose observations list it: its observation's ``listeners`` ids), on
``envopt/<ns>/<world>/msg/<i>/<j>/<l>`` (receiver, sender, round; a ``message`` frame tagged with
the episode and step: arrays ``hidden`` f32 [hidden] and ``position`` f32 [2], its own centre).
A listener served by the same host gets the same values handed over in the process instead
(they never need to leave it). It then waits for the same round's messages of the neighbours its
observation lists (its ``neighbours`` ids) until the round deadline (``round_ms``). Neighbours
whose message has not come are masked out, as absent neighbours are in training, and counted
(``missing_messages``). It then computes layer l + 1 and so on; the last layer's state gives the
action. The worker subscribes once per obstacle, for the whole run, to the inbox
``envopt/<ns>/<world>/msg/<j>/*/*``, so it hears its neighbours only and no subscription changes
as the obstacles move; a message whose key and body name different senders is refused.
Messages are exchanged only at the steps every obstacle decides at (multiples of
``action_repeat``): an obstacle that decides at another step (its worker joined mid-episode)
decides from its own state alone, without sending or waiting. Its report counts the message
frames that reached it (``messages_received``, before any filtering; ``messages_local`` of them
handed over within the host) and the rounds it took part in (``rounds``).

**Injected faults** (for measuring what they do; off by default): ``drop`` withholds each action
with probability P (seeded by ``fault_seed`` and the obstacle), ``delay_ms`` sends every action
D ms late, without holding up the next decision (:mod:`envopt.decentralized.faults`).
"""

import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, TextIO

import numpy as np
import zenoh

from .. import protocol as P
from ..client import DEFAULT_ENDPOINT, check_endpoint, open_session, payload_bytes, zenoh_config, zenoh_reason
from ..protocol import check_id, worker_token
from .faults import DelayedSender, Faults
from .mailbox import Mailbox

if TYPE_CHECKING:
    from ..policy import PolicyFile

# How often the main loop looks at the stop flag while no observation arrives.
_TICK = 0.05
# Default wait for the neighbours' messages of one communication round.
ROUND_MS = 100
# Default wait, after a step's first observation, for the host's other obstacles' observations.
GATHER_MS = 10
# Observations a host's channel keeps per obstacle between two looks (realtime answers the
# newest; older ones are dropped first).
_RING = 8
# Message publishers unused for this many decision batches are undeclared.
PRUNE_AFTER = 64


class Hold:
    """The decision rule of the centralized evaluation: decide at steps 0, R, 2R, … of an
    episode, hold in between. A worker that joins mid-episode, or misses the step it would have
    decided at, decides at the first step it sees."""

    def __init__(self, repeat: int) -> None:
        self.repeat = max(int(repeat), 1)
        self.episode: int | None = None
        self.decided_at = -1
        self.action: np.ndarray | None = None

    def needs_decision(self, episode: int, step: int) -> bool:
        if self.action is None or episode != self.episode or step < self.decided_at:
            return True
        return step // self.repeat != self.decided_at // self.repeat

    def keep(self, episode: int, step: int, action: np.ndarray) -> None:
        self.episode, self.decided_at, self.action = episode, step, action


class Observation:
    """An obstacle's observation as a host first reads it: the header and the arrays' shapes,
    checked (:func:`protocol.decode_head`), and its bytes. The arrays are decoded when first
    asked for: an obstacle that holds its decision at this step (two steps in three at the
    default hold) needs the step it answers, not the observation; an observation's header costs
    2.3 µs against 6.2 µs for the whole frame, hot."""

    __slots__ = ("_arrays", "_payload", "body", "episode", "step")

    def __init__(self, head: P.Frame, payload: bytes) -> None:
        self.episode, self.step, self.body = head.episode, head.step, head.body
        self._payload = payload
        self._arrays = head.arrays or None

    @property
    def arrays(self) -> "dict[str, np.ndarray]":
        if self._arrays is None:
            self._arrays = P.decode(self._payload).arrays
        return self._arrays


class Inbox:
    """Each obstacle's observation samples since the host last looked, as bytes.

    Two kinds of source fill it. The **bell**, one obstacle's subscription per worker, is a
    callback run in zenoh's thread: it stores the bytes and wakes the host. Every other obstacle
    of a host has a **channel** (a zenoh ring channel, :meth:`attach`) that zenoh's thread fills
    without Python and so without the GIL; the host empties them when it looks. The daemon puts
    a step's observations in obstacle order, so the host's last obstacle (the bell) comes last
    and wakes the host once a step, with the others already in their channels. A callback per
    sample instead took the GIL from the host at every sample: 18 observations and one answer
    took 764 µs a round trip against 518 µs through channels (medians of 3, ratio 0.68–0.71;
    ``bench/receive.py``, two processes on the daemon's router). Should some never come, the host looks
    by itself: every ``gather_s`` while observations flow, and takes what came once none came
    for ``gather_s``."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._pending: dict[int, list[bytes]] = {}
        self._channels: dict[int, zenoh.Handler[zenoh.Sample]] = {}
        self._expected: set[int] = set()
        self._last = 0.0

    def attach(self, j: int, channel: "zenoh.Handler[zenoh.Sample]") -> None:
        """Obstacle ``j``'s samples come through ``channel`` (``try_recv``), emptied when the
        host looks."""
        self._channels[j] = channel

    def put(self, j: int, payload: bytes) -> None:
        """A sample of the bell (or of any obstacle without a channel): stored, and the host is
        woken once all it expects that rings the bell are in."""
        with self._cv:
            got = self._pending.get(j)
            if got is None:
                self._pending[j] = [payload]
            else:
                got.append(payload)
            self._last = time.monotonic()
            if got is None and (self._expected - self._channels.keys()) <= self._pending.keys():
                self._cv.notify()

    def _drain(self, now: float) -> None:
        """Moves what the channels hold into the pending samples (under the lock)."""
        for j, channel in self._channels.items():
            sample = channel.try_recv()
            while sample is not None:
                # Held in the ring since it came: one whose shared-memory buffer was taken back
                # meanwhile (this process stopped) is not read, as if it had not come.
                data = payload_bytes(sample.payload)
                if data is not None:
                    self._pending.setdefault(j, []).append(data)
                self._last = now
                sample = channel.try_recv()

    def take(self, expected: set[int], gather_s: float, tick: float) -> dict[int, list[bytes]]:
        """The samples of each obstacle that sent any, oldest first: once those of ``expected``
        are in, or when none came for ``gather_s`` (the daemon puts a step's observations one
        after the other: 1 000 of them take it tens of ms); {} when none came within ``tick``."""
        with self._cv:
            self._expected = expected
            now = time.monotonic()
            # While observations flow, a host looks every gather_s (none of a step may be missed
            # for longer); else, and a worker of one obstacle (woken by its one sample), every tick.
            flowing = now - self._last < tick
            give_up = now + tick
            while True:
                self._drain(now)
                if self._pending:
                    if expected <= self._pending.keys():
                        break
                    left = self._last + gather_s - now
                    if left <= 0:
                        break
                    self._cv.wait(left)
                else:
                    left = give_up - now
                    if left <= 0:
                        return {}
                    self._cv.wait(min(left, gather_s) if flowing and gather_s > 0 and len(expected) > 1 else left)
                now = time.monotonic()
            out, self._pending = self._pending, {}
            return out


def direct(callback: "Callable[[zenoh.Sample], None]") -> "zenoh.handlers.Callback[zenoh.Sample]":
    """``callback`` run in the zenoh thread that received the sample (``indirect=False``), not in
    a Python thread of its own per subscription: a host of 500 obstacles would otherwise have
    500 threads contending for the GIL at every step (1 000 obstacles in two hosts: the daemon's
    publications took 56 ms a step against 27 ms direct, 5.3 against 7.8 steps/s, one run
    each). The callbacks only store bytes under a lock."""
    return zenoh.handlers.Callback(callback, indirect=False)


def obstacles_text(obstacles: Sequence[int]) -> str:
    """A sorted obstacle list as ``--obstacles`` spells it: ``3``, ``0-99`` (a run) or ``0,2,7``."""
    js = list(obstacles)
    if len(js) == 1:
        return str(js[0])
    return f"{js[0]}-{js[-1]}" if js == list(range(js[0], js[-1] + 1)) else ",".join(map(str, js))


def _counts() -> dict[str, int]:
    keys = ("observations", "decisions", "actions", "refused", "dropped", "missing_messages", "expected_messages", "rounds")
    return dict.fromkeys(keys, 0)


class Worker:
    """Runs ``policy`` for ``obstacles`` (one index, or several: a host) of ``world`` until
    :meth:`stop`."""

    def __init__(
        self,
        policy: "PolicyFile",
        world: str,
        obstacles: int | Sequence[int],
        endpoint: str = DEFAULT_ENDPOINT,
        namespace: str = "default",
        log: TextIO = sys.stderr,
        round_ms: float = ROUND_MS,
        drop: float = 0.0,
        delay_ms: float = 0.0,
        fault_seed: int = 0,
        zenoh_config: str | None = None,
        gather_ms: float = GATHER_MS,
        tile_width: float | None = None,
    ) -> None:
        self.zenoh_file = zenoh_config
        if tile_width is not None:
            policy.in_tiles(tile_width)
        self.policy, self.world = policy, check_id("world", world)
        served = [int(obstacles)] if isinstance(obstacles, (int, np.integer)) else [int(j) for j in obstacles]
        if not served:
            raise ValueError("a worker serves at least one obstacle")
        if min(served) < 0:
            raise ValueError(f"obstacle {min(served)}: must be ≥ 0")
        if len(set(served)) != len(served):
            raise ValueError(f"obstacles {served}: listed twice")
        self.obstacles = sorted(served)
        self.obstacle = self.obstacles[0]
        self.namespace = check_id("namespace", namespace)
        self.endpoint = check_endpoint(endpoint)
        for name, v in (("round_ms", round_ms), ("gather_ms", gather_ms)):
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} {v}: must be ≥ 0")
        self.faults = {j: Faults(drop, delay_ms, fault_seed, j) for j in self.obstacles}
        self.round_s, self.gather_s = float(round_ms) / 1000, float(gather_ms) / 1000
        self.log = log
        self.holds = {j: Hold(policy.action_repeat) for j in self.obstacles}
        self.mailboxes = {j: Mailbox(j, policy.hidden, policy.layers) for j in self.obstacles}
        self._inbox = Inbox()
        self._expected = set(self.obstacles)
        self._stop = threading.Event()
        # The action and message frames' bytes, P.encode's, from a template of the header (~2–3 µs, not ~25).
        self._encode_action = P.ActionEncoder(self.world)
        self._encode_message = P.MessageEncoder(self.world, policy.hidden)
        self.counts = {j: _counts() for j in self.obstacles}
        # Per batch: the time of the decisions, and the number of obstacles in it.
        self.decision_s: list[float] = []
        self.batch_sizes: list[int] = []
        # K > 1: the session, and a declared publisher per (sender, listener, round), kept while it runs.
        self._session: zenoh.Session | None = None
        self._messages: dict[tuple[int, int, int], zenoh.Publisher] = {}
        # The decision batch each publisher was last used in; unused ones are undeclared (prune).
        self._used: dict[tuple[int, int, int], int] = {}
        self._decisions = 0
        self._warned_listeners = False
        # Per communication round: the wait from publishing to the last neighbour's message.
        self.round_s_seen: list[list[float]] = [[] for _ in range(policy.layers - 1)]

    @property
    def label(self) -> str:
        return obstacles_text(self.obstacles)

    def stop(self) -> None:
        self._stop.set()

    def _say(self, text: str) -> None:
        print(f"envopt.worker[{self.world}/{self.label}]: {text}", file=self.log, flush=True)

    def _open(self) -> zenoh.Session | None:
        """A session to the router, retried until it opens or the worker is stopped."""
        conf = zenoh_config(self.endpoint, self.zenoh_file)
        waiting = False
        while not self._stop.is_set():
            try:
                return open_session(conf)
            except zenoh.ZError as e:
                if not waiting:
                    self._say(f"waiting for the daemon at {self.endpoint} ({zenoh_reason(e)})")
                    waiting = True
                self._stop.wait(0.2)
        return None

    def _on_daemon(self, sample: zenoh.Sample) -> None:
        """Reports the daemon's going and coming back (not its first appearance)."""
        gone = sample.kind == zenoh.SampleKind.DELETE
        if gone:
            self._lost = True
            self._say("the daemon went away; waiting for it to come back")
        elif getattr(self, "_lost", False):
            self._lost = False
            self._say("the daemon is back")

    def _declare(self, session: zenoh.Session) -> None:
        """Every obstacle's subscriptions and token (kept referenced: a declaration lives as long
        as its object). The inboxes come before the tokens, so that a launcher that sees a token
        cannot start a round its obstacle misses."""
        ns, world = self.namespace, self.world
        self._declared: list[object] = []
        if self.policy.layers > 1:
            for j in self.obstacles:
                box = self.mailboxes[j]
                self._declared.append(
                    session.declare_subscriber(P.inbox_key(ns, world, j), direct(lambda s, box=box: box.put(s.payload.to_bytes(), str(s.key_expr))))
                )
        bell = self.obstacles[-1]  # the last of a step's observations to come (see Inbox)
        for j in self.obstacles:
            key = P.observation_key(ns, world, j)
            if j == bell:
                self._declared.append(session.declare_subscriber(key, direct(lambda s, j=j: self._inbox.put(j, s.payload.to_bytes()))))
            else:
                sub = session.declare_subscriber(key, zenoh.handlers.RingChannel(_RING))
                self._inbox.attach(j, sub.handler)
                self._declared.append(sub)
        self._declared += [session.liveliness().declare_token(worker_token(ns, world, j)) for j in self.obstacles]
        self._declared.append(session.liveliness().declare_subscriber(P.daemon_token(ns), self._on_daemon, history=True))

    def run(self) -> int:
        session = self._open()
        if session is None:
            return 0
        senders: dict[int, zenoh.Publisher | DelayedSender] = {}
        try:
            self._declare(session)
            self._session = session
            for j in self.obstacles:
                publisher = session.declare_publisher(P.action_key(self.namespace, self.world, j), congestion_control=zenoh.CongestionControl.BLOCK)
                senders[j] = self.faults[j].sender(publisher)
            while not self._stop.is_set():
                samples = self._inbox.take(self._expected, self.gather_s, _TICK)
                if not samples:
                    continue
                pending = self._newest(samples)
                if not pending:
                    continue
                for batch in self._batches(pending):
                    episode, step = batch[0][1].episode, batch[0][1].step
                    for j, action in self._answer(batch):
                        if self.faults[j].withhold():
                            self.counts[j]["dropped"] += 1
                            continue
                        senders[j].put(self._encode_action(episode, step, j, action))
                        self.counts[j]["actions"] += 1
        finally:
            try:
                for s in senders.values():
                    if isinstance(s, DelayedSender):
                        s.close()
                self._declared, self._messages, self._session = [], {}, None
                session.close()
            except zenoh.ZError:
                pass
        return 0

    def _batches(self, pending: "dict[int, Observation]") -> "list[list[tuple[int, Observation]]]":
        """The observations to answer now (each obstacle's newest: realtime answers the newest
        only) by (episode, step), oldest first."""
        # Whoever did not come is not waited for next time, until it comes again.
        self._expected = set(pending)
        steps: dict[tuple[int, int], list[tuple[int, Observation]]] = {}
        for j, f in sorted(pending.items()):
            steps.setdefault((f.episode, f.step), []).append((j, f))
        return [steps[k] for k in sorted(steps)]

    def _newest(self, samples: dict[int, list[bytes]]) -> "dict[int, Observation]":
        """Each obstacle's newest well-formed observation among its samples (realtime answers
        the newest only; there is one sample per obstacle and step in lockstep). The malformed
        ones are refused (counted and logged)."""
        out: dict[int, Observation] = {}
        for j, payloads in samples.items():
            for payload in payloads:
                f = self._observation(j, payload)
                if f is not None:
                    out[j] = f
        return out

    def _observation(self, j: int, payload: bytes) -> "Observation | None":
        try:
            f, shapes = P.decode_head(payload)
            if f.kind != "observation" or f.body.get("obstacle") != j or shapes.get("observation") != (self.policy.width,):
                raise P.DecodeError(f"expected obstacle {j}'s observation of width {self.policy.width}, got {f.kind} {f.body} {shapes.get('observation')}")
        except P.DecodeError as e:
            self.counts[j]["refused"] += 1
            self._say(f"refused a message: {e}")
            return None
        self.counts[j]["observations"] += 1
        return Observation(f, payload)

    def _answer(self, batch: "list[tuple[int, Observation]]") -> list[tuple[int, np.ndarray]]:
        """The actions (f32 [2]) for one step's observations of this worker's obstacles,
        deciding (all at once) for those whose held decision ran out."""
        episode, step = batch[0][1].episode, batch[0][1].step
        deciding = [(j, f) for j, f in batch if self.holds[j].needs_decision(episode, step)]
        if deciding:
            t = time.perf_counter()
            actions = np.asarray(self._decide(episode, step, deciding), dtype=np.float32).reshape(len(deciding), 2)
            self.decision_s.append(time.perf_counter() - t)
            self.batch_sizes.append(len(deciding))
            for (j, _), action in zip(deciding, actions, strict=True):
                self.holds[j].keep(episode, step, action)
                self.counts[j]["decisions"] += 1
        out = []
        for j, _ in batch:
            action = self.holds[j].action
            assert action is not None  # needs_decision is true until the first decision is kept
            out.append((j, action))
        return out

    def _publisher(self, sender: int, to: int, layer: int) -> zenoh.Publisher:
        """The declared publisher of ``…/msg/<to>/<sender>/<layer>``: declared at first use and
        kept while it is used, since an obstacle's listeners are few and mostly the same from step
        to step (:meth:`_prune` undeclares the ones the obstacles moved away from)."""
        key = (sender, to, layer)
        pub = self._messages.get(key)
        if pub is None:
            assert self._session is not None  # set by run() before any observation is answered
            name = P.message_key(self.namespace, self.world, to, sender, layer)
            pub = self._messages[key] = self._session.declare_publisher(name, congestion_control=zenoh.CongestionControl.BLOCK)
        self._used[key] = self._decisions
        return pub

    def _prune(self, unused_for: int = PRUNE_AFTER) -> int:
        """Undeclares the message publishers no decision used in the last ``unused_for``
        decision batches (listeners that moved out of reach); how many."""
        stale = [k for k, used in self._used.items() if self._decisions - used >= unused_for]
        for k in stale:
            pub = self._messages.pop(k)
            del self._used[k]
            try:
                pub.undeclare()
            except zenoh.ZError:
                pass
        return len(stale)

    def _decide(self, episode: int, step: int, batch: "list[tuple[int, Observation]]") -> np.ndarray:
        """The actions [n, 2] of the obstacles in ``batch`` (one step's observations), after K − 1
        rounds with each one's listed neighbours (heard) and its listeners (told)."""
        policy = self.policy
        obs = np.stack([f.arrays["observation"] for _, f in batch])  # decoded now (Observation)
        if policy.layers == 1:
            return policy.head(policy.first_layer(obs))
        h = policy.first_layer(obs)
        own = obs[:, 0:2].astype(np.float64)
        # Everyone decides at multiples of action_repeat; at any other step nobody else sends or waits.
        on_grid = step % policy.action_repeat == 0
        js = [j for j, _ in batch]
        listed: list[list[int]] = []
        told: list[list[int]] = []
        self._decisions += 1
        if self._decisions % PRUNE_AFTER == 0:
            self._prune()
        for j, f in batch:
            ids = f.arrays.get("neighbours", np.zeros(0, np.uint32))
            listeners = f.arrays.get("listeners", None)
            if listeners is None:
                if not self._warned_listeners:
                    self._warned_listeners = True
                    self._say("the observations carry no listeners (a daemon older than this worker): no round messages are sent, neighbours are masked")
                listeners = np.zeros(0, np.uint32)
            listed.append(sorted({int(k) for k in ids if k != P.NO_NEIGHBOUR and k != j}) if on_grid else [])
            told.append([int(i) for i in listeners if i != j] if on_grid else [])
        for j in js:
            self.mailboxes[j].forget_old()
        positions = obs[:, 0:2].astype(np.float32)
        for layer in range(1, policy.layers):
            hidden = h.astype(np.float32)
            for b, j in enumerate(js):
                payload = None
                for i in told[b]:
                    box = self.mailboxes.get(i)
                    if box is not None:
                        box.deliver((episode, step, layer), j, hidden[b], positions[b])
                        continue
                    if payload is None:
                        payload = self._encode_message(episode, step, j, layer, hidden[b], positions[b])
                    self._publisher(j, i, layer).put(payload)
                self.counts[j]["rounds"] += int(on_grid)
            start = time.monotonic()
            width = max(max((len(x) for x in listed), default=0), 1)
            hj = np.zeros((len(js), width, policy.hidden))
            offsets = np.zeros((len(js), width, 2))
            mask = np.zeros((len(js), width))
            for b, j in enumerate(js):
                got = self.mailboxes[j].wait((episode, step, layer), set(listed[b]), start + self.round_s)
                counts = self.counts[j]
                counts["expected_messages"] += len(listed[b])
                counts["missing_messages"] += len(listed[b]) - len(got)
                for slot, k in enumerate(sorted(got)):
                    hj[b, slot], offsets[b, slot], mask[b, slot] = got[k][0], got[k][1].astype(np.float64) - own[b], 1.0
            self.round_s_seen[layer - 1].append(time.monotonic() - start)
            h = policy.layer(layer, h, hj, offsets, mask)
        return policy.head(h)

    def report(self) -> list[dict]:
        """One row per obstacle: its counts, and the host's decision and round times."""

        def p50_us(xs: Sequence[float]) -> float | None:
            xs = sorted(xs)
            return xs[len(xs) // 2] * 1e6 if xs else None

        shared = {
            "decision_us_p50": p50_us(self.decision_s),
            "round_us_p50": [p50_us(r) for r in self.round_s_seen],
            "host_obstacles": len(self.obstacles),
            "batch_p50": int(np.median(self.batch_sizes)) if self.batch_sizes else None,
        }
        return [
            {
                "worker": j,
                "world": self.world,
                **self.counts[j],
                "messages_received": self.mailboxes[j].received,
                "messages_local": self.mailboxes[j].local,
                "refused_messages": self.mailboxes[j].refused,
                **shared,
            }
            for j in self.obstacles
        ]
