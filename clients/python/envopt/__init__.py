"""envopt: Python client of the envopt daemon.

Layout
------
- ``protocol``: frames (prefix, JSON header, little-endian arrays) and key expressions, the
  same as the Rust crate ``envopt-protocol`` (see ``protocol/README.md``).
- ``errors``: typed exceptions carrying the daemon's message.
- ``client``: one zenoh session to a daemon, requests with deadlines.
- ``pettingzoo``: PettingZoo environments over the daemon.
"""

from .client import Client
from .errors import (
    DaemonUnavailable,
    EnvOptError,
    InvalidAction,
    ProtocolMismatch,
    Timeout,
    WorldNotFound,
)

__all__ = [
    "Client",
    "DaemonUnavailable",
    "EnvOptError",
    "InvalidAction",
    "ProtocolMismatch",
    "Timeout",
    "WorldNotFound",
]
