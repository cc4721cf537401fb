"""The neighbours' messages of a worker's communication rounds (K > 1): filled by the subscriber's
thread, waited on by the worker's (see :mod:`envopt.decentralized.worker`)."""

import threading
import time
from collections import deque

import numpy as np

from .. import protocol as P

# Messages older than this (wall clock) are forgotten.
_KEEP_S = 5.0


class Mailbox:
    """The neighbours' messages, by (episode, step, layer) and sender, filled by the subscriber's
    thread and waited on by the worker's."""

    def __init__(self, me: int, hidden: int, layers: int) -> None:
        self.me, self.hidden, self.layers = me, hidden, layers
        self._cv = threading.Condition()
        self._got: dict[tuple[int, int, int], dict[int, tuple[np.ndarray, np.ndarray]]] = {}
        # Each round's first message's arrival, oldest first (forget_old pops from the front: a
        # scan of every round of the last 5 s, at each decision, cost a host of 9 obstacles at
        # 300 steps/s 6 % of its time).
        self._when: deque[tuple[float, tuple[int, int, int]]] = deque()
        self._awaited: tuple[tuple[int, int, int], set[int]] | None = None
        # Every message frame that reached the subscriber, before any check (the traffic).
        self.received = 0
        self.refused = 0
        # Of those, the ones handed over by an obstacle of the same host (:meth:`deliver`).
        self.local = 0

    def put(self, payload: bytes, key_expr: str | None = None) -> None:
        """One message frame; with ``key_expr`` (``…/msg/<to>/<from>/<layer>``), refused unless it
        names this worker as receiver and the body's sender and round."""
        with self._cv:  # the subscriber's thread and the host's (deliver) both count
            self.received += 1
        try:
            f = P.decode(payload)
            sender, layer = int(f.body["obstacle"]), int(f.body["layer"])
            h, pos = f.arrays["hidden"], f.arrays["position"]
            if f.kind != "message" or h.shape != (self.hidden,) or pos.shape != (2,) or not 1 <= layer < self.layers:
                raise ValueError(f"{f.kind} {f.body} hidden {h.shape} position {pos.shape}")
            if key_expr is not None and key_expr.split("/")[-3:] != [str(self.me), str(sender), str(layer)]:
                raise ValueError(f"key {key_expr} names another receiver, sender or round than the body {f.body}")
            if not (np.isfinite(h).all() and np.isfinite(pos).all()):
                raise ValueError("non-finite values")
        except (P.DecodeError, KeyError, TypeError, ValueError):
            self.refused += 1
            return
        if sender == self.me:
            return
        self._store((f.episode, f.step, layer), sender, h, pos)

    def deliver(self, key: tuple[int, int, int], sender: int, hidden: np.ndarray, position: np.ndarray) -> None:
        """A message of an obstacle of the same host, handed over in the process: the values
        it would have put on the wire (float32), for ``key`` = (episode, step, layer)."""
        with self._cv:
            self.received += 1
            self.local += 1
        if sender != self.me:
            self._store(key, sender, hidden, position)

    def _store(self, key: tuple[int, int, int], sender: int, h: np.ndarray, pos: np.ndarray) -> None:
        with self._cv:
            got = self._got.get(key)
            if got is None:
                got = self._got[key] = {}
                self._when.append((time.monotonic(), key))
            got[sender] = (h, pos)
            # Wake the waiter once, when what it waits for is complete (each wake-up costs a
            # context switch and the GIL's hand-over; on 2 cores with many workers that adds up).
            if self._awaited is not None and self._awaited[0] == key and self._awaited[1] <= got.keys():
                self._cv.notify_all()

    def wait(self, key: tuple[int, int, int], senders: set[int], deadline: float) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """The messages of ``senders`` for ``key`` that came before ``deadline`` (monotonic)."""
        with self._cv:
            self._awaited = (key, senders)
            while not senders <= self._got.get(key, {}).keys():
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cv.wait(left)
            self._awaited = None
            got = self._got.get(key, {})
            return {k: got[k] for k in senders if k in got}

    def forget_old(self) -> None:
        cut = time.monotonic() - _KEEP_S
        with self._cv:
            while self._when and self._when[0][0] < cut:
                del self._got[self._when.popleft()[1]]
