"""The live view's command line, ``python -m envopt.view``: the flags and their checks, the
HTTP server bound before the daemon is reached, then serving until SIGINT or SIGTERM.

Exit status 0 on SIGINT or SIGTERM, 2 for bad arguments (a malformed endpoint, a port in use),
1 when no daemon answers within ``--connect-timeout``.
"""

import argparse
import errno
import math
import signal
import sys
import threading
import types
from collections.abc import Sequence

import zenoh

from .. import connection
from ..client import DEFAULT_ENDPOINT, Client, zenoh_reason
from ..errors import EnvOptError
from .hub import Hub
from .poller import View
from .server import ViewServer

DESCRIPTION = "A live view of a daemon's worlds in the browser: standard library and envopt's client only."
DEFAULT_PORT = 8047
DEFAULT_HOST = "127.0.0.1"


def _url(host: str, port: int) -> str:
    return f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m envopt.view", description=DESCRIPTION)
    connection.add_arguments(p, endpoint_help=f"the daemon's (or its router's) zenoh endpoint (default {DEFAULT_ENDPOINT})")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"HTTP port of the page (default {DEFAULT_PORT}; 0: any free port)")
    p.add_argument("--host", default=DEFAULT_HOST, help=f"address the page is served on (default {DEFAULT_HOST}; 0.0.0.0 for other machines)")
    connection.add_arguments(p, endpoint=False, namespace=False, zenoh_config=True)  # after --host, as --help always listed it
    p.add_argument("--fps", type=float, default=20.0, help="frames sent to the page per second, at most (default 20)")
    p.add_argument("--connect-timeout", type=float, default=10.0, help="seconds to wait for the daemon (default 10)")
    a = p.parse_args(argv)
    try:
        connection.check_arguments(a)  # the namespace, a malformed endpoint or zenoh file: before anything starts
        if not 0 <= a.port <= 65535:
            raise ValueError(f"--port {a.port}: a port in 0..65535")
        if not 0 < a.fps <= 240:
            raise ValueError(f"--fps {a.fps}: in (0, 240]")
        if not (a.connect_timeout > 0 and math.isfinite(a.connect_timeout)):
            raise ValueError(f"--connect-timeout {a.connect_timeout}: positive seconds")
    except ValueError as e:
        print(f"envopt.view: {e}", file=sys.stderr)
        return 2

    stop = threading.Event()
    hub = Hub(a.namespace, a.endpoint)
    try:
        server = ViewServer(a.host, a.port, hub, stop)
    except OSError as e:
        reason = "the port is in use" if e.errno == errno.EADDRINUSE else (e.strerror or str(e))
        print(f"envopt.view: cannot serve on {_url(a.host, a.port)}: {reason}", file=sys.stderr)
        return 2

    connecting = [True]

    def on_signal(signum: int, frame: types.FrameType | None) -> None:
        stop.set()
        if connecting[0]:
            raise KeyboardInterrupt

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_signal)
    client: Client | None = None
    view: View | None = None
    status: int | None = None
    try:
        try:
            client = connection.Connection.from_arguments(a).client(timeout=2.0, connect_timeout=a.connect_timeout, owner=False)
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
    assert client is not None and view is not None  # without a status, both were opened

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
