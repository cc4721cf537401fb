"""``python -m envopt.train``: PPO training, in :mod:`envopt.learn.train` (the ``torch`` extra's
side of the package). This alias keeps the command and the names callers import from here."""

if __name__ == "__main__":  # the pinned kernels first: numpy, MKL and the loader read them at start
    from .cpu import reexec_pinned

    reexec_pinned("python -m envopt.train")

from .learn.train import GROUP, METRICS, Trainer, build_networks, load_checkpoint, main, make_actor, make_loss, make_value, save_atomic  # noqa: E402

__all__ = ["GROUP", "METRICS", "Trainer", "build_networks", "load_checkpoint", "main", "make_actor", "make_loss", "make_value", "save_atomic"]

if __name__ == "__main__":
    raise SystemExit(main())
