"""``online_v0``: the paper's online scenario (§V-B); the agents are the obstacles."""

from .online import OnlineParallelEnv


def parallel_env(**kwargs) -> OnlineParallelEnv:
    """An :class:`OnlineParallelEnv`; kwargs as its."""
    return OnlineParallelEnv(**kwargs)


raw_env = OnlineParallelEnv

__all__ = ["parallel_env", "raw_env"]
