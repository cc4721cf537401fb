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

Layout:

- ``hub.py``: :class:`Hub`, what the pages are shown, fed by zenoh's callbacks and the poller.
- ``poller.py``: :class:`View`, the subscriptions, the poller and the broadcaster thread.
- ``server.py``: the HTTP server (the page, ``/state.json``, ``/events``).
- ``static/``: the page itself, ``index.html``, ``view.js`` and ``view.css``.
- ``cli.py``: :func:`main`, the flags and exit codes; ``__main__.py`` runs it.
"""

from .cli import DEFAULT_HOST, DEFAULT_PORT, main
from .hub import GONE_S, MAX_BACKLOG, MAX_CLIENTS, POLL_BATCH, SILENT_S, TRAIL, Hub
from .poller import LIST_EVERY_S, View
from .server import static_file

__all__ = [
    "DEFAULT_HOST",
    "DEFAULT_PORT",
    "GONE_S",
    "LIST_EVERY_S",
    "MAX_BACKLOG",
    "MAX_CLIENTS",
    "POLL_BATCH",
    "SILENT_S",
    "TRAIL",
    "Hub",
    "View",
    "main",
    "static_file",
]


def __getattr__(name: str) -> str:
    # PAGE was the page as one string; it is now static/index.html, its script and style beside
    # it (view.js, view.css). Read on first use, not at import; not in __all__, as it is lazy.
    if name == "PAGE":
        return static_file("index.html").decode()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
