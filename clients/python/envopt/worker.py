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

import numpy as np
import zenoh

from . import protocol as P
from .client import DEFAULT_ENDPOINT, check_endpoint, zenoh_config, zenoh_reason

# How often the main loop looks at the stop flag while no observation arrives.
_TICK = 0.05


def worker_token(ns: str, world: str, obstacle: int) -> str:
    return f"envopt/{ns}/{world}/worker/{obstacle}"


def _check_id(what: str, value: str) -> str:
    ok = 1 <= len(value) <= 64 and all(c.isascii() and (c.isalnum() or c in "-_.") for c in value)
    if not ok or value in ("ctl", "daemon"):
        raise ValueError(f"{what} {value!r}: 1-64 ASCII letters, digits, '-', '_' or '.', not 'ctl' or 'daemon'")
    return value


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

    def __init__(self, policy, world: str, obstacle: int, endpoint: str = DEFAULT_ENDPOINT, namespace: str = "default", log=sys.stderr) -> None:
        if policy.layers != 1:
            raise ValueError(f"the policy has {policy.layers} GNN layers; this worker runs 1-layer policies (an obstacle decides from its own observation)")
        self.policy, self.world, self.obstacle = policy, _check_id("world", world), int(obstacle)
        self.namespace = _check_id("namespace", namespace)
        self.endpoint = check_endpoint(endpoint)
        if self.obstacle < 0:
            raise ValueError(f"obstacle {obstacle}: must be ≥ 0")
        self.log = log
        self.hold = Hold(policy.action_repeat)
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._stop = threading.Event()
        self.counts = {"observations": 0, "decisions": 0, "actions": 0, "refused": 0}
        self.decision_s: list[float] = []

    def stop(self) -> None:
        self._stop.set()

    def _say(self, text: str) -> None:
        print(f"envopt.worker[{self.world}/{self.obstacle}]: {text}", file=self.log, flush=True)

    def _open(self) -> zenoh.Session | None:
        """A session to the router, retried until it opens or the worker is stopped."""
        conf = zenoh_config(self.endpoint)
        waiting = False
        while not self._stop.is_set():
            try:
                return zenoh.open(conf)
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
        try:
            # Kept referenced: a declaration lives as long as its object.
            self._declared = [
                session.declare_subscriber(P.observation_key(ns, world, j), lambda s: self._inbox.put(s.payload.to_bytes())),
                session.liveliness().declare_token(worker_token(ns, world, j)),
                session.liveliness().declare_subscriber(P.daemon_token(ns), self._on_daemon, history=True),
            ]
            publisher = session.declare_publisher(act_key, congestion_control=zenoh.CongestionControl.BLOCK)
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
                if frame is not None:
                    publisher.put(P.encode(frame))
                    self.counts["actions"] += 1
        finally:
            try:
                self._declared = []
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
        except (P.DecodeError, KeyError) as e:
            self.counts["refused"] += 1
            self._say(f"refused a message: {e}")
            return None
        self.counts["observations"] += 1
        if self.hold.needs_decision(f.episode, f.step):
            t = time.perf_counter()
            action = np.asarray(self.policy.act_local(obs), dtype=np.float32).reshape(2)
            self.decision_s.append(time.perf_counter() - t)
            self.hold.keep(f.episode, f.step, action)
            self.counts["decisions"] += 1
        return P.Frame(self.world, f.episode, f.step, {"kind": "action", "obstacle": self.obstacle}, {"action": self.hold.action})

    def report(self) -> dict:
        d = sorted(self.decision_s)
        p50 = d[len(d) // 2] * 1e6 if d else None
        return {"worker": self.obstacle, "world": self.world, **self.counts, "decision_us_p50": p50}


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m envopt.worker", description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", required=True, help="policy file from python -m envopt.export")
    p.add_argument("--world", required=True)
    p.add_argument("--obstacle", type=int, required=True)
    p.add_argument("--endpoint", default=DEFAULT_ENDPOINT)
    p.add_argument("--namespace", default="default")
    a = p.parse_args(argv)
    from .policy import PolicyFile

    try:
        worker = Worker(PolicyFile.load(a.policy), a.world, a.obstacle, a.endpoint, a.namespace)
    except (ValueError, FileNotFoundError, OSError) as e:
        print(f"envopt.worker: {e}", file=sys.stderr)
        return 2
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: worker.stop())
    try:
        status = worker.run()
    except zenoh.ZError as e:
        print(f"envopt.worker: {zenoh_reason(e)}", file=sys.stderr)
        status = 1
    print(json.dumps(worker.report()), flush=True)
    return status


def run_in_process(policy_path: str, world: str, obstacle: int, endpoint: str, namespace: str, reports=None) -> None:
    """Entry point of a worker started by ``multiprocessing`` (the launcher's spawn context):
    the command line's behaviour, SIGTERM included, with the closing report put on ``reports``
    (a multiprocessing queue) instead of stdout."""
    from .policy import PolicyFile

    worker = Worker(PolicyFile.load(policy_path), world, obstacle, endpoint, namespace)
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: worker.stop())
    status = worker.run()
    if reports is not None:
        reports.put(worker.report())
    sys.exit(status)


if __name__ == "__main__":
    sys.exit(main())
