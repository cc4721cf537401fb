"""The live view's HTTP side: the page (``static/``, read with :mod:`importlib.resources` so that
it ships in the wheel), ``/state.json`` (one snapshot) and ``/events`` (the hub's messages as
Server-Sent Events), on the standard library's threading HTTP server.
"""

import functools
import json
import queue
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import cast

from .hub import MAX_CLIENTS, Hub

_PACKAGE = __name__.rpartition(".")[0]  # envopt.view, whose static/ folder holds the page
# URL path -> (file in static/, content type). The page's script and style are fetched by the
# page itself, relative to it, as its event stream is.
STATIC = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/view.js": ("view.js", "text/javascript; charset=utf-8"),
    "/view.css": ("view.css", "text/css; charset=utf-8"),
}


@functools.cache
def static_file(name: str) -> bytes:
    """One file of the page, from the package's ``static/`` folder (``index.html``, ``view.js``,
    ``view.css``), read once."""
    return resources.files(_PACKAGE).joinpath("static").joinpath(name).read_bytes()


class ViewServer(ThreadingHTTPServer):
    """The HTTP server of one view: its hub, and the event that stops the streams when set."""

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, host: str, port: int, hub: Hub, stop: threading.Event) -> None:
        self.address_family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.hub, self.stop = hub, stop
        super().__init__((host, port), _Handler)


class _Handler(BaseHTTPRequestHandler):
    server_version = "envopt-view"
    # Seconds a connection may block a read or a write: a page that stops reading, or a socket
    # that never sends its request, frees its thread (the stream pings every 10 s).
    timeout = 15
    protocol_version = "HTTP/1.0"  # one response per connection: the event stream ends with it

    def do_GET(self) -> None:  # noqa: N802 (http.server's name)
        path = self.path.split("?", 1)[0]
        server = cast(ViewServer, self.server)
        if path in STATIC:
            name, ctype = STATIC[path]
            self._reply(200, ctype, static_file(name))
        elif path == "/state.json":
            self._reply(200, "application/json", json.dumps(server.hub.snapshot()).encode())
        elif path == "/events":
            self._events(server.hub, server.stop)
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

    def _events(self, hub: Hub, stop: threading.Event) -> None:
        sub = hub.subscribe()
        if sub is None:
            self._reply(503, "text/plain; charset=utf-8", f"more than {MAX_CLIENTS} pages streaming\n".encode())
            return
        q, first = sub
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

    def log_message(self, format: str, *args: object) -> None:  # noqa: A002 (http.server's signature)
        pass
