"""``OfflineDesignerEnv``: the offline scenario as a multi-agent group of one, the designer.

:class:`envopt.torchrl.OfflineEnvOptEnv` keeps TorchRL's single-agent layout (``observation``,
``action`` and ``reward`` at the root): the offline scenario has one decision maker, the
centralized designer, who moves the obstacle whose turn it is. BenchMARL (and TorchRL's
multi-agent losses) read every agent's data under a group key, with an agent dimension, so this
env nests the same data under ``(group, …)`` with N = 1 agent named ``"designer"``:
``(group, "observation")`` f32 [B, 1, P·H·W] (the planes of ``OfflineEnvOptEnv``, flattened in
``(plane, row, column)`` order, so that an MLP reads them), ``(group, "action")`` int64 [B, 1]
(the move, 0..4, ``Categorical``), ``(group, "reward")`` f32 [B, 1, 1], and ``done`` /
``terminated`` / ``truncated`` bool [B, 1] at the root as before. Everything else (seeds,
``finished``, ``timing``, shards) is ``OfflineEnvOptEnv``'s.

Imports only TorchRL: usable without BenchMARL.
"""

from typing import Any

import torch
from tensordict import TensorDict
from torchrl.data import Categorical, Composite, TensorSpec, Unbounded

from ..torchrl import OfflineEnvOptEnv
from ..torchrl.env import RESERVED
from ..torchrl.offline import MOVES

GROUP = "agents"
DESIGNER = "designer"


class OfflineDesignerEnv(OfflineEnvOptEnv):
    """``OfflineEnvOptEnv`` with its data under ``(group, …)``, one agent (layout: see the module).

    ``group``: the group's name (``"agents"``, BenchMARL's and TorchRL's default); every other
    argument is ``OfflineEnvOptEnv``'s."""

    def __init__(self, *args: Any, group: str = GROUP, **kwargs: Any) -> None:
        if group in RESERVED:
            raise ValueError(f"group name {group!r} is a root key of the tensordicts: choose another")
        super().__init__(*args, **kwargs)
        B, device = self.batch_size[0], self.device
        self.group = group
        self.agent_names = [DESIGNER]
        self.group_map = {group: [DESIGNER]}
        self.observation_width = self.planes * self.grid[0] * self.grid[1]

        def nested(key: str, spec: TensorSpec) -> Composite:
            return Composite({group: Composite({key: spec}, shape=(B, 1), device=device)}, shape=(B,), device=device)

        self.full_observation_spec = nested("observation", Unbounded(shape=torch.Size((B, 1, self.observation_width)), dtype=torch.float32, device=device))
        self.full_action_spec = nested("action", Categorical(MOVES, shape=torch.Size((B, 1)), dtype=torch.int64, device=device))
        self.full_reward_spec = nested("reward", Unbounded(shape=torch.Size((B, 1, 1)), dtype=torch.float32, device=device))

    @property
    def n_agents(self) -> int:
        """One: the designer (``VmasEnv.n_agents``)."""
        return 1

    def _nest(self, flat: TensorDict) -> TensorDict:
        B = self.batch_size[0]
        values = {"observation": flat.get("observation").reshape(B, 1, self.observation_width)}
        if "reward" in flat.keys():
            values["reward"] = flat.get("reward").reshape(B, 1, 1)
        out = TensorDict({k: flat.get(k) for k in ("done", "terminated", "truncated")}, batch_size=self.batch_size, device=self.device)
        out.set(self.group, TensorDict(values, batch_size=(B, 1), device=self.device))
        return out

    def _reset(self, tensordict: TensorDict | None = None, **kwargs: object) -> TensorDict:
        return self._nest(super()._reset(tensordict, **kwargs))

    def _step(self, tensordict: TensorDict) -> TensorDict:
        B = self.batch_size[0]
        action = tensordict.get((self.group, "action")).reshape(B)
        return self._nest(super()._step(TensorDict({"action": action}, batch_size=self.batch_size, device=self.device)))
