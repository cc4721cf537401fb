"""Injected faults of a worker, for measuring what they do (off by default): ``--drop P`` withholds
each action with probability P (seeded by ``--fault-seed`` and the obstacle), ``--delay-ms D``
sends every action D ms late, from a thread of its own, without holding up the next decision."""

import collections
import threading
import time

import numpy as np
import zenoh


class Faults:
    """A worker's ``drop`` probability and ``delay_ms``; ValueError for values out of range."""

    def __init__(self, drop: float, delay_ms: float, seed: int, obstacle: int) -> None:
        if not 0.0 <= drop <= 1.0:
            raise ValueError(f"drop {drop}: a probability in [0, 1]")
        if not (np.isfinite(delay_ms) and delay_ms >= 0):
            raise ValueError(f"delay_ms {delay_ms}: must be ≥ 0")
        self.drop, self.delay_s = float(drop), float(delay_ms) / 1000
        self._rng = np.random.default_rng([int(seed), int(obstacle)])

    def withhold(self) -> bool:
        """Whether to drop the action about to be sent (one draw per action, only when dropping)."""
        return self.drop > 0 and self._rng.random() < self.drop

    def sender(self, publisher: zenoh.Publisher) -> "zenoh.Publisher | DelayedSender":
        """What actions are put on: ``publisher`` itself, or a :class:`DelayedSender` over it."""
        return DelayedSender(publisher, self.delay_s) if self.delay_s > 0 else publisher


class DelayedSender:
    """Puts payloads on a publisher ``delay`` seconds after they were handed over, in order, from
    its own thread (so that the delay holds up no decision)."""

    def __init__(self, publisher: zenoh.Publisher, delay: float) -> None:
        self.publisher, self.delay = publisher, delay
        self._queue: collections.deque = collections.deque()
        self._cv = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def put(self, payload: bytes) -> None:
        with self._cv:
            self._queue.append((time.monotonic() + self.delay, payload))
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._queue and not self._closed:
                    self._cv.wait()
                if self._closed:
                    return
                due, payload = self._queue[0]
                left = due - time.monotonic()
                if left > 0:
                    self._cv.wait(left)
                    continue
                self._queue.popleft()
            try:
                self.publisher.put(payload)
            except zenoh.ZError:
                pass

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify()
        self._thread.join(1.0)
