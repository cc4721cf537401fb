"""``python -m envopt.export``: a checkpoint's policy (the online GNN or the offline designer) to a torch-free policy file, in :mod:`envopt.learn.export` (the ``torch`` extra's
side of the package). This alias keeps the command and the names callers import from here."""

from .learn.export import export, main

__all__ = ["export", "main"]

if __name__ == "__main__":
    raise SystemExit(main())
