"""``EnvOptEnv``: B worlds of the online scenario stepped in one request per step.

The learning agents are the obstacles, named ``obstacle_0`` … ``obstacle_{M-1}`` as in
:mod:`envopt.pettingzoo.online_v0` (``agent_names``, ``n_agents``). They are grouped as
``group_map`` says, the same argument as TorchRL's ``PettingZooWrapper`` and ``VmasEnv``: by
default all of them in the group ``"obstacles"``; ``MarlGroupMapType.ALL_IN_ONE_GROUP`` puts them
in ``"agents"`` (the group of TorchRL's multi-agent tutorials), ``ONE_GROUP_PER_AGENT`` one group
per obstacle, and a dict ``{group: [agent names]}`` any split. ``EnvOptEnv(group_map=G)`` has
the groups and per-group keys of ``PettingZooWrapper(online_v0.parallel_env(...), group_map=G)``.

Layout of the tensordicts (batch size ``[B]``, a group of N obstacles, D observation values):
``(group, "observation")`` f32 [B, N, D], ``(group, "action")`` f32 [B, N, 2] (desired
velocity, within ± the obstacles' speed limit), ``(group, "reward")`` f32 [B, N, 1], and
``done`` / ``terminated`` / ``truncated`` bool [B, 1] at the root, as in ``VmasEnv`` (the
episode of a world ends for all its obstacles at once; TorchRL's multi-agent PPO expands them
into the group). A world that is done is not stepped again until TorchRL resets it (``_reset``
mask). ``render()`` draws a world (see :meth:`envopt.torchrl._batch.WorldBatch.render`).

Finished episodes, explicit seeds (``reset_worlds``) and timing: see
:class:`envopt.torchrl._batch.WorldBatch`.
"""

import time
from collections.abc import Callable, Sequence

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, TensorSpec, Unbounded
from torchrl.envs.utils import MarlGroupMapType, check_marl_grouping

from ..client import DEFAULT_ENDPOINT
from ._batch import WorldBatch

# The default group (the keys ``("obstacles", …)`` that envopt's training reads).
GROUP = "obstacles"
# Root keys that a group may not be named after.
RESERVED = ("done", "terminated", "truncated", "_reset")


def agent_names(obstacles: int) -> list[str]:
    """The obstacles' names, those of :mod:`envopt.pettingzoo.online_v0` (``possible_agents``)."""
    return [f"obstacle_{j}" for j in range(int(obstacles))]


def resolve_group_map(group_map: MarlGroupMapType | dict[str, list[str]] | None, names: list[str]) -> dict[str, list[str]]:
    """``group_map`` (None, a ``MarlGroupMapType`` or a dict) as ``{group: [agent names]}``,
    checked by TorchRL's ``check_marl_grouping``."""
    resolved: dict[str, list[str]]
    if group_map is None:
        resolved = {GROUP: list(names)}
    elif isinstance(group_map, MarlGroupMapType):
        resolved = group_map.get_group_map(list(names))  # pyright: ignore[reportAssignmentType] -- torchrl leaves it unannotated (inferred optional); both members give a map
    elif isinstance(group_map, dict):
        resolved = {str(g): [str(a) for a in agents] for g, agents in group_map.items()}
    else:
        raise TypeError(f"group_map is a MarlGroupMapType or a dict of group name -> agent names, got {type(group_map).__name__}")
    check_marl_grouping(resolved, list(names))
    clash = [g for g in resolved if g in RESERVED]
    if clash:
        raise ValueError(f"group name {clash[0]!r} is a root key of the tensordicts: choose another")
    return resolved


class EnvOptEnv(WorldBatch):
    """``num_worlds`` worlds of the online scenario with ``obstacles`` obstacles each (tensordict layout: see the module).

    ``max_steps``: the episode's length in steps (the scenario's ``max_steps``, 500 by default),
    after which a world is truncated. ``group_map``: how the obstacles are grouped (see the
    module). ``endpoints=[…]`` or ``namespaces=[…]`` spread the worlds over several daemons,
    stepped at the same time, with the results of one daemon (see :mod:`envopt.torchrl._batch`)."""

    def __init__(
        self,
        num_worlds: int = 1,
        obstacles: int = 10,
        endpoint: str = DEFAULT_ENDPOINT,
        namespace: str = "default",
        spawn_daemon: bool = False,
        config: str = "",
        timeout: float = 10.0,
        device: str | torch.device = "cpu",
        endpoints: Sequence[str] | None = None,
        namespaces: Sequence[str] | None = None,
        group_map: MarlGroupMapType | dict[str, list[str]] | None = None,
        max_steps: int | None = None,
    ) -> None:
        # Checked before any world is created: a bad group map costs no daemon request.
        names = agent_names(obstacles)
        groups = resolve_group_map(group_map, names)
        steps = "" if max_steps is None else f"max_steps = {int(max_steps)}\n"
        toml = f"[online]\nobstacles = {int(obstacles)}\n{steps}{config}"
        spec = self._open(num_worlds, "trl", "online_continuous", toml, endpoint, namespace, spawn_daemon, timeout, device, endpoints, namespaces)
        B, M, D = int(num_worlds), spec["obstacles"], spec["observation"]["width"]
        self.num_obstacles, self.observation_width = M, D
        self.agent_names = names
        self.agent_names_to_indices_map = {a: j for j, a in enumerate(names)}
        self.group_map = groups
        # Each group's rows in the obstacles' order; None for one group of every obstacle in
        # order (the default and ALL_IN_ONE_GROUP), whose tensors are the batch's, not copies.
        index = {g: np.array([self.agent_names_to_indices_map[a] for a in agents], np.int64) for g, agents in groups.items()}
        whole = len(groups) == 1 and np.array_equal(next(iter(index.values())), np.arange(M))
        self._whole = whole
        self._rows = {g: None if whole else i for g, i in index.items()}
        self._index = {g: None if whole else torch.as_tensor(i, device=device) for g, i in index.items()}
        high = float(spec["action"]["high"])

        def per_group(key: str, spec_of: Callable[[int], TensorSpec]) -> Composite:
            return Composite({g: Composite({key: spec_of(len(a))}, shape=(B, len(a))) for g, a in groups.items()}, shape=(B,), device=torch.device(device))

        self.full_observation_spec = per_group("observation", lambda n: Unbounded(shape=torch.Size((B, n, D)), dtype=torch.float32, device=device))
        self.full_action_spec = per_group("action", lambda n: Bounded(low=-high, high=high, shape=torch.Size((B, n, 2)), dtype=torch.float32, device=device))
        self.full_reward_spec = per_group("reward", lambda n: Unbounded(shape=torch.Size((B, n, 1)), dtype=torch.float32, device=device))
        self._obs = np.zeros((B, M, D), np.float32)

    @property
    def n_agents(self) -> int:
        """The number of learning agents (obstacles) per world, over all groups (``VmasEnv.n_agents``)."""
        return len(self.agent_names)

    def _groups(self, **values: torch.Tensor) -> dict[str, TensorDict]:
        """Each group's tensordict [B, N] of ``values`` [B, M, …] (the group's rows)."""
        B = self.batch_size[0]
        return {
            g: TensorDict({k: v if rows is None else v[:, rows] for k, v in values.items()}, batch_size=(B, len(self.group_map[g])))
            for g, rows in self._index.items()
        }

    def _reset(self, tensordict: TensorDict | None = None, **kwargs: object) -> TensorDict:
        groups = self._groups(observation=self._reset_worlds(tensordict))
        return TensorDict({**groups, **self._reset_flags()}, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDict) -> TensorDict:
        t0 = time.perf_counter()
        B, M = self.batch_size[0], self.num_obstacles
        if self._whole:
            actions = tensordict.get((next(iter(self._rows)), "action")).detach().cpu().numpy().astype(np.float32, copy=False).reshape(B, M, 2)
        else:
            actions = np.empty((B, M, 2), np.float32)
            for g, rows in self._rows.items():
                actions[:, rows] = tensordict.get((g, "action")).detach().cpu().numpy().reshape(B, len(self.group_map[g]), 2)
        live, obs, rew = self._step_worlds(actions, 2)
        rewards = np.zeros((B, M, 1), np.float32)
        if len(live):
            rewards[live, :, 0] = rew
        groups = self._groups(observation=self._observations_after(live, obs), reward=torch.as_tensor(rewards, device=self.device))
        out = TensorDict({**groups, **self._flags()}, batch_size=self.batch_size, device=self.device)
        self.timing["step_s"] += time.perf_counter() - t0
        return out
