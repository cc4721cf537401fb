"""``OfflineEnvOptEnv``: B worlds of the offline scenario (paper §V-A) stepped in one request.

The centralized designer sees the whole grid and, at each step, moves the obstacle whose turn it
is by one cell. Layout (batch size ``[B]``): ``observation`` f32 [B, 4, H, W] (planes: obstacles,
agent starts, goals, the obstacle to move), ``action`` int64 [B] (0 stay, 1 +x, 2 −x, 3 +y,
4 −y), ``reward`` f32 [B, 1] and ``done`` / ``terminated`` / ``truncated`` bool [B, 1]. The
reward is the moving obstacle's: β times its penalty for a stopped move, plus, on the last
design step (when the daemon runs the navigation), the team reward SPL + PCTSpeed.

Finished episodes are appended to ``env.finished`` and ``reset_worlds(seeds)`` starts explicit
episodes, as for :class:`envopt.torchrl.EnvOptEnv`.
"""

import uuid

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ..client import DEFAULT_ENDPOINT
from ..daemon import connect, release

MOVES = 5


class OfflineEnvOptEnv(EnvBase):
    def __init__(self, num_worlds=1, obstacles=10, endpoint=DEFAULT_ENDPOINT, namespace="default", spawn_daemon=False, config="", timeout=10.0, device="cpu"):
        super().__init__(device=device, batch_size=torch.Size([int(num_worlds)]))
        self.client, self._daemon = connect(endpoint, namespace, spawn_daemon, timeout)
        tag = uuid.uuid4().hex[:10]
        self.worlds = [f"trl-off-{tag}-{k}" for k in range(int(num_worlds))]
        toml = f"[offline]\nobstacles = {int(obstacles)}\n{config}"
        try:
            specs = [self.client.create(w, "offline_grid", toml) for w in self.worlds]
        except BaseException:
            self.close()
            raise
        spec = specs[0]
        self.world_spec = spec
        x0, y0, x1, y1 = spec["bounds"]
        width = int(spec["observation"]["width"])
        self.planes = 4
        cells = width // self.planes
        self.grid = (int(round(y1 - y0)), int(round(x1 - x0)))
        if self.grid[0] * self.grid[1] != cells:
            self.grid = (int(np.sqrt(cells)), int(np.sqrt(cells)))
        B = int(num_worlds)
        self.num_obstacles = int(spec["obstacles"])
        self.finished = []
        shape = (B, self.planes, *self.grid)
        self.observation_spec = Composite(observation=Unbounded(shape=shape, dtype=torch.float32, device=device), shape=(B,), device=device)
        self.action_spec = Categorical(MOVES, shape=(B,), dtype=torch.int64, device=device)
        self.reward_spec = Unbounded(shape=(B, 1), dtype=torch.float32, device=device)
        self.full_done_spec = Composite(
            done=Categorical(2, shape=(B, 1), dtype=torch.bool, device=device),
            terminated=Categorical(2, shape=(B, 1), dtype=torch.bool, device=device),
            truncated=Categorical(2, shape=(B, 1), dtype=torch.bool, device=device),
            shape=(B,),
            device=device,
        )
        self._episodes = np.zeros(B, np.int64)
        self._steps = np.zeros(B, np.int64)
        self._done = np.ones(B, bool)
        # How each world's episode ended, repeated while it waits for its reset (so that a world
        # truncated in an earlier held step of a FrameSkipTransform still reports truncation).
        self._ended = np.zeros((B, 2), bool)
        self._ended[:, 0] = True  # not reset yet: done
        self._obs = np.zeros(shape, np.float32)
        self._seeds = np.random.default_rng()
        self._explicit = None

    def _set_seed(self, seed):
        self._seeds = np.random.default_rng(seed)

    def reset_worlds(self, seeds):
        seeds = [int(s) for s in seeds]
        if len(seeds) != self.batch_size[0]:
            raise ValueError(f"reset_worlds needs {self.batch_size[0]} seeds (one per world), got {len(seeds)}")
        self._explicit = seeds
        try:
            return self.reset()
        finally:
            self._explicit = None

    def _reset(self, tensordict=None, **kwargs):
        B = self.batch_size[0]
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(B, -1).any(-1).cpu().numpy()
        todo = np.arange(B) if mask is None else np.flatnonzero(mask)
        for k in todo:
            seed = self._explicit[k] if self._explicit is not None else int(self._seeds.integers(2**62))
            obs, episode = self.client.reset(self.worlds[k], seed)
            self._obs[k] = obs.reshape(self._obs.shape[1:])
            self._episodes[k], self._steps[k], self._done[k] = episode, 0, False
            self._ended[k] = False
        zeros = torch.zeros((B, 1), dtype=torch.bool, device=self.device)
        return TensorDict({"observation": torch.as_tensor(self._obs.copy(), device=self.device), "done": zeros, "terminated": zeros.clone(), "truncated": zeros.clone()}, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict):
        B, m = self.batch_size[0], self.num_obstacles
        actions = tensordict.get("action").detach().cpu().numpy().reshape(B)
        if ((actions < 0) | (actions >= MOVES)).any():
            raise ValueError(f"offline actions are moves 0..{MOVES - 1}, got {actions[(actions < 0) | (actions >= MOVES)][:5]}")
        rewards = np.zeros(B, np.float32)
        terminated = self._ended[:, 0].copy()
        truncated = self._ended[:, 1].copy()
        live = np.flatnonzero(~self._done)
        if len(live):
            refs = [(self.worlds[k], self._episodes[k], self._steps[k]) for k in live]
            movers = self._steps[live] % m
            obs, rew, outcomes = self.client.step_many(refs, actions[live].astype(np.float32).reshape(-1, 1))
            obs = obs.reshape(len(live), *self._obs.shape[1:])
            rew = rew.reshape(len(live), m)
            for i, (k, o) in enumerate(zip(live, outcomes)):
                self._obs[k] = obs[i]
                rewards[k] = rew[i, movers[i]]
                self._steps[k] = o["step"]
                terminated[k], truncated[k] = o["terminated"], o["truncated"]
                self._done[k] = o["terminated"] or o["truncated"]
                self._ended[k] = (o["terminated"], o["truncated"])
                if o["info"].get("episode") is not None:
                    self.finished.append((int(k), o["info"]["episode"]))
        dev = self.device
        t = torch.as_tensor(terminated.reshape(B, 1), device=dev)
        u = torch.as_tensor(truncated.reshape(B, 1), device=dev)
        return TensorDict(
            {"observation": torch.as_tensor(self._obs.copy(), device=dev), "reward": torch.as_tensor(rewards.reshape(B, 1), device=dev), "done": t | u, "terminated": t, "truncated": u},
            batch_size=self.batch_size,
            device=dev,
        )

    def close(self, *, raise_if_closed=True):
        release(getattr(self, "client", None), getattr(self, "_daemon", None), getattr(self, "worlds", []))
        self._daemon = None
        try:
            super().close(raise_if_closed=raise_if_closed)
        except TypeError:
            super().close()
