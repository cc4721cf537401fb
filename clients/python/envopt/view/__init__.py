"""The live view, moved from view.py into this package (its hub, poller, server and page are split
out next); see :mod:`envopt.view.hub`."""

from .hub import DEFAULT_HOST, DEFAULT_PORT, GONE_S, LIST_EVERY_S, MAX_BACKLOG, MAX_CLIENTS, PAGE, POLL_BATCH, SILENT_S, TRAIL, Hub, View, main

__all__ = [
    "DEFAULT_HOST",
    "DEFAULT_PORT",
    "GONE_S",
    "LIST_EVERY_S",
    "MAX_BACKLOG",
    "MAX_CLIENTS",
    "PAGE",
    "POLL_BATCH",
    "SILENT_S",
    "TRAIL",
    "Hub",
    "View",
    "main",
]
