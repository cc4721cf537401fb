"""``python -m envopt.rollout``: decentralized rollouts and their sweep, in
:mod:`envopt.decentralized.rollout` and :mod:`envopt.decentralized.launcher` (torch-free). This
alias keeps the command and the names callers import from here."""

from .decentralized.launcher import Launcher, centralized, online_config, round_deadline_ms
from .decentralized.rollout import EVALUATE_SEED, main

__all__ = ["EVALUATE_SEED", "Launcher", "centralized", "main", "online_config", "round_deadline_ms"]

if __name__ == "__main__":
    raise SystemExit(main())
