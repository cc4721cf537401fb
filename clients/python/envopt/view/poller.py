"""The live view's zenoh side: the subscriptions that feed the hub, the poller (each world's
spec once, silent worlds' states, the world list) and the broadcaster thread that ticks the hub,
all over one :class:`~envopt.client.Client`.
"""

import sys
import threading
import time

from .. import protocol as P
from ..client import Client
from ..errors import EnvOptError, ProtocolMismatch, WorldNotFound
from .hub import POLL_BATCH, Hub

LIST_EVERY_S = 1.0


class View:
    """The zenoh side: subscriptions, the poller (specs, silent worlds' states, the world list)
    and the broadcaster, over one :class:`Client`."""

    def __init__(self, client: Client, hub: Hub, fps: float = 20.0) -> None:
        self.client, self.hub, self.period = client, hub, 1.0 / fps
        self.stop = threading.Event()
        ns = client.namespace
        s = client.session
        if s is None:
            raise RuntimeError("the view needs an open client")
        self._subs = [
            s.declare_subscriber(P.state_key(ns, "*"), hub.on_state),
            s.declare_subscriber(P.episode_key(ns, "*"), hub.on_episode),
            s.liveliness().declare_subscriber(P.daemon_token(ns), hub.on_daemon, history=True),
        ]
        self._threads = [
            threading.Thread(target=self._broadcast, name="envopt-view-broadcast", daemon=True),
            threading.Thread(target=self._poll, name="envopt-view-poll", daemon=True),
        ]
        for t in self._threads:
            t.start()

    def _broadcast(self) -> None:
        while not self.stop.wait(self.period):
            try:
                self.hub.tick()
            except Exception as e:  # noqa: BLE001 (the page must not freeze while showing "live")
                self._report(e)

    def _report(self, e: Exception) -> None:
        """An unexpected error in a loop: on the page, and once on stderr; the loop goes on."""
        message = f"{type(e).__name__}: {e}"
        if self.hub.error != message:
            print(f"envopt.view: {message}", file=sys.stderr)
        self.hub.error = message

    def _poll(self) -> None:
        ns, c = self.client.namespace, self.client
        next_list = 0.0
        next_state: dict[str, float] = {}  # world -> when its state may be asked again
        polled: dict[str, tuple[int, int]] = {}  # world -> (episode, step) last polled
        while not self.stop.wait(0.1):
            now = time.monotonic()
            try:
                if now >= next_list:
                    listed = c.worlds()
                    self.hub.set_listing(listed)
                    next_list = now + LIST_EVERY_S
                    for d in (next_state, polled):  # closed worlds' entries go
                        for w in d.keys() - set(listed):
                            del d[w]
                need = self.hub.needs_spec()
                if need:
                    replies = c.request_many([(P.world_ctl(ns, w), P.Frame(w, 0, 0, {"kind": "spec"})) for w in need], timeout=2.0)
                    for w, r in zip(need, replies, strict=True):
                        if isinstance(r, P.Frame):
                            bounds = r.body.get("spec", {}).get("bounds")
                            self.hub.set_bounds(w, [float(v) for v in bounds] if isinstance(bounds, list) and len(bounds) == 4 else None)
                        elif isinstance(r, WorldNotFound | ProtocolMismatch):  # not asked again: drawn to fit
                            self.hub.set_bounds(w, None)
                # The longest-waiting first: with more silent worlds than a batch, every world
                # gets its turn (in name order, the first batches would take every round).
                due = sorted((w for w in self.hub.silent(now) if next_state.get(w, 0.0) <= now), key=lambda w: next_state.get(w, 0.0))[:POLL_BATCH]
                if due:
                    replies = c.request_many([(P.world_ctl(ns, w), P.Frame(w, 0, 0, {"kind": "state"})) for w in due], timeout=2.0)
                    for w, r in zip(due, replies, strict=True):
                        if isinstance(r, P.Frame) and polled.get(w) != (r.episode, r.step):  # it moved
                            polled[w] = (r.episode, r.step)
                            self.hub.put_polled(w, r)
                            next_state[w] = now + 0.2
                        else:
                            next_state[w] = now + 1.0  # an idle world: once a second
                self.hub.error = None
            except (EnvOptError, OSError) as e:  # the daemon went away: zenoh reconnects, we retry
                self.hub.error = f"{type(e).__name__}: {e}"
                self.stop.wait(1.0)
            except Exception as e:  # noqa: BLE001 (an unexpected reply must not end the poller)
                self._report(e)
                self.stop.wait(1.0)

    def close(self) -> None:
        self.stop.set()
        for t in self._threads:
            t.join(3.0)
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # noqa: BLE001 (the session may be closing)
                pass
