"""``python -m envopt.worker``: one obstacle's policy, or many obstacles' (a worker host), as a
process of its own, in :mod:`envopt.decentralized.worker` and
:mod:`envopt.decentralized.worker_cli` (torch-free). This alias keeps the command and the names
callers import from here."""

from .decentralized.claim import claim_obstacle, claim_obstacles
from .decentralized.faults import DelayedSender
from .decentralized.mailbox import Mailbox
from .decentralized.worker import GATHER_MS, ROUND_MS, Hold, Worker
from .decentralized.worker_cli import main, parse_obstacles, run_in_process
from .protocol import claim_token, worker_token

__all__ = [
    "GATHER_MS",
    "ROUND_MS",
    "DelayedSender",
    "Hold",
    "Mailbox",
    "Worker",
    "claim_obstacle",
    "claim_obstacles",
    "claim_token",
    "main",
    "parse_obstacles",
    "run_in_process",
    "worker_token",
]

if __name__ == "__main__":
    raise SystemExit(main())
