"""``online_v0``: the paper's online scenario (§V-B); the agents are the obstacles."""

from typing import Any

from pettingzoo import AECEnv
from pettingzoo.utils.conversions import parallel_to_aec

from .online import OnlineParallelEnv


def parallel_env(**kwargs: Any) -> OnlineParallelEnv:
    """An :class:`OnlineParallelEnv`; kwargs as its."""
    return OnlineParallelEnv(**kwargs)


def env(**kwargs: Any) -> AECEnv:
    """The same environment as an ``AECEnv`` (PettingZoo's ``parallel_to_aec``): the obstacles
    act in turn, and the world steps once all have acted."""
    return parallel_to_aec(OnlineParallelEnv(**kwargs))


raw_env = OnlineParallelEnv

__all__ = ["env", "parallel_env", "raw_env"]
