"""``python -m envopt.seeds``: the spread over training seeds, in :mod:`envopt.learn.seeds` (the ``torch`` extra's
side of the package). This alias keeps the command and the names callers import from here."""

from .learn.seeds import LABELS, aggregate, load, main, markdown, training_seed, verdict

__all__ = ["LABELS", "aggregate", "load", "main", "markdown", "training_seed", "verdict"]

if __name__ == "__main__":
    raise SystemExit(main())
