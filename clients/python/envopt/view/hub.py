"""The live view's hub: what the pages are shown (every world's latest state, trail, bounds and
last episode), fed by zenoh's callbacks and the poller, sent to the pages by :meth:`Hub.tick`.

No zenoh session, no HTTP here: samples come in through :meth:`Hub.on_state`,
:meth:`Hub.on_episode` and :meth:`Hub.on_daemon`, pages take their messages from the queues
:meth:`Hub.subscribe` hands out. Tested alone in ``clients/python/tests/test_view_hub.py``.
"""

import json
import queue
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import zenoh

from .. import protocol as P
from ..errors import EnvOptError
from ..state import WorldState

Message = dict[str, Any]  # one JSON object sent to the pages (a world, an episode, a snapshot)
Pending = bytes | P.Frame | Message  # a world's latest state not yet sent: pushed, polled, or resent

_DELETE = zenoh.SampleKind.DELETE
TRAIL = 60  # points of each agent's trail, one per frame sent
MAX_CLIENTS = 32  # pages streaming at once
MAX_BACKLOG = 64  # frames queued for one page; beyond, it is disconnected (its browser reconnects)
SILENT_S = 1.0  # a world with no state pushed for this long is polled
POLL_BATCH = 32  # worlds asked for their spec or state in one round
GONE_S = 3.0  # a world missing from the list and silent this long is removed


def _world_of(key: zenoh.KeyExpr | str) -> str:
    """The world of ``envopt/<ns>/<world>/<kind>``, or "" for any other key."""
    parts = str(key).split("/")
    return parts[2] if len(parts) >= 4 else ""


def _rounded(a: np.ndarray) -> list[list[float]]:
    return np.round(np.nan_to_num(a.astype(np.float64), nan=0.0, posinf=0.0, neginf=0.0), 3).tolist()


class Hub:
    """What the pages are shown: every world's latest state, trail, bounds and last episode.

    zenoh's callbacks only store the latest payload of a world (:meth:`on_state`); the
    broadcaster (:meth:`tick`, ``fps`` times a second) decodes what changed and sends one
    message to every page. A page that connects gets a snapshot first, under the same lock as
    the ticks, so it misses nothing and sees nothing twice."""

    def __init__(self, namespace: str, endpoint: str) -> None:
        self.namespace, self.endpoint = namespace, endpoint
        self._lock = threading.Lock()
        self._raw: dict[str, Pending] = {}  # world -> latest state not yet sent
        self._last: dict[str, Message] = {}  # world -> the last message sent (no trails)
        self._trails: dict[str, list[list[list[float]]]] = {}  # world -> each agent's recent (x, y)
        self._bounds: dict[str, list[float] | None] = {}  # absent: not asked yet; None: unknown
        self._episodes: dict[str, Message] = {}  # world -> its last episode message
        self._spl: dict[str, tuple[int, float]] = {}  # world -> (episodes seen, SPL sum)
        self._pending_episodes: list[Message] = []
        self._removed: list[str] = []
        self._pushed: dict[str, float] = {}  # world -> when its last state was pushed
        self._listed: set[str] = set()
        self._clients: set[queue.Queue[bytes | None]] = set()  # None: the page's stream ends
        self._daemon: bool | None = None
        self._daemon_changed = False
        self.error: str | None = None
        # States the daemon pushed, states asked for (silent worlds), episode summaries, messages sent.
        self.counts: dict[str, int] = {"streamed": 0, "polled": 0, "episodes": 0, "frames_sent": 0}

    # -- zenoh's threads: store, nothing more --------------------------------------------------

    def on_state(self, sample: zenoh.Sample) -> None:
        try:
            world = _world_of(sample.key_expr)
            payload = sample.payload.to_bytes()
        except Exception:  # noqa: BLE001 (a callback must not raise into zenoh)
            return
        if world:
            with self._lock:
                self._raw[world] = payload
                self._pushed[world] = time.monotonic()
                self.counts["streamed"] += 1

    def on_episode(self, sample: zenoh.Sample) -> None:
        try:
            world = _world_of(sample.key_expr)
            f = P.decode(sample.payload.to_bytes())
            summary = dict(f.body.get("summary") or {})
        except Exception:  # noqa: BLE001
            return
        if not world or f.kind != "episode":
            return
        with self._lock:
            n, total = self._spl.get(world, (0, 0.0))
            spl = summary.get("spl")
            if isinstance(spl, int | float):
                n, total = n + 1, total + float(spl)
                self._spl[world] = (n, total)
            msg = {"world": world, "episode": int(f.episode), "step": int(f.step), "summary": summary, "seen": n, "spl_mean": total / n if n else None}
            self._episodes[world] = msg
            self._pending_episodes.append(msg)
            self.counts["episodes"] += 1

    def on_daemon(self, sample: zenoh.Sample) -> None:
        try:
            up = sample.kind != _DELETE
        except Exception:  # noqa: BLE001
            return
        with self._lock:
            self._daemon_changed = self._daemon_changed or self._daemon != up
            self._daemon = up

    # -- the poller's side ----------------------------------------------------------------------

    def put_polled(self, world: str, frame: P.Frame) -> None:
        with self._lock:
            if world not in self._raw:
                self._raw[world] = frame
                self.counts["polled"] += 1

    def set_bounds(self, world: str, bounds: list[float] | None) -> None:
        with self._lock:
            self._bounds[world] = bounds
            if bounds is not None and world in self._last and world not in self._raw:
                self._raw[world] = self._last[world]  # resent with its bounds

    def set_listing(self, worlds: Sequence[str]) -> None:
        now = time.monotonic()
        with self._lock:
            self._listed = set(worlds)
            for w in list(self._last.keys() | self._raw.keys() | self._bounds.keys() | self._episodes.keys() | self._spl.keys()):
                if w not in self._listed and now - self._pushed.get(w, 0.0) > GONE_S:
                    for d in (self._raw, self._last, self._trails, self._bounds, self._episodes, self._spl, self._pushed):
                        d.pop(w, None)
                    self._removed.append(w)

    def needs_spec(self) -> list[str]:
        with self._lock:
            return [w for w in sorted(self._listed | self._last.keys() | self._raw.keys()) if w not in self._bounds][:POLL_BATCH]

    def silent(self, now: float) -> list[str]:
        """Listed worlds whose state stream has been quiet for :data:`SILENT_S`."""
        with self._lock:
            return [w for w in sorted(self._listed) if now - self._pushed.get(w, 0.0) > SILENT_S]

    # -- the broadcaster ------------------------------------------------------------------------

    def _message(self, world: str, item: Pending) -> Message | None:
        if isinstance(item, dict):  # a message already sent, again (its bounds came)
            return dict(item)
        try:
            frame = P.decode(item) if isinstance(item, bytes) else item
            s = WorldState.from_frame(frame)
        except (P.DecodeError, EnvOptError):
            return None
        return {
            "world": world,
            "episode": s.episode,
            "step": s.step,
            "bounds": None,
            "agents": _rounded(s.agents[:, [0, 1, 4, 5, 6]]),  # x, y, radius, goal x, goal y
            "obstacles": _rounded(s.obstacles[:, [0, 1, 4, 5]]),  # x, y, half width, half height
        }

    def _extend_trail(self, m: Message) -> None:
        last = self._last.get(m["world"])
        trails = self._trails.get(m["world"])
        if last is None or trails is None or last["episode"] != m["episode"] or m["step"] < last["step"] or len(trails) != len(m["agents"]):
            trails = self._trails[m["world"]] = [[] for _ in m["agents"]]
        elif last["step"] == m["step"]:
            return
        for t, a in zip(trails, m["agents"], strict=True):
            t.append(a[:2])
            del t[:-TRAIL]

    def tick(self) -> None:
        with self._lock:
            raw, self._raw = self._raw, {}
            episodes, self._pending_episodes = self._pending_episodes, []
            removed, self._removed = self._removed, []
            daemon_changed, self._daemon_changed = self._daemon_changed, False
        decoded = [(w, self._message(w, item)) for w, item in sorted(raw.items())]
        with self._lock:
            worlds = []
            for w, m in decoded:
                if m is None or w in removed or w in self._removed:
                    continue
                m["bounds"] = self._bounds.get(w)
                self._extend_trail(m)
                self._last[w] = m
                worlds.append(m)
            if not (worlds or episodes or removed or daemon_changed):
                return
            msg = {"worlds": worlds, "episodes": episodes, "removed": removed, "daemon": self._daemon}
            self._send(("data: " + json.dumps(msg, separators=(",", ":")) + "\n\n").encode())
            self.counts["frames_sent"] += 1

    def _send(self, data: bytes) -> None:
        for q in list(self._clients):
            if q.qsize() > MAX_BACKLOG:  # too slow a page: dropped; its EventSource reconnects
                with q.mutex:
                    q.queue.clear()
                q.put(None)
                self._clients.discard(q)
            else:
                q.put(data)

    def snapshot(self) -> Message:
        with self._lock:
            return self._snapshot()

    def _snapshot(self) -> Message:
        worlds = [m | {"trails": self._trails.get(w, [])} for w, m in sorted(self._last.items())]
        return {
            "snapshot": True,
            "namespace": self.namespace,
            "endpoint": self.endpoint,
            "daemon": self._daemon,
            "error": self.error,
            "counts": dict(self.counts),
            "worlds": worlds,
            "episodes": [self._episodes[w] for w in sorted(self._episodes)],
            "removed": [],
        }

    def subscribe(self) -> tuple[queue.Queue[bytes | None], bytes] | None:
        """A new page's queue and its first message (the snapshot), or None when too many stream."""
        with self._lock:
            if len(self._clients) >= MAX_CLIENTS:
                return None
            q: queue.Queue[bytes | None] = queue.Queue()
            self._clients.add(q)
            return q, ("data: " + json.dumps(self._snapshot(), separators=(",", ":")) + "\n\n").encode()

    def unsubscribe(self, q: queue.Queue[bytes | None]) -> None:
        with self._lock:
            self._clients.discard(q)

    def close_clients(self) -> None:
        with self._lock:
            for q in self._clients:
                q.put(None)
            self._clients.clear()
