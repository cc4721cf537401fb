"""``OfflineEnvOptEnv``: B worlds of the offline scenario (paper §V-A) stepped in one request.

The centralized designer sees the whole grid and, at each step, moves the obstacle whose turn it
is by one cell. Layout (batch size ``[B]``): ``observation`` f32 [B, P, H, W] with P = 4 + 2n
for n agents (planes: 0 obstacles, 1 agent starts, 2 goals, 3 the obstacle to move, then agent
i's start 4 + 2i and its goal 5 + 2i, and with ``corridor_plane = true`` each cell's corridor
contacts in plane 4 + 2n, as the daemon's spec says), ``action`` int64 [B] (0 stay, 1 +x, 2 −x, 3 +y,
4 −y), ``reward`` f32 [B, 1] and ``done`` / ``terminated`` / ``truncated`` bool [B, 1]. The
reward is the moving obstacle's: β times its penalty for a stopped move, plus, on the last
design step (when the daemon runs the navigation), the team reward SPL + PCTSpeed.

Finished episodes, explicit seeds (``reset_worlds``) and timing: see
:class:`envopt.torchrl._batch.WorldBatch`.
"""

import time
from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Categorical, Composite, Unbounded

from ..client import DEFAULT_ENDPOINT
from ._batch import WorldBatch

MOVES = 5
# Planes before the per-agent ones: obstacles, starts, goals, the mover.
SHARED_PLANES = 4


class OfflineEnvOptEnv(WorldBatch):
    """``num_worlds`` worlds of the offline scenario, one design turn per step (layout: see the module)."""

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
        offline: str = "",
    ) -> None:
        # ``offline``: more keys of the [offline] table (``TrainConfig.offline_toml``: rounds,
        # guidance); ``config``: further tables ([rewards]).
        toml = f"[offline]\nobstacles = {int(obstacles)}\n{offline}\n{config}"
        spec = self._open(num_worlds, "trl-off", "offline_grid", toml, endpoint, namespace, spawn_daemon, timeout, device, endpoints, namespaces)
        g = spec["grid"]  # the design grid and its turn order, from the daemon
        planes, height, width = int(g["planes"]), int(g["height"]), int(g["width"])
        agents = int(spec["agents"])
        corridor = bool(g.get("corridor_plane", False))
        if planes * height * width != int(spec["observation"]["width"]) or planes != SHARED_PLANES + 2 * agents + corridor:
            self.close()
            raise ValueError(
                f"the offline observation ({spec['observation']['width']} values, {planes} planes) is not {SHARED_PLANES} + 2 × {agents}"
                f"{' + 1' if corridor else ''} planes of {height}×{width}"
            )
        B = int(num_worlds)
        self.planes, self.grid = planes, (height, width)
        self.num_obstacles = int(spec["obstacles"])
        self._turn_order = np.asarray(g["turn_order"], np.int64)
        shape = (B, planes, height, width)
        self.observation_spec = Composite(
            observation=Unbounded(shape=torch.Size(shape), dtype=torch.float32, device=device), shape=(B,), device=torch.device(device)
        )
        self.action_spec = Categorical(MOVES, shape=torch.Size((B,)), dtype=torch.int64, device=device)
        self.reward_spec = Unbounded(shape=torch.Size((B, 1)), dtype=torch.float32, device=device)
        self._obs = np.zeros(shape, np.float32)

    def _reset(self, tensordict: TensorDict | None = None, **kwargs: object) -> TensorDict:
        return TensorDict({"observation": self._reset_worlds(tensordict), **self._reset_flags()}, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDict) -> TensorDict:
        t0 = time.perf_counter()
        B = self.batch_size[0]
        actions = tensordict.get("action").detach().cpu().numpy().reshape(B)
        bad = (actions < 0) | (actions >= MOVES)
        if bad.any():
            raise ValueError(f"offline actions are moves 0..{MOVES - 1}, got {actions[bad][:5]}")
        movers = self._turn_order[self._steps % len(self._turn_order)]  # the spec's turn order
        live, obs, rew = self._step_worlds(actions.astype(np.float32).reshape(B, 1, 1), 1)
        rewards = np.zeros((B, 1), np.float32)
        if len(live):
            rewards[live, 0] = rew[np.arange(len(live)), movers[live]]  # pyright: ignore[reportOptionalSubscript] -- None only when no world is live
        out = TensorDict(
            {"observation": self._observations_after(live, obs), "reward": torch.as_tensor(rewards, device=self.device), **self._flags()},
            batch_size=self.batch_size,
            device=self.device,
        )
        self.timing["step_s"] += time.perf_counter() - t0
        return out
