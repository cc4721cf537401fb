"""``python -m envopt.report``: the demo's report, in :mod:`envopt.learn.report` (the ``torch`` extra's
side of the package). This alias keeps the command and the names callers import from here."""

from .learn.report import BASELINES, main, simulation_speed, training_summary, verdict, write

__all__ = ["BASELINES", "main", "simulation_speed", "training_summary", "verdict", "write"]

if __name__ == "__main__":
    raise SystemExit(main())
