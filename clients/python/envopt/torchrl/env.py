"""``EnvOptEnv``: B worlds of the online scenario stepped in one request per step.

Layout of the tensordicts (batch size ``[B]``, M obstacles, D observation values):
``("obstacles", "observation")`` f32 [B, M, D], ``("obstacles", "action")`` f32 [B, M, 2]
(desired velocity, within ± the obstacles' speed limit), ``("obstacles", "reward")`` f32
[B, M, 1], and ``done`` / ``terminated`` / ``truncated`` bool [B, 1] (the episode of a world ends
for all its obstacles at once). A world that is done is not stepped again until TorchRL resets
it (``_reset`` mask).

Finished episodes, explicit seeds (``reset_worlds``) and timing: see
:class:`envopt.torchrl._batch.WorldBatch`.
"""

import time
from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded

from ..client import DEFAULT_ENDPOINT
from ._batch import WorldBatch

GROUP = "obstacles"


class EnvOptEnv(WorldBatch):
    """``num_worlds`` worlds of the online scenario with ``obstacles`` obstacles each (tensordict layout: see the module).

    ``endpoints=[…]`` or ``namespaces=[…]`` spread the worlds over several daemons, stepped at
    the same time, with the results of one daemon (see :mod:`envopt.torchrl._batch`)."""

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
    ) -> None:
        toml = f"[online]\nobstacles = {int(obstacles)}\n{config}"
        spec = self._open(num_worlds, "trl", "online_continuous", toml, endpoint, namespace, spawn_daemon, timeout, device, endpoints, namespaces)
        B, M, D = int(num_worlds), spec["obstacles"], spec["observation"]["width"]
        self.num_obstacles, self.observation_width = M, D
        high = float(spec["action"]["high"])
        self.full_observation_spec = Composite(
            {GROUP: Composite(observation=Unbounded(shape=(B, M, D), dtype=torch.float32, device=device), shape=(B, M))}, shape=(B,), device=device
        )
        self.full_action_spec = Composite(
            {GROUP: Composite(action=Bounded(low=-high, high=high, shape=(B, M, 2), dtype=torch.float32, device=device), shape=(B, M))},
            shape=(B,),
            device=device,
        )
        self.full_reward_spec = Composite(
            {GROUP: Composite(reward=Unbounded(shape=(B, M, 1), dtype=torch.float32, device=device), shape=(B, M))}, shape=(B,), device=device
        )
        self._obs = np.zeros((B, M, D), np.float32)

    def _reset(self, tensordict: TensorDict | None = None, **kwargs) -> TensorDict:
        B, M = self.batch_size[0], self.num_obstacles
        group = TensorDict({"observation": self._reset_worlds(tensordict)}, batch_size=(B, M))
        return TensorDict({GROUP: group, **self._reset_flags()}, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDict) -> TensorDict:
        t0 = time.perf_counter()
        B, M = self.batch_size[0], self.num_obstacles
        actions = tensordict.get((GROUP, "action")).detach().cpu().numpy().astype(np.float32, copy=False).reshape(B, M, 2)
        live, obs, rew = self._step_worlds(actions, 2)
        rewards = np.zeros((B, M, 1), np.float32)
        if len(live):
            rewards[live, :, 0] = rew
        group = TensorDict({"observation": self._observations_after(live, obs), "reward": torch.as_tensor(rewards, device=self.device)}, batch_size=(B, M))
        out = TensorDict({GROUP: group, **self._flags()}, batch_size=self.batch_size, device=self.device)
        self.timing["step_s"] += time.perf_counter() - t0
        return out
