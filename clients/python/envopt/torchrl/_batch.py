"""What the batched environments share: B worlds of one scenario on one daemon session, stepped
in one request; episode and step bookkeeping, seeds, finished-episode summaries, timing."""

import time
import uuid
from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Categorical, Composite
from torchrl.envs import EnvBase

from ..daemon import connect, release
from ..errors import ProtocolMismatch


class WorldBatch(EnvBase):
    """Base of :class:`EnvOptEnv` and :class:`OfflineEnvOptEnv`.

    Finished episodes are appended to ``finished`` as ``(world index, summary)`` pairs, the
    summary being the daemon's dict (``spl``, ``pct_speed``, ``success_rate``,
    ``obstacle_travel``, collision counts, ``seed``, ``steps``). ``reset_worlds(seeds)`` starts
    every world's next episode from an explicit seed; otherwise each reset draws a seed from the
    generator that ``set_seed`` seeds. ``timing`` accumulates the wall time inside daemon
    requests (simulation + transport) and inside ``_step``, and the world-steps simulated.
    """

    def _open(self, num_worlds, prefix, scenario, toml, endpoint, namespace, spawn_daemon, timeout, device):
        """Connects and creates the worlds; returns the first world's spec."""
        super().__init__(device=device, batch_size=torch.Size([int(num_worlds)]))
        self.client, self._daemon = connect(endpoint, namespace, spawn_daemon, timeout)
        tag = uuid.uuid4().hex[:10]
        self.worlds = [f"{prefix}-{tag}-{k}" for k in range(int(num_worlds))]
        try:
            specs = [self.client.create(w, scenario, toml) for w in self.worlds]
        except BaseException:
            self.close()
            raise
        B = int(num_worlds)
        self.world_spec = specs[0]
        self.finished = []
        self.timing = {"request_s": 0.0, "step_s": 0.0, "world_steps": 0}
        self._episodes = np.zeros(B, np.int64)
        self._steps = np.zeros(B, np.int64)
        self._done = np.ones(B, bool)
        # How each world's episode ended, repeated while it waits for its reset (so that a world
        # truncated in an earlier held step of a FrameSkipTransform still reports truncation).
        self._ended = np.zeros((B, 2), bool)
        self._ended[:, 0] = True  # not reset yet: done
        self._seeds = np.random.default_rng()
        self._explicit = None
        self.full_done_spec = Composite(
            done=Categorical(2, shape=(B, 1), dtype=torch.bool, device=device),
            terminated=Categorical(2, shape=(B, 1), dtype=torch.bool, device=device),
            truncated=Categorical(2, shape=(B, 1), dtype=torch.bool, device=device),
            shape=(B,),
            device=device,
        )
        return specs[0]

    def _set_seed(self, seed):
        self._seeds = np.random.default_rng(seed)

    def reset_worlds(self, seeds: Sequence[int]) -> TensorDict:
        """Resets every world, world k from ``seeds[k]``; returns the reset tensordict."""
        seeds = [int(s) for s in seeds]
        if len(seeds) != self.batch_size[0]:
            raise ValueError(f"reset_worlds needs {self.batch_size[0]} seeds (one per world), got {len(seeds)}")
        self._explicit = seeds
        try:
            return self.reset()
        finally:
            self._explicit = None

    def _reset_worlds(self, tensordict):
        """Resets the worlds TorchRL asks for (all, or those under ``_reset``); returns the
        observations tensor [B, …]."""
        B = self.batch_size[0]
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(B, -1).any(-1).cpu().numpy()
        live = np.arange(B) if mask is None else np.flatnonzero(mask)
        drawn_from = self._seeds.bit_generator.state
        seeds = [self._explicit[k] if self._explicit is not None else int(self._seeds.integers(2**62)) for k in live]
        replies = self.client.reset_many([self.worlds[k] for k in live], seeds)
        ok = np.array([not isinstance(r, Exception) for r in replies], bool)
        rows = np.empty((int(ok.sum()),) + self._obs.shape[1:], np.float32)
        for i, (k, (obs, episode)) in enumerate((k, r) for k, r, good in zip(live, replies, ok, strict=True) if good):
            rows[i] = obs.reshape(self._obs.shape[1:])
            self._episodes[k], self._steps[k], self._done[k] = episode, 0, False
        self._ended[live[ok]] = False
        observations = self._observations_after(live[ok], rows)
        if not ok.all():
            # The requests went out together, so the other worlds did reset: they are recorded
            # above. The failed ones are marked done (never stepped until a reset redoes them),
            # and the seeds are drawn again by that reset, so that a retry is reproducible.
            failed = live[~ok]
            self._done[failed] = True
            self._ended[failed] = (True, False)
            self._seeds.bit_generator.state = drawn_from
            raise next(r for r in replies if isinstance(r, Exception))
        return observations

    def _step_worlds(self, actions, width):
        """Steps the worlds still running with ``actions`` [B, rows, width]; returns the stepped
        worlds' indices, their observations [L, …] and rewards [L, obstacles]. The episodes'
        ends land in ``_ended``."""
        live = np.flatnonzero(~self._done)
        if not len(live):
            return live, None, None
        names = self.worlds if len(live) == len(self.worlds) else [self.worlds[k] for k in live]
        t = time.perf_counter()
        obs, rew, outcomes = self.client.step_batch(names, self._episodes[live], self._steps[live], actions[live].reshape(-1, width))
        self.timing["request_s"] += time.perf_counter() - t
        self.timing["world_steps"] += len(live)
        if len(outcomes) != len(live):
            raise ProtocolMismatch(f"a step of {len(live)} worlds was answered for {len(outcomes)}", "malformed")
        self._steps[live] = outcomes.step
        self._ended[live, 0], self._ended[live, 1] = outcomes.terminated, outcomes.truncated
        self._done[live] = outcomes.terminated | outcomes.truncated
        self.finished.extend((int(live[i]), summary) for i, summary in sorted(outcomes.finished.items()))
        return live, obs.reshape((len(live),) + self._obs.shape[1:]), rew.reshape(len(live), -1)

    def _observations_after(self, live=(), rows=None):
        """The observations tensor [B, …] once ``rows`` replaced worlds ``live``. The tensor is
        the caller's own copy: neither a later step nor an in-place edit by the caller touches
        the other."""
        if len(live):
            self._obs[live] = rows
        return torch.tensor(self._obs, device=self.device)

    def _flags(self):
        """``done``, ``terminated``, ``truncated`` [B, 1] after a step."""
        B = self.batch_size[0]
        t = torch.as_tensor(self._ended[:, 0].reshape(B, 1).copy(), device=self.device)
        u = torch.as_tensor(self._ended[:, 1].reshape(B, 1).copy(), device=self.device)
        return {"done": t | u, "terminated": t, "truncated": u}

    def _reset_flags(self):
        zeros = torch.zeros((self.batch_size[0], 1), dtype=torch.bool, device=self.device)
        return {"done": zeros, "terminated": zeros.clone(), "truncated": zeros.clone()}

    def close(self, *, raise_if_closed: bool = True) -> None:
        release(getattr(self, "client", None), getattr(self, "_daemon", None), getattr(self, "worlds", []))
        self._daemon = None
        try:
            super().close(raise_if_closed=raise_if_closed)
        except TypeError:
            super().close()
