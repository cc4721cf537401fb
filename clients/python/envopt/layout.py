"""The online observation row's layout: the one place that knows where each part of a row sits.

Both the numpy policy (:mod:`envopt.policy`) and the torch models (:mod:`envopt.learn.models`)
read rows through it, numpy arrays and torch tensors alike (slices, reshapes and a sort only).
Importing it does not import torch.
"""

from typing import TYPE_CHECKING, Any, TypeVar, overload

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    import torch

# The observation row (own features, per agent, per obstacle, per neighbour).
OWN, AGENT, OBSTACLE, NEIGHBOUR = 6, 8, 6, 9

# Observation rows, numpy or torch: what split_rows slices.
_Rows = TypeVar("_Rows", "NDArray[Any]", "torch.Tensor")


def split_rows(obs: _Rows, max_agents: int, max_obstacles: int) -> tuple[_Rows, _Rows, _Rows, _Rows, _Rows]:
    """The parts of flat observation rows [..., D], numpy arrays and torch tensors alike (slices
    and reshapes only): own [..., 6], agents [..., A, 8], agent mask [..., A], obstacles
    [..., O, 6], obstacle mask [..., O]. The one place that knows the daemon's row layout."""
    lead, k = obs.shape[:-1], OWN
    agents = obs[..., k : k + max_agents * AGENT].reshape(*lead, max_agents, AGENT)
    k += max_agents * AGENT
    agent_mask = obs[..., k : k + max_agents]
    k += max_agents
    obstacles = obs[..., k : k + max_obstacles * OBSTACLE].reshape(*lead, max_obstacles, OBSTACLE)
    k += max_obstacles * OBSTACLE
    return obs[..., :OWN], agents, agent_mask, obstacles, obs[..., k : k + max_obstacles]


@overload
def within_graph(scaled_offsets: "NDArray[np.floating[Any]]", keep: int) -> "NDArray[np.bool_]": ...
@overload
def within_graph(scaled_offsets: "torch.Tensor", keep: int) -> "torch.Tensor": ...
def within_graph(scaled_offsets: "NDArray[np.floating[Any]] | torch.Tensor", keep: int) -> "NDArray[np.bool_] | torch.Tensor":
    """Who hears whom, numpy arrays and torch tensors alike: offsets [..., M, M, 2] = (p_j − p_i) /
    radius → bool [..., M, M], j within the radius of i (|offset|² ≤ 1), not i itself, and among
    the ``keep`` nearest (ties by index): the obstacles the daemon lists in i's observation."""
    d2 = (scaled_offsets**2).sum(-1)
    m = d2.shape[-1]
    if hasattr(d2, "masked_fill"):  # torch
        import torch

        eye = torch.eye(m, dtype=torch.bool, device=d2.device)
        within = (d2 <= 1.0) & ~eye
        if m - 1 <= keep:
            return within
        order = torch.argsort(d2.masked_fill(~within, float("inf")), dim=-1, stable=True)
        rank = torch.argsort(order, dim=-1, stable=True)
    else:
        within = (d2 <= 1.0) & ~np.eye(m, dtype=bool)
        if m - 1 <= keep:
            return within
        order = np.argsort(np.where(within, d2, np.inf), axis=-1, kind="stable")
        rank = np.argsort(order, axis=-1, kind="stable")
    return within & (rank < keep)
