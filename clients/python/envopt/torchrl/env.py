"""``EnvOptEnv``: B worlds of the online scenario stepped in one request per step.

Layout of the tensordicts (batch size ``[B]``, M obstacles, D observation values):
``("obstacles", "observation")`` f32 [B, M, D], ``("obstacles", "action")`` f32 [B, M, 2]
(desired velocity, within ± the obstacles' speed limit), ``("obstacles", "reward")`` f32
[B, M, 1], and ``done`` / ``terminated`` / ``truncated`` bool [B, 1] (the episode of a world ends
for all its obstacles at once). A world that is done is not stepped again until TorchRL resets
it (``_reset`` mask).

Finished episodes are appended to ``env.finished`` as ``(world index, summary)`` pairs, where the
summary is the daemon's dict (``spl``, ``pct_speed``, ``success_rate``, ``obstacle_travel``,
collision counts, ``seed``, ``steps``); trainers and evaluators drain it. ``reset_worlds(seeds)``
starts every world's next episode from an explicit seed (evaluation protocols), otherwise each
reset draws a seed from the generator ``set_seed`` seeds.
"""

import time
import uuid

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ..client import DEFAULT_ENDPOINT
from ..daemon import connect, release

GROUP = "obstacles"


class EnvOptEnv(EnvBase):
    def __init__(self, num_worlds=1, obstacles=10, endpoint=DEFAULT_ENDPOINT, namespace="default", spawn_daemon=False, config="", timeout=10.0, device="cpu"):
        super().__init__(device=device, batch_size=torch.Size([int(num_worlds)]))
        self.client, self._daemon = connect(endpoint, namespace, spawn_daemon, timeout)
        tag = uuid.uuid4().hex[:10]
        self.worlds = [f"trl-{tag}-{k}" for k in range(int(num_worlds))]
        toml = f"[online]\nobstacles = {int(obstacles)}\n{config}"
        try:
            specs = [self.client.create(w, "online_continuous", toml) for w in self.worlds]
        except BaseException:
            self.close()
            raise
        spec = specs[0]
        B, M, D = int(num_worlds), spec["obstacles"], spec["observation"]["width"]
        self.num_obstacles, self.observation_width = M, D
        self.world_spec = spec
        self.finished = []
        # Wall time inside daemon requests (simulation + transport) and inside _step in all.
        self.timing = {"request_s": 0.0, "step_s": 0.0}
        high = float(spec["action"]["high"])
        self.full_observation_spec = Composite({GROUP: Composite(observation=Unbounded(shape=(B, M, D), dtype=torch.float32, device=device), shape=(B, M))}, shape=(B,), device=device)
        self.full_action_spec = Composite({GROUP: Composite(action=Bounded(low=-high, high=high, shape=(B, M, 2), dtype=torch.float32, device=device), shape=(B, M))}, shape=(B,), device=device)
        self.full_reward_spec = Composite({GROUP: Composite(reward=Unbounded(shape=(B, M, 1), dtype=torch.float32, device=device), shape=(B, M))}, shape=(B,), device=device)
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
        self._obs = np.zeros((B, M, D), np.float32)
        self._seeds = np.random.default_rng()
        self._explicit = None

    def _set_seed(self, seed):
        self._seeds = np.random.default_rng(seed)

    def reset_worlds(self, seeds):
        """Resets every world, world k from ``seeds[k]``; returns the reset tensordict."""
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
            self._obs[k] = obs
            self._episodes[k], self._steps[k], self._done[k] = episode, 0, False
            self._ended[k] = False
        zeros = torch.zeros((B, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            {GROUP: TensorDict({"observation": torch.as_tensor(self._obs.copy(), device=self.device)}, batch_size=(B, self.num_obstacles)), "done": zeros, "terminated": zeros.clone(), "truncated": zeros.clone()},
            batch_size=self.batch_size,
            device=self.device,
        )

    def _step(self, tensordict):
        t0 = time.perf_counter()
        B, M = self.batch_size[0], self.num_obstacles
        actions = tensordict.get((GROUP, "action")).detach().cpu().numpy().astype(np.float32).reshape(B, M, 2)
        rewards = np.zeros((B, M), np.float32)
        terminated = self._ended[:, 0].copy()
        truncated = self._ended[:, 1].copy()
        live = np.flatnonzero(~self._done)
        if len(live):
            refs = [(self.worlds[k], self._episodes[k], self._steps[k]) for k in live]
            t1 = time.perf_counter()
            obs, rew, outcomes = self.client.step_many(refs, actions[live].reshape(-1, 2))
            self.timing["request_s"] += time.perf_counter() - t1
            obs = obs.reshape(len(live), M, -1)
            rew = rew.reshape(len(live), M)
            for i, (k, o) in enumerate(zip(live, outcomes)):
                self._obs[k] = obs[i]
                rewards[k] = rew[i]
                self._steps[k] = o["step"]
                terminated[k], truncated[k] = o["terminated"], o["truncated"]
                self._done[k] = o["terminated"] or o["truncated"]
                self._ended[k] = (o["terminated"], o["truncated"])
                if o["info"].get("episode") is not None:
                    self.finished.append((int(k), o["info"]["episode"]))
        dev = self.device
        t = torch.as_tensor(terminated.reshape(B, 1), device=dev)
        u = torch.as_tensor(truncated.reshape(B, 1), device=dev)
        out = TensorDict(
            {
                GROUP: TensorDict({"observation": torch.as_tensor(self._obs.copy(), device=dev), "reward": torch.as_tensor(rewards.reshape(B, M, 1), device=dev)}, batch_size=(B, M)),
                "done": t | u,
                "terminated": t,
                "truncated": u,
            },
            batch_size=self.batch_size,
            device=dev,
        )
        self.timing["step_s"] += time.perf_counter() - t0
        return out

    def close(self, *, raise_if_closed=True):
        release(getattr(self, "client", None), getattr(self, "_daemon", None), getattr(self, "worlds", []))
        self._daemon = None
        try:
            super().close(raise_if_closed=raise_if_closed)
        except TypeError:
            super().close()
