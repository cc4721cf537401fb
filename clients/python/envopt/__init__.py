"""envopt: Python client of the envopt daemon.

Layout
------
- ``protocol``: frames (prefix, JSON header, little-endian arrays) and key expressions, the
  same as the Rust crate ``envopt-protocol`` (see ``protocol/README.md``).
- ``errors``: typed exceptions carrying the daemon's error code and message.
- ``client``: :class:`Client`, one zenoh session to a daemon, requests with deadlines.
- ``state``: :class:`WorldState`, a world's agents and obstacles (``Client.state``).
- ``daemon``: a private ``envopt serve`` child process (``spawn_daemon=True``, tests).
- ``pettingzoo``: PettingZoo environments over the daemon: ``online_v0`` (``ParallelEnv``)
  and ``offline_v0`` (``AECEnv``) re-export ``online`` and ``offline``; ``render`` draws a
  state as an RGB array.
- ``torchrl`` (needs the ``torch`` extra): batched TorchRL environments, ``env``
  (:class:`EnvOptEnv`, online) and ``offline`` (:class:`OfflineEnvOptEnv`) over ``_batch``,
  the worlds' shared bookkeeping.
- ``models``: the GNN actor and critic (online) and the CNN designer (offline), plain torch.
- ``config``: the training settings, their defaults, TOML and command-line overrides.
- ``policy``: :class:`PolicyFile`, the online actor in numpy alone (no torch); checkpoint loading.
- ``export``: a checkpoint's online actor to a torch-free ``.npz`` (``python -m envopt.export``).
- ``train``: PPO training (``python -m envopt.train``), checkpoints.
- ``evaluate``: the paper's evaluation protocol, tables and figures (``python -m envopt.evaluate``).
- ``report``: the demo's ``REPORT.md`` from a run and an evaluation (``python -m envopt.report``).
"""

from .client import Client
from .errors import (
    DaemonUnavailable,
    EnvOptError,
    ForkedProcess,
    InvalidAction,
    LimitExceeded,
    NoDisplay,
    Overloaded,
    ProtocolMismatch,
    Timeout,
    WorldNotFound,
)
from .state import WorldState

__all__ = [
    "Client",
    "DaemonUnavailable",
    "EnvOptError",
    "ForkedProcess",
    "NoDisplay",
    "InvalidAction",
    "LimitExceeded",
    "Overloaded",
    "ProtocolMismatch",
    "Timeout",
    "WorldNotFound",
    "WorldState",
]
