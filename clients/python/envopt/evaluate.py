"""``python -m envopt.evaluate``: the evaluation protocol, in :mod:`envopt.learn.evaluate` (the ``torch`` extra's
side of the package). This alias keeps the command and the names callers import from here."""

if __name__ == "__main__":  # the pinned kernels first: numpy, MKL and the loader read them at start
    from .cpu import reexec_pinned

    reexec_pinned("python -m envopt.evaluate")

from .learn.evaluate import (
    CONTROLLERS,
    OFFLINE_ONLY,
    SCENARIO,
    FilePolicy,
    LearnedPolicy,
    default_controllers,
    evaluate,
    figures,
    finished_episodes,
    main,
    parse_counts,
    run_controller,
    trajectory_pair,
)  # noqa: E402

__all__ = [
    "CONTROLLERS",
    "OFFLINE_ONLY",
    "SCENARIO",
    "FilePolicy",
    "LearnedPolicy",
    "default_controllers",
    "evaluate",
    "figures",
    "finished_episodes",
    "main",
    "parse_counts",
    "run_controller",
    "trajectory_pair",
]

if __name__ == "__main__":
    raise SystemExit(main())
