"""A live view of a daemon's worlds in the browser: standard library and envopt's client only.

    python -m envopt.view [--endpoint EP] [--namespace NS] [--port P] [--host H] [--zenoh-config FILE]

The view is a zenoh client of the daemon (any host: ``--endpoint``; TLS through
``--zenoh-config`` or ``$ENVOPT_ZENOH_CONFIG``, as every envopt client). It subscribes to the
state stream of every world of the namespace (``envopt/<ns>/*/state``: the daemon publishes a
world's full state after each reset and step while somebody subscribes, unless it runs with
``--no-state``) and to the episode summaries (``envopt/<ns>/*/episode``, published at every
episode's end whatever the flags: SPL, PCTSpeed, success, travel, steps). It asks each world's
spec once, for its bounds. Worlds whose stream is silent (an idle world, or a daemon started
with ``--no-state``) are asked for their state a few times a second instead, and the world list
every second, so that closed worlds go away.

It serves one page on ``http://<host>:<port>/`` (default ``127.0.0.1:8047``; ``--host 0.0.0.0``
for other machines, read-only): a canvas per world with its agents (circles), their goals
(rings with a cross, in the agent's colour), the obstacles (rectangles) and the agents' recent
trails, redrawn at up to ``--fps`` frames a second, pushed as Server-Sent Events on
``/events``. When an episode ends its SPL is shown over the world for a few seconds and stays
under it. ``/state.json`` is the same data as one JSON snapshot, with counts of the states
streamed and polled.

Exit status 0 on SIGINT or SIGTERM, 2 for bad arguments (a malformed endpoint, a port in use),
1 when no daemon answers within ``--connect-timeout``.
"""

import argparse
import errno
import json
import math
import queue
import signal
import socket
import sys
import threading
import time
from collections.abc import Sequence
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import zenoh

from .. import protocol as P
from ..client import DEFAULT_ENDPOINT, ZENOH_CONFIG_ENV, Client, zenoh_config, zenoh_reason
from ..errors import EnvOptError, ProtocolMismatch, WorldNotFound
from ..state import WorldState

_DELETE = zenoh.SampleKind.DELETE
DEFAULT_PORT = 8047
DEFAULT_HOST = "127.0.0.1"
TRAIL = 60  # points of each agent's trail, one per frame sent
MAX_CLIENTS = 32  # pages streaming at once
MAX_BACKLOG = 64  # frames queued for one page; beyond, it is disconnected (its browser reconnects)
SILENT_S = 1.0  # a world with no state pushed for this long is polled
POLL_BATCH = 32  # worlds asked for their spec or state in one round
LIST_EVERY_S = 1.0
GONE_S = 3.0  # a world missing from the list and silent this long is removed


def _world_of(key: str) -> str:
    parts = str(key).split("/")
    return parts[2] if len(parts) >= 4 else ""


def _rounded(a: np.ndarray) -> list:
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
        self._raw: dict[str, bytes | P.Frame] = {}  # world -> latest frame not yet sent
        self._last: dict[str, dict] = {}  # world -> the last message sent (no trails)
        self._trails: dict[str, list[list]] = {}
        self._bounds: dict[str, list | None] = {}  # absent: not asked yet; None: unknown
        self._episodes: dict[str, dict] = {}  # world -> its last episode message
        self._spl: dict[str, tuple[int, float]] = {}  # world -> (episodes seen, SPL sum)
        self._pending_episodes: list[dict] = []
        self._removed: list[str] = []
        self._pushed: dict[str, float] = {}  # world -> when its last state was pushed
        self._listed: set[str] = set()
        self._clients: set[queue.Queue] = set()
        self._daemon: bool | None = None
        self._daemon_changed = False
        self.error: str | None = None
        # States the daemon pushed, states asked for (silent worlds), episode summaries, messages sent.
        self.counts = {"streamed": 0, "polled": 0, "episodes": 0, "frames_sent": 0}

    # -- zenoh's threads: store, nothing more --------------------------------------------------

    def on_state(self, sample) -> None:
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

    def on_episode(self, sample) -> None:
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

    def on_daemon(self, sample) -> None:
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

    def set_bounds(self, world: str, bounds: list | None) -> None:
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

    def _message(self, world: str, item) -> dict | None:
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

    def _extend_trail(self, m: dict) -> None:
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

    def snapshot(self) -> dict:
        with self._lock:
            return self._snapshot()

    def _snapshot(self) -> dict:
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

    def subscribe(self) -> tuple[queue.Queue, bytes] | None:
        """A new page's queue and its first message (the snapshot), or None when too many stream."""
        with self._lock:
            if len(self._clients) >= MAX_CLIENTS:
                return None
            q: queue.Queue = queue.Queue()
            self._clients.add(q)
            return q, ("data: " + json.dumps(self._snapshot(), separators=(",", ":")) + "\n\n").encode()

    def unsubscribe(self, q: queue.Queue) -> None:
        with self._lock:
            self._clients.discard(q)

    def close_clients(self) -> None:
        with self._lock:
            for q in self._clients:
                q.put(None)
            self._clients.clear()


class View:
    """The zenoh side: subscriptions, the poller (specs, silent worlds' states, the world list)
    and the broadcaster, over one :class:`Client`."""

    def __init__(self, client: Client, hub: Hub, fps: float = 20.0) -> None:
        self.client, self.hub, self.period = client, hub, 1.0 / fps
        self.stop = threading.Event()
        ns = client.namespace
        s = client.session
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
        next_list, next_state, polled = 0.0, {}, {}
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
                        moved = isinstance(r, P.Frame) and polled.get(w) != (r.episode, r.step)
                        if moved:
                            polled[w] = (r.episode, r.step)
                            self.hub.put_polled(w, r)
                        next_state[w] = now + (0.2 if moved else 1.0)  # an idle world: once a second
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


class _Handler(BaseHTTPRequestHandler):
    server_version = "envopt-view"
    # Seconds a connection may block a read or a write: a page that stops reading, or a socket
    # that never sends its request, frees its thread (the stream pings every 10 s).
    timeout = 15
    protocol_version = "HTTP/1.0"  # one response per connection: the event stream ends with it

    def do_GET(self) -> None:  # noqa: N802 (http.server's name)
        path = self.path.split("?", 1)[0]
        hub: Hub = self.server.hub
        if path in ("/", "/index.html"):
            self._reply(200, "text/html; charset=utf-8", PAGE.encode())
        elif path == "/state.json":
            self._reply(200, "application/json", json.dumps(hub.snapshot()).encode())
        elif path == "/events":
            self._events(hub)
        elif path == "/favicon.ico":
            self._reply(204, "image/x-icon", b"")
        else:
            self._reply(404, "text/plain; charset=utf-8", b"not found\n")

    def _reply(self, code: int, ctype: str, body: bytes) -> None:
        try:
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)
        except OSError:  # the browser went away
            pass

    def _events(self, hub: Hub) -> None:
        sub = hub.subscribe()
        if sub is None:
            self._reply(503, "text/plain; charset=utf-8", f"more than {MAX_CLIENTS} pages streaming\n".encode())
            return
        q, first = sub
        stop: threading.Event = self.server.stop
        try:
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(b"retry: 1000\n\n" + first)
            self.wfile.flush()
            quiet_since = time.monotonic()
            while not stop.is_set():
                try:
                    data = q.get(timeout=0.25)
                except queue.Empty:
                    if time.monotonic() - quiet_since > 10:  # a comment line: proxies keep the stream open
                        self.wfile.write(b": ping\n\n")
                        self.wfile.flush()
                        quiet_since = time.monotonic()
                    continue
                if data is None:
                    break
                self.wfile.write(data)
                self.wfile.flush()
                quiet_since = time.monotonic()
        except OSError:  # the page was closed
            pass
        finally:
            hub.unsubscribe(q)

    def log_message(self, format: str, *args) -> None:  # noqa: A002 (http.server's signature)
        pass


def _server(host: str, port: int, hub: Hub, stop: threading.Event) -> ThreadingHTTPServer:
    """The HTTP server bound to ``host:port``; raises ``OSError`` (a port in use, an unknown host)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    cls = type("_Server", (ThreadingHTTPServer,), {"address_family": family, "daemon_threads": True, "allow_reuse_address": True})
    server = cls((host, port), _Handler)
    server.hub, server.stop = hub, stop
    return server


def _url(host: str, port: int) -> str:
    return f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m envopt.view", description=__doc__.split("\n\n")[0])
    p.add_argument("--endpoint", default=DEFAULT_ENDPOINT, help=f"the daemon's (or its router's) zenoh endpoint (default {DEFAULT_ENDPOINT})")
    p.add_argument("--namespace", default="default")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"HTTP port of the page (default {DEFAULT_PORT}; 0: any free port)")
    p.add_argument("--host", default=DEFAULT_HOST, help=f"address the page is served on (default {DEFAULT_HOST}; 0.0.0.0 for other machines)")
    p.add_argument("--zenoh-config", metavar="FILE", help=f"a zenoh configuration file (JSON5) for TLS and the like; default: ${ZENOH_CONFIG_ENV}")
    p.add_argument("--fps", type=float, default=20.0, help="frames sent to the page per second, at most (default 20)")
    p.add_argument("--connect-timeout", type=float, default=10.0, help="seconds to wait for the daemon (default 10)")
    a = p.parse_args(argv)
    try:
        if not P.valid_id(a.namespace):
            raise ValueError(f"--namespace {a.namespace!r}: 1-64 ASCII letters, digits, '-', '_' or '.'")
        if not 0 <= a.port <= 65535:
            raise ValueError(f"--port {a.port}: a port in 0..65535")
        if not 0 < a.fps <= 240:
            raise ValueError(f"--fps {a.fps}: in (0, 240]")
        if not (a.connect_timeout > 0 and math.isfinite(a.connect_timeout)):
            raise ValueError(f"--connect-timeout {a.connect_timeout}: positive seconds")
        zenoh_config(a.endpoint, a.zenoh_config)  # a malformed endpoint or file: before anything starts
    except ValueError as e:
        print(f"envopt.view: {e}", file=sys.stderr)
        return 2

    stop = threading.Event()
    hub = Hub(a.namespace, a.endpoint)
    try:
        server = _server(a.host, a.port, hub, stop)
    except OSError as e:
        reason = "the port is in use" if e.errno == errno.EADDRINUSE else (e.strerror or str(e))
        print(f"envopt.view: cannot serve on {_url(a.host, a.port)}: {reason}", file=sys.stderr)
        return 2

    connecting = [True]

    def on_signal(signum, frame) -> None:
        stop.set()
        if connecting[0]:
            raise KeyboardInterrupt

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_signal)
    client = view = None
    status = None
    try:
        try:
            client = Client(a.endpoint, a.namespace, timeout=2.0, connect_timeout=a.connect_timeout, zenoh_config=a.zenoh_config, owner=False)
            view = View(client, hub, a.fps)
        finally:
            connecting[0] = False
    except KeyboardInterrupt:
        status = 0
    except ValueError as e:
        print(f"envopt.view: {e}", file=sys.stderr)
        status = 2
    except EnvOptError as e:
        print(f"envopt.view: {type(e).__name__}: {e}", file=sys.stderr)
        status = 1
    except zenoh.ZError as e:
        print(f"envopt.view: {zenoh_reason(e)}", file=sys.stderr)
        status = 1
    if status is None and stop.is_set():  # a signal just after the connection
        status = 0
    if status is not None:
        if view is not None:
            view.close()
        if client is not None:
            client.close()
        server.server_close()
        return status

    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.2}, name="envopt-view-http", daemon=True)
    thread.start()
    url = _url(a.host, server.server_address[1])
    try:
        print(url, flush=True)  # the one line on stdout: what to open
        print(f"envopt.view: serving {url} — namespace {a.namespace!r} of the daemon at {a.endpoint}; Ctrl-C stops", file=sys.stderr, flush=True)
    except OSError:  # nobody reads them any more
        pass
    while not stop.wait(0.5):
        pass
    hub.close_clients()
    server.shutdown()
    server.server_close()
    view.close()
    client.close()
    return 0


PAGE = r"""<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>envopt live view</title>
<style>
  body { margin: 0; font: 13px/1.4 system-ui, sans-serif; background: #eceff1; color: #212121; }
  header { padding: 8px 14px; background: #263238; color: #eceff1; display: flex; gap: 18px; align-items: baseline; }
  header b { font-size: 15px; }
  #status.live { color: #aed581; }
  #status.down { color: #ef9a9a; }
  #grid { display: flex; flex-wrap: wrap; gap: 12px; padding: 12px; }
  .panel { background: #fff; border: 1px solid #cfd8dc; border-radius: 4px; padding: 6px 8px; max-width: 380px; }
  .panel h2 { font-size: 13px; margin: 0 0 4px; display: flex; justify-content: space-between; gap: 12px; }
  .panel .meta { color: #607d8b; font-weight: normal; }
  .panel .last { color: #37474f; min-height: 1.4em; margin-top: 4px; }
  canvas { display: block; }
  #empty { padding: 24px; color: #607d8b; }
</style>
</head>
<body>
<header><b>envopt</b><span id="where"></span><span id="status">connecting…</span></header>
<div id="empty">No world in this namespace yet: create one and step it.</div>
<div id="grid"></div>
<script>
"use strict";
const SIZE = 360, TRAIL = 60, BANNER_MS = 4000;
const PALETTE = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#e377c2", "#8c564b", "#bcbd22", "#7f7f7f"];
const worlds = new Map();
const grid = document.getElementById("grid");
const statusEl = document.getElementById("status");
let daemonUp = null, streaming = false;

function showStatus() {
  const up = streaming && daemonUp !== false;
  statusEl.textContent = !streaming ? "view disconnected, retrying…" : daemonUp === false ? "daemon gone, waiting…" : "live";
  statusEl.className = up ? "live" : "down";
}

function panel(id) {
  let w = worlds.get(id);
  if (w) return w;
  const div = document.createElement("div");
  div.className = "panel";
  div.dataset.world = id;
  const h = document.createElement("h2");
  const name = document.createElement("span");
  name.textContent = id;
  const meta = document.createElement("span");
  meta.className = "meta";
  h.append(name, meta);
  const canvas = document.createElement("canvas");
  const last = document.createElement("div");
  last.className = "last";
  div.append(h, canvas, last);
  const after = [...grid.children].find((c) => c.dataset.world > id);
  grid.insertBefore(div, after || null);
  document.getElementById("empty").style.display = "none";
  w = { id, div, canvas, meta, last, state: null, trails: [], fit: null, ended: null };
  worlds.set(id, w);
  return w;
}

function remove(id) {
  const w = worlds.get(id);
  if (!w) return;
  w.div.remove();
  worlds.delete(id);
  if (!worlds.size) document.getElementById("empty").style.display = "";
}

// Bounds from the spec; without them, the smallest box that held everything seen so far.
function bounds(w) {
  const s = w.state;
  if (s.bounds) return s.bounds;
  let [x0, y0, x1, y1] = w.fit || [Infinity, Infinity, -Infinity, -Infinity];
  for (const [x, y, r, gx, gy] of s.agents) {
    x0 = Math.min(x0, x - r, gx - r); y0 = Math.min(y0, y - r, gy - r);
    x1 = Math.max(x1, x + r, gx + r); y1 = Math.max(y1, y + r, gy + r);
  }
  for (const [x, y, hw, hh] of s.obstacles) {
    x0 = Math.min(x0, x - hw); y0 = Math.min(y0, y - hh); x1 = Math.max(x1, x + hw); y1 = Math.max(y1, y + hh);
  }
  if (!(x1 > x0 && y1 > y0)) [x0, y0, x1, y1] = [0, 0, 1, 1];
  w.fit = [x0, y0, x1, y1];
  return w.fit;
}

function onState(m) {
  const w = panel(m.world);
  const prev = w.state;
  if (m.trails) {
    w.trails = m.trails.map((t) => t.slice());
  } else if (!prev || prev.episode !== m.episode || m.step < prev.step || w.trails.length !== m.agents.length) {
    w.trails = m.agents.map((a) => [[a[0], a[1]]]);
  } else if (m.step !== prev.step) {
    m.agents.forEach((a, i) => { const t = w.trails[i]; t.push([a[0], a[1]]); if (t.length > TRAIL) t.shift(); });
  }
  if (!prev || prev.episode !== m.episode) w.fit = null;
  w.state = m;
  w.meta.textContent = `episode ${m.episode} · step ${m.step} · ${m.agents.length} agents · ${m.obstacles.length} obstacles`;
  draw(w);
}

function fmt(v, d) { return typeof v === "number" ? v.toFixed(d) : "–"; }

function onEpisode(m, fresh) {
  const w = panel(m.world);
  const s = m.summary;
  w.ended = { episode: m.episode, spl: s.spl, at: fresh ? performance.now() : -Infinity };
  const mean = m.seen > 1 ? ` · mean SPL ${fmt(m.spl_mean, 3)} over ${m.seen} episodes` : "";
  w.last.textContent = `episode ${m.episode} ended: SPL ${fmt(s.spl, 3)} · PCTSpeed ${fmt(s.pct_speed, 3)} · success ${fmt(s.success_rate, 2)} · ${s.steps} steps${mean}`;
  if (w.state) draw(w);
}

function draw(w) {
  const s = w.state;
  const [x0, y0, x1, y1] = bounds(w);
  const scale = SIZE / Math.max(x1 - x0, y1 - y0);
  const cw = Math.round((x1 - x0) * scale), ch = Math.round((y1 - y0) * scale);
  const dpr = window.devicePixelRatio || 1;
  const c = w.canvas;
  if (c.width !== Math.round(cw * dpr) || c.height !== Math.round(ch * dpr)) {
    c.width = Math.round(cw * dpr); c.height = Math.round(ch * dpr);
    c.style.width = cw + "px"; c.style.height = ch + "px";
  }
  const g = c.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  const X = (x) => (x - x0) * scale, Y = (y) => (y1 - y) * scale;
  g.fillStyle = "#fafafa"; g.fillRect(0, 0, cw, ch);
  g.strokeStyle = "#90a4ae"; g.lineWidth = 1; g.strokeRect(0.5, 0.5, cw - 1, ch - 1);
  for (const [x, y, hw, hh] of s.obstacles) {
    g.fillStyle = "#8d96a0"; g.fillRect(X(x - hw), Y(y + hh), 2 * hw * scale, 2 * hh * scale);
    g.strokeStyle = "#546e7a"; g.strokeRect(X(x - hw), Y(y + hh), 2 * hw * scale, 2 * hh * scale);
  }
  w.trails.forEach((t, i) => {
    if (t.length < 2) return;
    g.strokeStyle = PALETTE[i % PALETTE.length]; g.globalAlpha = 0.45; g.lineWidth = 2;
    g.beginPath(); g.moveTo(X(t[0][0]), Y(t[0][1]));
    for (const [x, y] of t) g.lineTo(X(x), Y(y));
    g.stroke(); g.globalAlpha = 1;
  });
  s.agents.forEach(([x, y, r, gx, gy], i) => {
    const col = PALETTE[i % PALETTE.length], rr = Math.max(r * scale, 3);
    g.strokeStyle = col; g.lineWidth = 2;
    g.beginPath(); g.arc(X(gx), Y(gy), rr, 0, 2 * Math.PI); g.stroke();
    g.beginPath(); g.moveTo(X(gx) - rr * 0.6, Y(gy)); g.lineTo(X(gx) + rr * 0.6, Y(gy));
    g.moveTo(X(gx), Y(gy) - rr * 0.6); g.lineTo(X(gx), Y(gy) + rr * 0.6); g.stroke();
  });
  s.agents.forEach(([x, y, r], i) => {
    g.fillStyle = PALETTE[i % PALETTE.length]; g.strokeStyle = "#263238"; g.lineWidth = 1;
    g.beginPath(); g.arc(X(x), Y(y), Math.max(r * scale, 3), 0, 2 * Math.PI); g.fill(); g.stroke();
  });
  const e = w.ended;
  if (e && performance.now() - e.at < BANNER_MS) {
    const bw = Math.min(cw - 20, 240), bh = 58, bx = (cw - bw) / 2, by = (ch - bh) / 2;
    g.fillStyle = "rgba(255,255,255,0.9)"; g.fillRect(bx, by, bw, bh);
    g.strokeStyle = "#263238"; g.strokeRect(bx, by, bw, bh);
    g.fillStyle = "#263238"; g.textAlign = "center"; g.textBaseline = "middle";
    g.font = "13px system-ui, sans-serif"; g.fillText(`episode ${e.episode} ended`, cw / 2, by + 16);
    g.font = "bold 20px system-ui, sans-serif"; g.fillText(`SPL ${fmt(e.spl, 3)}`, cw / 2, by + 39);
  }
}

function onMessage(ev) {
  const m = JSON.parse(ev.data);
  if (m.snapshot) {
    document.getElementById("where").textContent = `namespace ${m.namespace} · daemon ${m.endpoint}`;
    const keep = new Set(m.worlds.map((s) => s.world));
    for (const id of [...worlds.keys()]) if (!keep.has(id)) remove(id);
  }
  if (m.daemon !== undefined && m.daemon !== null) daemonUp = m.daemon;
  showStatus();
  for (const id of m.removed) remove(id);
  for (const s of m.worlds) onState(s);
  for (const e of m.episodes) onEpisode(e, !m.snapshot);
}

// Banners time out even when their world stops moving.
setInterval(() => { for (const w of worlds.values()) if (w.ended && w.state && performance.now() - w.ended.at < BANNER_MS + 1000) draw(w); }, 500);

// EventSource retries a dropped stream by itself, but not one refused (503: too many pages):
// then a new one, every 5 s.
function connect() {
  const source = new EventSource("events");
  source.onopen = () => { streaming = true; showStatus(); };
  source.onerror = () => {
    streaming = false; showStatus();
    if (source.readyState === EventSource.CLOSED) setTimeout(connect, 5000);
  };
  source.onmessage = onMessage;
}
connect();
</script>
</body>
</html>
"""


if __name__ == "__main__":
    sys.exit(main())
