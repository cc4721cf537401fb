"""``python -m envopt.energy``: the energy-saving sweep, in :mod:`envopt.learn.energy` (the ``torch`` extra's
side of the package). This alias keeps the command and the names callers import from here."""

if __name__ == "__main__":  # the pinned kernels first: numpy, MKL and the loader read them at start
    from .cpu import reexec_pinned

    reexec_pinned("python -m envopt.energy")

from .learn.energy import TOLERANCE, about, analyse, analyse_seed, evaluate, figure, folder, main, settings, table, train, trained  # noqa: E402

__all__ = ["TOLERANCE", "about", "analyse", "analyse_seed", "evaluate", "figure", "folder", "main", "settings", "table", "train", "trained"]

if __name__ == "__main__":
    raise SystemExit(main())
