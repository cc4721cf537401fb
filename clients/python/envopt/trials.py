"""The trial seeds: validation trials to choose on, test trials to report on.

A trial is an episode seed; the same seed gives every method the same agents, obstacles and
goals, so methods are compared paired, trial by trial. Two ranges keep choosing apart from
reporting:

- **validation**, seeds 1 000 000 on: every setting, budget, lever and hold is chosen on these
  (the defaults of December 2026 were, on the first 20; the demo and the sweep evaluate on them);
- **test**, seeds 7 000 000 on: the headline tables only. Nothing is chosen on them: a table on
  the test range is run once the choices are made, and reported as it comes out.

Training draws its episodes' seeds from ``[0, 2**62)`` by its own generator, so a training
episode meets one of 10 000 trials of either range with a chance of about 1e-14 per episode.
"""

import argparse
from collections.abc import Mapping
from types import MappingProxyType

VALIDATION = 1_000_000
TEST = 7_000_000
# The most trials a range holds before it would run into the next one's seeds.
MAX_TRIALS = TEST - VALIDATION
SPLITS: Mapping[str, int] = MappingProxyType({"validation": VALIDATION, "test": TEST})


def first_seed(split: str) -> int:
    """The seed of trial 0 of ``split``; a ``ValueError`` names the known splits otherwise."""
    try:
        return SPLITS[split]
    except KeyError:
        raise ValueError(f"unknown trial split {split!r} (known: {', '.join(SPLITS)})") from None


def split_of(seed: int, trials: int) -> str:
    """The split that trials ``seed … seed + trials − 1`` lie in, or ``custom``."""
    for name, first in SPLITS.items():
        if first <= seed and seed + trials <= first + MAX_TRIALS:
            return name
    return "custom"


def describe(seed: int, trials: int) -> str:
    """``validation trials, seeds 1000000..1000019`` (for tables)."""
    split = split_of(seed, trials)
    label = f"{split} trials" if split != "custom" else "trials outside both splits"
    return f"{label}, seeds {seed}..{seed + trials - 1}"


def add_arguments(parser: "argparse.ArgumentParser | argparse._ArgumentGroup", seed_flag: str = "--seed", what: str = "trial 0") -> None:
    """``--split`` (validation by default) and ``seed_flag``, the seed of ``what`` instead of the
    split's first; :func:`resolve` turns the two into the first seed."""
    parser.add_argument(
        "--split",
        choices=list(SPLITS),
        default="validation",
        help=f"the trial range: validation (seeds {VALIDATION} on, where settings are chosen; the default) or test (seeds {TEST} on, to report on only)",
    )
    parser.add_argument(seed_flag, type=int, default=None, help=f"seed of {what} instead of the split's first")


def resolve(split: str, seed: "int | None") -> int:
    """The first trial's seed: ``seed`` when given, else ``split``'s first (:func:`first_seed`)."""
    return first_seed(split) if seed is None else int(seed)
