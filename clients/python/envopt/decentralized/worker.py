"""One obstacle's policy as its own process: numpy and zenoh only (no torch).

    python -m envopt.worker --policy FILE --world W --obstacle J [--endpoint EP] [--namespace NS]

The worker opens its own zenoh session, subscribes to its obstacle's observation key
(``envopt/<ns>/<world>/obs/<j>``) and nothing else of the world's, and answers every observation
on ``envopt/<ns>/<world>/act/<j>``, tagged with the episode and step it answers. A decision is
held for the policy's ``action_repeat`` steps, counted from the episode's first step, as the
centralized evaluation holds it. While it runs it declares the liveliness token
``envopt/<ns>/<world>/worker/<j>``.

It rides through a daemon restart: zenoh reconnects its session to the router and re-declares the
subscription, and the worker answers again from the next observation on (a new episode of a
re-created world included). The daemon's coming and going is reported on stderr. SIGTERM or
SIGINT ends it within a second with exit status 0, after one JSON line on stdout with its
counts (observations, decisions, actions sent, decision time).

**K > 1: message passing.** Each layer after the first is one communication round. At a decision
step the worker computes its layer-1 state from its observation and puts it, once per listener i
(the obstacles whose observations list it: its observation's ``listeners`` ids), on
``envopt/<ns>/<world>/msg/<i>/<j>/<l>`` (receiver, sender, round; a ``message`` frame tagged with
the episode and step: arrays ``hidden`` f32 [hidden] and ``position`` f32 [2], its own centre).
It then waits for the same round's messages of the neighbours its observation lists (its
``neighbours`` ids) until the round deadline (``--round-ms``). Neighbours whose message has not
come are masked out, as absent neighbours are in training, and counted (``missing_messages``). It
then computes layer l + 1 and so on; the last layer's state gives the action. The worker
subscribes once, for the whole run, to its inbox ``envopt/<ns>/<world>/msg/<j>/*/*``, so it hears
its neighbours only and no subscription changes as the obstacles move; a message whose key and
body name different senders is refused. Messages are exchanged only at the steps every worker
decides at (multiples of ``action_repeat``): a worker that decides at another step (it joined
mid-episode) decides from its own state alone, without sending or waiting. Its report counts
the message frames that reached it (``messages_received``, before any filtering) and the rounds
it took part in (``rounds``).

**Injected faults** (for measuring what they do; off by default): ``--drop P`` withholds each
action with probability P (seeded by ``--fault-seed``), ``--delay-ms D`` sends every action D ms
late, without holding up the next decision (:mod:`envopt.decentralized.faults`).

Exit status 2 for bad arguments or an unreadable policy file; 1 for anything else.
"""

import argparse
import json
import queue
import signal
import sys
import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, TextIO

import numpy as np
import zenoh

from .. import connection
from .. import protocol as P
from ..client import DEFAULT_ENDPOINT, check_endpoint, open_session, zenoh_config, zenoh_reason
from ..errors import EnvOptError
from ..protocol import check_id, claim_token, worker_token
from .faults import DelayedSender, Faults
from .mailbox import Mailbox

if TYPE_CHECKING:
    import multiprocessing.queues

    from ..client import Client
    from ..policy import PolicyFile

# How often the main loop looks at the stop flag while no observation arrives.
_TICK = 0.05
# Default wait for the neighbours' messages of one communication round.
ROUND_MS = 100


def _indices(session: zenoh.Session, key: str, position: int) -> list[tuple[int, str]]:
    """(obstacle, rest) of the liveliness tokens matching ``key``: the obstacle index at
    ``position`` of the key's chunks, the chunk after it (a claimant's zid) as ``rest``."""
    out = []
    for r in session.liveliness().get(key, timeout=2.0):
        if r.ok is None:
            continue
        chunks = str(r.ok.key_expr).split("/")
        try:
            out.append((int(chunks[position]), chunks[position + 1] if len(chunks) > position + 1 else ""))
        except (ValueError, IndexError):
            continue
    return out


def claim_obstacle(
    endpoint: str, namespace: str, world: str, timeout: float = 120.0, log: TextIO = sys.stderr, zenoh_config: str | None = None
) -> "tuple[int, Client]":
    """``--obstacle auto``: waits for ``world``, then claims the lowest obstacle that no worker
    serves and no other claimant holds; returns ``(obstacle, client)``. The claim is a
    liveliness token ``envopt/<ns>/<world>/claim/<j>/<zid>`` of the returned client's session,
    held until that client is closed; when several claim the same obstacle at once, the lowest
    zid keeps it and the others try the next one. Raises ``TimeoutError`` when the world does
    not appear, or has no free obstacle, within ``timeout`` seconds."""
    from ..client import Client

    deadline = time.monotonic() + timeout
    client = Client(endpoint, namespace, connect_timeout=timeout, zenoh_config=zenoh_config, owner=False)
    try:
        while True:
            try:
                obstacles = int(client.spec(world)["obstacles"])
                break
            except EnvOptError:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"world {world!r} did not appear within {timeout} s") from None
                time.sleep(0.2)
        session = client.open_session
        zid = str(session.zid())
        rng = np.random.default_rng()
        while True:
            served = {j for j, _ in _indices(session, worker_token(namespace, world, "*"), 4)}
            held = {j for j, z in _indices(session, claim_token(namespace, world, "*", "*"), 4) if z != zid}
            free = [j for j in range(obstacles) if j not in served | held]
            if free:
                j = free[0]
                token = session.liveliness().declare_token(claim_token(namespace, world, j, zid))
                time.sleep(0.3)  # long enough for a rival's claim of the same obstacle to be seen
                rivals = sorted(z for k, z in _indices(session, claim_token(namespace, world, j, "*"), 4) if k == j)
                if rivals and rivals[0] == zid:
                    client.hold(token)  # the claim lives as long as the client
                    print(f"envopt.worker[{world}/auto]: claimed obstacle {j} of {obstacles}", file=log, flush=True)
                    return j, client
                token.undeclare()
                time.sleep(float(rng.uniform(0.05, 0.3)))
                continue
            if time.monotonic() > deadline:
                raise TimeoutError(f"world {world!r}: all {obstacles} obstacles are served or claimed")
            time.sleep(0.5)
    except BaseException:
        client.close()
        raise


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


class Worker:
    """Runs ``policy`` for obstacle ``obstacle`` of ``world`` until :meth:`stop`."""

    def __init__(
        self,
        policy: "PolicyFile",
        world: str,
        obstacle: int,
        endpoint: str = DEFAULT_ENDPOINT,
        namespace: str = "default",
        log: TextIO = sys.stderr,
        round_ms: float = ROUND_MS,
        drop: float = 0.0,
        delay_ms: float = 0.0,
        fault_seed: int = 0,
        zenoh_config: str | None = None,
    ) -> None:
        self.zenoh_file = zenoh_config
        self.policy, self.world, self.obstacle = policy, check_id("world", world), int(obstacle)
        self.namespace = check_id("namespace", namespace)
        self.endpoint = check_endpoint(endpoint)
        if self.obstacle < 0:
            raise ValueError(f"obstacle {obstacle}: must be ≥ 0")
        if not (np.isfinite(round_ms) and round_ms >= 0):
            raise ValueError(f"round_ms {round_ms}: must be ≥ 0")
        self.faults = Faults(drop, delay_ms, fault_seed, self.obstacle)
        self.round_s = float(round_ms) / 1000
        self.log = log
        self.hold = Hold(policy.action_repeat)
        self.mailbox = Mailbox(self.obstacle, policy.hidden, policy.layers)
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._stop = threading.Event()
        self.counts = {
            "observations": 0,
            "decisions": 0,
            "actions": 0,
            "refused": 0,
            "dropped": 0,
            "missing_messages": 0,
            "expected_messages": 0,
            "rounds": 0,
        }
        self.decision_s: list[float] = []
        # K > 1: the session, and a declared publisher per (listener, round), kept while it runs.
        self._session: zenoh.Session | None = None
        self._messages: dict[tuple[int, int], zenoh.Publisher] = {}
        # Per communication round: the wait from publishing to the last neighbour's message.
        self.round_s_seen: list[list[float]] = [[] for _ in range(policy.layers - 1)]

    def stop(self) -> None:
        self._stop.set()

    def _say(self, text: str) -> None:
        print(f"envopt.worker[{self.world}/{self.obstacle}]: {text}", file=self.log, flush=True)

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

    def run(self) -> int:
        session = self._open()
        if session is None:
            return 0
        ns, world, j = self.namespace, self.world, self.obstacle
        act_key = P.action_key(ns, world, j)
        sender = None
        try:
            # Kept referenced: a declaration lives as long as its object. The inbox comes before
            # the token, so that a launcher that sees the token cannot start a round it misses.
            self._declared: list[object] = []
            if self.policy.layers > 1:
                self._declared.append(session.declare_subscriber(P.inbox_key(ns, world, j), lambda s: self.mailbox.put(s.payload.to_bytes(), str(s.key_expr))))
            self._declared += [
                session.declare_subscriber(P.observation_key(ns, world, j), lambda s: self._inbox.put(s.payload.to_bytes())),
                session.liveliness().declare_token(worker_token(ns, world, j)),
                session.liveliness().declare_subscriber(P.daemon_token(ns), self._on_daemon, history=True),
            ]
            self._session = session
            publisher = session.declare_publisher(act_key, congestion_control=zenoh.CongestionControl.BLOCK)
            sender = self.faults.sender(publisher)
            while not self._stop.is_set():
                try:
                    payload = self._inbox.get(timeout=_TICK)
                except queue.Empty:
                    continue
                # Realtime: answer the newest observation only.
                while True:
                    try:
                        payload = self._inbox.get_nowait()
                    except queue.Empty:
                        break
                frame = self._answer(payload)
                if frame is None:
                    continue
                if self.faults.withhold():
                    self.counts["dropped"] += 1
                    continue
                sender.put(P.encode(frame))
                self.counts["actions"] += 1
        finally:
            try:
                if isinstance(sender, DelayedSender):
                    sender.close()
                self._declared, self._messages, self._session = [], {}, None
                session.close()
            except zenoh.ZError:
                pass
        return 0

    def _answer(self, payload: bytes) -> P.Frame | None:
        """The action frame for one observation message, or None (refused: logged)."""
        try:
            f = P.decode(payload)
            obs = f.arrays["observation"]
            if f.kind != "observation" or f.body.get("obstacle") != self.obstacle or obs.shape != (self.policy.width,):
                raise P.DecodeError(f"expected obstacle {self.obstacle}'s observation of width {self.policy.width}, got {f.kind} {f.body} {obs.shape}")
            ids = f.arrays.get("neighbours", np.zeros(0, np.uint32))
            listeners = f.arrays.get("listeners", np.zeros(0, np.uint32))
        except (P.DecodeError, KeyError) as e:
            self.counts["refused"] += 1
            self._say(f"refused a message: {e}")
            return None
        self.counts["observations"] += 1
        if self.hold.needs_decision(f.episode, f.step):
            t = time.perf_counter()
            action = np.asarray(self._decide(f.episode, f.step, obs, ids, listeners), dtype=np.float32).reshape(2)
            self.decision_s.append(time.perf_counter() - t)
            self.hold.keep(f.episode, f.step, action)
            self.counts["decisions"] += 1
        action = self.hold.action
        assert action is not None  # needs_decision is true until the first decision is kept
        return P.Frame(self.world, f.episode, f.step, {"kind": "action", "obstacle": self.obstacle}, {"action": action})

    def _publisher(self, to: int, layer: int) -> zenoh.Publisher:
        """The declared publisher of ``…/msg/<to>/<me>/<layer>``: declared at first use and kept,
        since an obstacle's listeners are few and mostly the same from step to step."""
        pub = self._messages.get((to, layer))
        if pub is None:
            assert self._session is not None  # set by run() before any observation is answered
            key = P.message_key(self.namespace, self.world, to, self.obstacle, layer)
            pub = self._messages[(to, layer)] = self._session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        return pub

    def _decide(self, episode: int, step: int, obs: np.ndarray, ids: np.ndarray, listeners: np.ndarray) -> np.ndarray:
        """The action from the observation, after K − 1 rounds with the listed neighbours (heard)
        and the listeners (told)."""
        policy = self.policy
        if policy.layers == 1:
            return policy.act_local(obs)
        h = policy.first_layer(obs)
        own = np.asarray(obs[0:2], dtype=np.float64)
        # Everyone decides at multiples of action_repeat; at any other step nobody else sends or waits.
        on_grid = step % policy.action_repeat == 0
        listed = {int(k) for k in ids if k != P.NO_NEIGHBOUR and k != self.obstacle} if on_grid else set()
        told = [int(i) for i in listeners if i != self.obstacle] if on_grid else []
        self.mailbox.forget_old()
        for layer in range(1, policy.layers):
            body = {"kind": "message", "obstacle": self.obstacle, "layer": layer}
            payload = P.encode(P.Frame(self.world, episode, step, body, {"hidden": h.astype(np.float32), "position": np.asarray(obs[0:2], np.float32)}))
            for i in told:
                self._publisher(i, layer).put(payload)
            self.counts["rounds"] += int(on_grid)
            start = time.monotonic()
            got = self.mailbox.wait((episode, step, layer), listed, start + self.round_s)
            self.round_s_seen[layer - 1].append(time.monotonic() - start)
            self.counts["expected_messages"] += len(listed)
            self.counts["missing_messages"] += len(listed) - len(got)
            if got:
                senders = sorted(got)
                hj = np.stack([got[k][0] for k in senders]).astype(np.float64)
                offsets = np.stack([got[k][1] for k in senders]).astype(np.float64) - own
                h = policy.layer(layer, h, hj, offsets, np.ones(len(senders)))
            else:
                h = policy.layer(layer, h, np.zeros((1, policy.hidden)), np.zeros((1, 2)), np.zeros(1))
        return policy.head(h)

    def report(self) -> dict:
        def p50_us(xs: Sequence[float]) -> float | None:
            xs = sorted(xs)
            return xs[len(xs) // 2] * 1e6 if xs else None

        return {
            "worker": self.obstacle,
            "world": self.world,
            **self.counts,
            "messages_received": self.mailbox.received,
            "refused_messages": self.mailbox.refused,
            "decision_us_p50": p50_us(self.decision_s),
            "round_us_p50": [p50_us(r) for r in self.round_s_seen],
        }


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m envopt.worker", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--policy", required=True, help="policy file from python -m envopt.export")
    p.add_argument("--world", required=True)
    p.add_argument("--obstacle", required=True, help="the obstacle's index, or auto: the lowest one no other worker serves or claims (for replicas)")
    connection.add_arguments(p, zenoh_config=True)
    p.add_argument("--round-ms", type=float, default=ROUND_MS, help=f"K > 1: wait this long for the neighbours' messages of a round (default {ROUND_MS})")
    p.add_argument("--drop", type=float, default=0.0, help="fault injection: withhold each action with this probability")
    p.add_argument("--delay-ms", type=float, default=0.0, help="fault injection: send every action this much later")
    p.add_argument("--fault-seed", type=int, default=0, help="seed of the --drop draws")
    a = p.parse_args(argv)
    from ..policy import PolicyFile

    claim = None
    try:
        policy = PolicyFile.load(a.policy)
        if a.obstacle == "auto":
            obstacle, claim = claim_obstacle(a.endpoint, a.namespace, check_id("world", a.world), zenoh_config=a.zenoh_config)
        else:
            try:
                obstacle = int(a.obstacle)
            except ValueError:
                raise ValueError(f"--obstacle {a.obstacle!r}: an index ≥ 0 or auto") from None
        worker = Worker(
            policy,
            a.world,
            obstacle,
            a.endpoint,
            a.namespace,
            round_ms=a.round_ms,
            drop=a.drop,
            delay_ms=a.delay_ms,
            fault_seed=a.fault_seed,
            zenoh_config=a.zenoh_config,
        )
    except (ValueError, FileNotFoundError, OSError) as e:
        print(f"envopt.worker: {e}", file=sys.stderr)
        if claim is not None:
            claim.close()
        return 2
    except (TimeoutError, EnvOptError) as e:
        print(f"envopt.worker: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: worker.stop())
    try:
        status = worker.run()
    except zenoh.ZError as e:
        print(f"envopt.worker: {zenoh_reason(e)}", file=sys.stderr)
        status = 1
    finally:
        if claim is not None:
            claim.close()
    print(json.dumps(worker.report()), flush=True)
    return status


def run_in_process(
    policy_path: str,
    world: str,
    obstacle: int,
    endpoint: str,
    namespace: str,
    reports: "multiprocessing.queues.Queue[dict] | None" = None,
    options: dict | None = None,
) -> None:
    """Entry point of a worker started by ``multiprocessing`` (the launcher's spawn context):
    the command line's behaviour, SIGTERM included, with the closing report put on ``reports``
    (a multiprocessing queue) instead of stdout. ``options``: the :class:`Worker` keywords
    ``round_ms``, ``drop``, ``delay_ms``, ``fault_seed``."""
    from ..policy import PolicyFile

    worker = Worker(PolicyFile.load(policy_path), world, obstacle, endpoint, namespace, **(options or {}))
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: worker.stop())
    status = worker.run()
    if reports is not None:
        reports.put(worker.report())
    sys.exit(status)


if __name__ == "__main__":
    sys.exit(main())
