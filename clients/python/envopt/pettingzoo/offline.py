"""The offline scenario as a PettingZoo ``AECEnv``: the obstacles take turns moving one cell.

Every observation is the (4 + 2n)-channel grid (obstacles, starts, goals, whose turn, then
each agent's start and goal plane; layout in protocol/README.md), the same for all obstacles; actions are ``Discrete(5)``: 0 stay, 1 +x, 2 −x, 3 +y, 4 −y. After the last design
turn the daemon runs the agents' navigation and every obstacle receives SPL + PCTSpeed.
"""

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv

from ..client import DEFAULT_ENDPOINT, Client
from ..daemon import SpawnedDaemon, release
from . import EPISODE_INFO
from . import render as R
from ._args import open_world, window_for, with_max_cycles


class OfflineAECEnv(AECEnv):
    metadata = {"name": "envopt_offline_v0", "render_modes": ["human", "rgb_array"], "is_parallelizable": False, "render_fps": 4}
    # Set by open_world.
    client: Client
    _daemon: SpawnedDaemon | None
    world: str

    def __init__(
        self,
        obstacles: int = 10,
        endpoint: str = DEFAULT_ENDPOINT,
        namespace: str = "default",
        spawn_daemon: bool = False,
        render_mode: str | None = None,
        config: str = "",
        timeout: float = 10.0,
        max_cycles: int | None = None,
    ) -> None:
        super().__init__()
        self._init_args = {
            "obstacles": obstacles, "endpoint": endpoint, "namespace": namespace, "spawn_daemon": spawn_daemon,
            "render_mode": render_mode, "config": config, "timeout": timeout, "max_cycles": max_cycles,
        }  # fmt: skip
        # A cycle is one move of every obstacle: the scenario's design rounds.
        config = with_max_cycles(config, max_cycles, "rounds", 10_000, "number of design rounds")
        self._window = window_for(self.metadata, render_mode)
        self.render_mode = render_mode
        self.spec = open_world(self, endpoint, namespace, spawn_daemon, timeout, "offline_grid", f"[offline]\nobstacles = {int(obstacles)}\n{config}")
        m = self.spec["obstacles"]
        self.possible_agents = [f"obstacle_{j}" for j in range(m)]
        g = self.spec["grid"]  # the design grid and its turn order, from the daemon
        self._grid_shape = (int(g["planes"]), int(g["height"]), int(g["width"]))
        self._observation_spaces = {a: spaces.Box(0.0, 1.0, self._grid_shape, np.float32) for a in self.possible_agents}
        self._action_spaces = {a: spaces.Discrete(5) for a in self.possible_agents}
        self._seeds = np.random.default_rng()
        self.agents = []

    # Pickling (SuperSuit's and SB3's vector envs copy the env that way): a copy keeps the
    # construction arguments only, and builds its own session and world where it is unpickled,
    # in the process that uses it. A copy of an env with spawn_daemon=True starts its own daemon.
    def __getstate__(self) -> dict:
        return {"init_args": dict(self._init_args)}

    def __setstate__(self, state: dict) -> None:
        self.__init__(**state["init_args"])

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._action_spaces[agent]

    def observe(self, agent: str) -> np.ndarray:
        return self._grid.copy()

    def reset(self, seed: int | None = None, options: dict | None = None) -> None:
        if seed is not None:
            self._seeds = np.random.default_rng(seed)
        episode_seed = int(seed) if seed is not None else int(self._seeds.integers(2**62))
        obs, self._episode = self.client.reset(self.world, episode_seed)
        self._step_index = 0
        self._grid = obs.reshape(self._grid_shape).copy()
        self.agents = list(self.possible_agents)
        self.rewards = {a: 0.0 for a in self.agents}
        self._cumulative_rewards = {a: 0.0 for a in self.agents}
        self.terminations = {a: False for a in self.agents}
        self.truncations = {a: False for a in self.agents}
        self.infos = {a: {} for a in self.agents}
        self.agent_selection = self._mover(0)
        if self.render_mode == "human":
            self.render()

    def _mover(self, turn: int) -> str:
        """The agent whose turn ``turn`` is, by the spec's turn order."""
        order = self.spec["grid"]["turn_order"]
        return self.possible_agents[order[turn % len(order)]]

    def step(self, action: int | None) -> None:
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        self._cumulative_rewards[agent] = 0.0
        obs, rewards, outcome = self.client.step(self.world, self._episode, self._step_index, np.array([[float(action)]], np.float32))  # pyright: ignore[reportArgumentType] -- a live agent's action is a move (None is for the dead, above)
        self._step_index = outcome["step"]
        self._grid = obs.reshape(self._grid_shape).copy()
        self.rewards = {a: float(rewards[j]) for j, a in enumerate(self.possible_agents) if a in self.agents}
        if outcome["terminated"] or outcome["truncated"]:
            for a in self.agents:
                self.terminations[a] = bool(outcome["terminated"])
                self.truncations[a] = bool(outcome["truncated"])
                if outcome["info"].get("episode"):
                    self.infos[a] = {EPISODE_INFO: outcome["info"]["episode"]}
        else:
            self.agent_selection = self._mover(self._step_index)
        self._accumulate_rewards()
        if self.render_mode == "human":
            self.render()

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        s = self.client.state(self.world)
        return R.present(self._window, R.draw(self.spec["bounds"], s.agents, s.obstacles))

    def close(self) -> None:
        R.close(getattr(self, "_window", None))
        self._window = None
        release(getattr(self, "client", None), getattr(self, "_daemon", None), [getattr(self, "world", "")])
        self._daemon = None
