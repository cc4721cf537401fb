"""``offline_v0``: the paper's offline scenario (§V-A); obstacles take turns within a round."""

from typing import Any

from pettingzoo import AECEnv
from pettingzoo.utils import wrappers

from .offline import OfflineAECEnv


def env(**kwargs: Any) -> AECEnv:
    """The wrapped :class:`OfflineAECEnv` (bounds and call order checked); kwargs as its."""
    e = OfflineAECEnv(**kwargs)
    e = wrappers.AssertOutOfBoundsWrapper(e)
    return wrappers.OrderEnforcingWrapper(e)


raw_env = OfflineAECEnv

__all__ = ["env", "raw_env"]
