"""``python -m envopt.worker``: one obstacle's policy as its own process, in
:mod:`envopt.decentralized.worker` (torch-free). This alias keeps the command and the names
callers import from here."""

from .decentralized.faults import DelayedSender
from .decentralized.mailbox import Mailbox
from .decentralized.worker import ROUND_MS, Hold, Worker, claim_obstacle, main, run_in_process
from .protocol import claim_token, worker_token

__all__ = ["ROUND_MS", "DelayedSender", "Hold", "Mailbox", "Worker", "claim_obstacle", "claim_token", "main", "run_in_process", "worker_token"]

if __name__ == "__main__":
    raise SystemExit(main())
