"""envopt: Python client of the envopt daemon.

Layout
------
The folder tells what a module needs: everything at the top level and in ``pettingzoo``,
``decentralized`` and ``view`` runs on the base install (numpy, zenoh, Gymnasium, PettingZoo);
``learn``, ``torchrl`` and ``benchmarl`` need torch. ``tests/test_layout.py`` holds the package
to this list, to import circles (none, lazy imports included) and to the torch-free top level.

The client (torch-free):

- ``protocol``: frames (prefix, JSON header, little-endian arrays), the same as the Rust crate
  ``envopt-protocol`` (see ``protocol/README.md``); it re-exports ``keys``.
- ``keys``: key expressions and the id check, as the crate's ``keys.rs``.
- ``errors``: typed exceptions carrying the daemon's error code and message.
- ``client``: :class:`Client`, one zenoh session to a daemon, requests with deadlines.
- ``state``: :class:`WorldState`, a world's agents and obstacles (``Client.state``).
- ``daemon``: a private ``envopt serve`` child process (``spawn_daemon=True``, tests).
- ``connection``: the connection flags every command shares (``--endpoint``, ``--namespace``,
  ``--zenoh-config``, ``--spawn-daemon``) and the private daemon of ``--spawn-daemon``.
- ``acl``: a daemon's zenoh configuration with access control for three roles (``python -m envopt.acl``).
- ``results``: episode rows, their summaries and the Markdown tables (numpy only).
- ``trials``: the trial seed ranges, validation (to choose on) and test (to report on).
- ``layout``: the online observation row's layout, read by the policy and the torch models.
- ``policy``: :class:`PolicyFile`, the online actor in numpy alone (no torch), and
  ``load_policy``, either kind of policy file by its format.
- ``designer``: :class:`DesignerFile`, the offline CNN designer in numpy alone, and its rollout
  on the daemon's offline worlds.
- ``npz``: how both policy files are read and written (float32 weights, JSON metadata).
- ``cpu``: the pinned CPU kernels (torch, MKL, numpy, OpenBLAS, libm) that make training and
  evaluation give the same bits on any x86-64 CPU; ``python -m envopt.cpu CMD`` runs a command
  with them.

Environments (torch-free):

- ``pettingzoo``: PettingZoo environments over the daemon: ``pettingzoo.online_v0``
  (``ParallelEnv``) and ``pettingzoo.offline_v0`` (``AECEnv``) re-export ``pettingzoo.online``
  and ``pettingzoo.offline``; ``pettingzoo.render`` draws a state as an RGB array;
  ``pettingzoo._args`` holds the arguments both take the same way.

Decentralized rollouts (torch-free):

- ``decentralized``: a process per obstacle, or per host of obstacles. ``decentralized.worker``:
  one obstacle's policy, or many obstacles' batched (a host), as its own process;
  ``decentralized.worker_cli``: its command line; ``decentralized.claim``: ``auto`` claims of
  free obstacles; ``decentralized.mailbox``: the neighbours' messages of a round;
  ``decentralized.faults``: injected faults (dropped, delayed actions);
  ``decentralized.launcher``: :class:`Launcher` (a world and its workers) and the centralized
  reference; ``decentralized.rollout``: the rollout command; ``decentralized.sweep``: the same
  trials under realtime periods and injected faults.

The live view (torch-free):

- ``view``: the daemon's worlds in the browser (``python -m envopt.view``): ``view.hub`` (what
  the pages are shown), ``view.poller`` (subscriptions, poller, broadcaster), ``view.server``
  (HTTP), ``view.cli`` (flags and exit codes), ``view.__main__``; the page in ``view/static/``.

Learning (needs the ``torch`` extra):

- ``learn`` (needs torch): ``learn.models`` (the GNN actor and critic, the CNN designer),
  ``learn.config`` (the training settings), ``learn.checkpoint`` (reading checkpoints, their
  networks, the actor of a policy file), ``learn.train`` (PPO), ``learn.evaluate`` (the paper's
  protocol, tables and figures; with ``--policy``, a policy file without torch), ``learn.export``
  (a checkpoint to a policy file of either kind),
  ``learn.report`` (the demo's ``REPORT.md``), ``learn.energy`` (the energy-saving sweep),
  ``learn.seeds`` (the spread over training seeds), ``learn.distributed`` (collection on a Ray
  cluster: ``python -m envopt.train --ray``; needs the ``ray`` extra).
- ``torchrl`` (needs torch): batched TorchRL environments, ``torchrl.env``
  (:class:`EnvOptEnv`, online) and ``torchrl.offline`` (:class:`OfflineEnvOptEnv`) over
  ``torchrl._batch``, the worlds' shared bookkeeping.
- ``benchmarl`` (needs torch and BenchMARL): the BenchMARL tasks (``benchmarl.task``) and the
  offline designer as a group of one (``benchmarl.designer``).

Commands: ``python -m envopt.<name>`` for ``worker``, ``rollout`` (the aliases ``worker``,
``rollout`` and ``sweep`` re-export ``decentralized``), ``train``, ``evaluate``, ``export``,
``report``, ``energy`` and ``seeds`` (aliases that re-export ``learn``: they need torch where
their module does, ``evaluate --policy`` not; ``train``, ``evaluate`` and ``energy`` start again with the pinned CPU kernels of ``cpu``), ``acl``,
``cpu`` and ``view``. ``models`` and ``config`` re-export ``learn.models`` and
``learn.config`` under the names they had before ``learn`` existed.
"""

from .client import Client
from .errors import (
    DaemonUnavailable,
    EnvOptError,
    ForkedProcess,
    InvalidAction,
    LeaseExpired,
    LimitExceeded,
    NoDisplay,
    Overloaded,
    ProtocolMismatch,
    ReplyLost,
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
    "LeaseExpired",
    "LimitExceeded",
    "Overloaded",
    "ProtocolMismatch",
    "ReplyLost",
    "Timeout",
    "WorldNotFound",
    "WorldState",
]
