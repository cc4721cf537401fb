"""The online scenario as a PettingZoo ``ParallelEnv``: the agents are the obstacles."""

import collections

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike
from pettingzoo import ParallelEnv

from ..client import DEFAULT_ENDPOINT, Client
from ..daemon import SpawnedDaemon, release
from ..state import AGENT_COLUMNS, OBSTACLE_COLUMNS
from . import EPISODE_INFO
from . import render as R
from ._args import open_world, window_for, with_max_cycles


class OnlineParallelEnv(ParallelEnv):
    """Obstacles of one world of the daemon at ``endpoint`` (or of a private daemon with
    ``spawn_daemon=True``). ``obstacles`` is the number of obstacles (the paper uses 10..18);
    ``max_cycles`` the episode's length in steps (the scenario's ``max_steps``, 500 by
    default), after which every agent is truncated; ``config`` is extra TOML for the
    ``[online]`` table."""

    metadata = {"name": "envopt_online_v0", "render_modes": ["human", "rgb_array"], "is_parallelizable": True, "render_fps": 10}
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
        self._init_args = {
            "obstacles": obstacles, "endpoint": endpoint, "namespace": namespace, "spawn_daemon": spawn_daemon,
            "render_mode": render_mode, "config": config, "timeout": timeout, "max_cycles": max_cycles,
        }  # fmt: skip
        config = with_max_cycles(config, max_cycles, "max_steps", 1_000_000, "episode length")
        if not 1 <= int(obstacles) <= 100_000:
            raise ValueError(f"obstacles must lie in 1..100000, got {obstacles}")
        self._window = window_for(self.metadata, render_mode)
        self.render_mode = render_mode
        self.spec = open_world(self, endpoint, namespace, spawn_daemon, timeout, "online_continuous", f"[online]\nobstacles = {int(obstacles)}\n{config}")
        m = self.spec["obstacles"]
        self.possible_agents = [f"obstacle_{j}" for j in range(m)]
        self.agents = []
        width = self.spec["observation"]["width"]
        high = self.spec["action"]["high"]
        # The same space objects on every call, as PettingZoo asks.
        # Finite bounds from the scenario's geometry (the spec's low/high: SuperSuit's
        # normalize_obs_v0 needs them); the state shares them.
        o_low, o_high = self.spec["observation"].get("low"), self.spec["observation"].get("high")
        o_low, o_high = (-np.inf, np.inf) if o_low is None or o_high is None else (float(o_low), float(o_high))
        self._observation_spaces = {a: spaces.Box(o_low, o_high, (width,), np.float32) for a in self.possible_agents}
        n = int(self.spec["agents"])
        self.state_space = spaces.Box(o_low, o_high, (n * len(AGENT_COLUMNS) + m * len(OBSTACLE_COLUMNS),), np.float32)
        self._action_spaces = {a: spaces.Box(-high, high, (2,), np.float32) for a in self.possible_agents}
        self._episode = 0
        self._step = 0
        self._seeds = np.random.default_rng()
        self._trails = collections.deque(maxlen=R.TRAIL)

    # Pickling (SuperSuit's and SB3's vector envs copy the env that way): a copy keeps the
    # construction arguments only, and builds its own session and world where it is unpickled,
    # in the process that uses it. A copy of an env with spawn_daemon=True starts its own daemon.
    def __getstate__(self) -> dict:
        return {"init_args": dict(self._init_args)}

    def __setstate__(self, state: dict) -> None:
        self.__init__(**state["init_args"])

    @property
    def np_random(self) -> np.random.Generator:
        """The generator the episodes' seeds are drawn from (reseeded by ``reset(seed=…)``)."""
        return self._seeds

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    def _split(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        return {a: rows[j] for j, a in enumerate(self.possible_agents)}

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        if seed is not None:
            self._seeds = np.random.default_rng(seed)
        episode_seed = int(seed) if seed is not None else int(self._seeds.integers(2**62))
        obs, self._episode = self.client.reset(self.world, episode_seed)
        self._step = 0
        self.agents = list(self.possible_agents)
        self._trails.clear()
        if self.render_mode == "human":
            self.render()
        return self._split(obs.copy()), {a: {} for a in self.agents}

    def step(self, actions: dict[str, ArrayLike | None]) -> tuple[dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict]]:
        if not self.agents:
            raise RuntimeError("step() after the episode ended: call reset()")
        rows = np.zeros((len(self.possible_agents), 2), np.float32)
        for j, a in enumerate(self.possible_agents):
            if a in actions and actions[a] is not None:
                rows[j] = actions[a]
        obs, rewards, outcome = self.client.step(self.world, self._episode, self._step, rows)
        self._step = outcome["step"]
        done_t, done_u = bool(outcome["terminated"]), bool(outcome["truncated"])
        agents = self.agents
        blocked = set(outcome["info"]["blocked"])
        observations = {a: obs[j].copy() for j, a in enumerate(self.possible_agents) if a in agents}
        rew = {a: float(rewards[j]) for j, a in enumerate(self.possible_agents) if a in agents}
        summary = outcome["info"].get("episode")
        infos = {a: {"blocked": j in blocked, **({EPISODE_INFO: summary} if summary else {})} for j, a in enumerate(self.possible_agents) if a in agents}
        terminations = {a: done_t for a in agents}
        truncations = {a: done_u for a in agents}
        if self.render_mode is not None:
            agents, obstacles = self._state()  # one request: the trail's point and the window's frame
            self._trails.append(agents[:, :2].copy())
            if self.render_mode == "human":
                self._render(agents, obstacles)
        if done_t or done_u:
            self.agents = []
        return observations, rew, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The world's global state, flat: every agent's ``AGENT_COLUMNS`` (x, y, vx, vy,
        radius, goal x, goal y), then every obstacle's ``OBSTACLE_COLUMNS`` (x, y, vx, vy, half
        width, half height), from the daemon's snapshot (one request)."""
        agents, obstacles = self._state()
        return np.concatenate([agents.reshape(-1), obstacles.reshape(-1)]).astype(np.float32, copy=False)

    def _state(self) -> tuple[np.ndarray, np.ndarray]:
        s = self.client.state(self.world)
        return s.agents, s.obstacles

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        return self._render(*self._state())

    def _render(self, agents: np.ndarray, obstacles: np.ndarray) -> np.ndarray | None:
        trails = [np.array([t[i] for t in self._trails]) for i in range(len(agents))] if self._trails else []
        return R.present(self._window, R.draw(self.spec["bounds"], agents, obstacles, trails))

    def close(self) -> None:
        R.close(getattr(self, "_window", None))
        self._window = None
        release(getattr(self, "client", None), getattr(self, "_daemon", None), [getattr(self, "world", "")])
        self._daemon = None
