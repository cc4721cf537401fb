"""``envopt.config``: the training settings, in :mod:`envopt.learn.config` (the ``torch`` extra's
side of the package, though this module itself needs no torch). This alias keeps the names
callers import from here."""

from .learn.config import OFFLINE_DEFAULTS, SAVED_BEFORE, TrainConfig, add_arguments, defaults, from_arguments, given_flags, read_file

__all__ = ["OFFLINE_DEFAULTS", "SAVED_BEFORE", "TrainConfig", "add_arguments", "defaults", "from_arguments", "given_flags", "read_file"]
