"""The cost of decentralization (run by ``python -m envopt.rollout --sweep``), in
:mod:`envopt.decentralized.sweep` (torch-free). This alias keeps the names callers import from
here."""

from .decentralized.sweep import METRICS, figure, points, run, table, write

__all__ = ["METRICS", "figure", "points", "run", "table", "write"]
