"""What the batched environments share: B worlds of one scenario, stepped in one request per
daemon; episode and step bookkeeping, seeds, finished-episode summaries, timing.

The worlds may be spread over several daemons (``endpoints=[…]``, or ``namespaces=[…]``
served by different daemons behind one router): world k lives on shard ``k * S // B`` of the
S shards, in contiguous blocks. Every step and reset sends its request to each shard before
waiting for any reply, so the daemons simulate at the same time. Seeds and results are those
of one daemon: a world's trajectory depends only on its seed and its actions."""

import time
import uuid
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from tensordict import TensorDict
from torchrl.data import Categorical, Composite
from torchrl.envs import EnvBase

from ..client import Client, request_across
from ..daemon import SpawnedDaemon, connect, release
from ..errors import ProtocolMismatch
from ..pettingzoo import render as drawing
from ..protocol import JSONObject


def shards(endpoint: str, namespace: str, endpoints: Sequence[str] | None, namespaces: Sequence[str] | None) -> list[tuple[str, str]]:
    """The ``(endpoint, namespace)`` of each shard: one per endpoint or per namespace (or one per
    pair, when both lists are given, of the same length)."""
    if isinstance(endpoints, str) or isinstance(namespaces, str):
        raise TypeError("endpoints and namespaces are lists (use endpoint= or namespace= for one)")
    eps, nss = list(endpoints or []), list(namespaces or [])
    if eps and nss and len(eps) != len(nss):
        raise ValueError(f"{len(eps)} endpoints and {len(nss)} namespaces: give one of the lists, or both of the same length")
    if not eps and not nss:
        return [(endpoint, namespace)]
    n = max(len(eps), len(nss))
    return list(zip(eps or [endpoint] * n, nss or [namespace] * n, strict=True))


class WorldBatch(EnvBase):
    """Base of :class:`EnvOptEnv` and :class:`OfflineEnvOptEnv`.

    Finished episodes are appended to ``finished`` as ``(world index, summary)`` pairs, the
    summary being the daemon's dict (``spl``, ``pct_speed``, ``success_rate``,
    ``obstacle_travel``, collision counts, ``seed``, ``steps``). ``reset_worlds(seeds)`` starts
    every world's next episode from an explicit seed; otherwise each reset draws a seed from the
    generator that ``set_seed`` seeds. ``timing`` accumulates the wall time inside daemon
    requests (simulation + transport), inside ``_step`` and inside resets (``reset_s``, over
    ``resets`` calls), and the world-steps simulated.
    """

    # The subclass's observations buffer [B, …], set in its __init__.
    _obs: NDArray[np.float32]

    def _open(
        self,
        num_worlds: int,
        prefix: str,
        scenario: str,
        toml: str,
        endpoint: str,
        namespace: str,
        spawn_daemon: bool,
        timeout: float,
        device: str | torch.device,
        endpoints: Sequence[str] | None = None,
        namespaces: Sequence[str] | None = None,
    ) -> JSONObject:
        """Connects to every shard and creates the worlds; returns the first world's spec."""
        super().__init__(device=device, batch_size=torch.Size([int(num_worlds)]))
        B, where = int(num_worlds), shards(endpoint, namespace, endpoints, namespaces)
        S = len(where)
        if S > 1 and spawn_daemon:
            raise ValueError("spawn_daemon starts one daemon: with several endpoints or namespaces, start the daemons first")
        if B < S:
            raise ValueError(f"num_worlds {B} is fewer than the {S} daemons (endpoints or namespaces) to spread them over")
        self.clients: list[Client] = []
        self._daemon: SpawnedDaemon | None = None
        self.shard = np.arange(B) * S // B  # world k's shard: contiguous blocks
        tag = uuid.uuid4().hex[:10]
        self.worlds = [f"{prefix}-{tag}-{k}" for k in range(B)]
        try:
            for ep, ns in where:
                c, d = connect(ep, ns, spawn_daemon, timeout)
                self.clients.append(c)
                self._daemon = self._daemon or d
            self.client = self.clients[0]
            replies = request_across(
                [(self.clients[s], *self.clients[s].create_request(w, scenario, toml)) for w, s in zip(self.worlds, self.shard, strict=True)]
            )
            failed = [r for r in replies if isinstance(r, Exception)]
            if failed:
                raise failed[0]
            specs = [r.body["spec"] for r in replies if not isinstance(r, Exception)]  # none failed
        except BaseException:
            self.close()
            raise
        self.world_spec = specs[0]
        self.finished: list[tuple[int, JSONObject]] = []
        self.timing = {"request_s": 0.0, "step_s": 0.0, "world_steps": 0, "reset_s": 0.0, "resets": 0}
        self._episodes = np.zeros(B, np.int64)
        self._steps = np.zeros(B, np.int64)
        self._done = np.ones(B, bool)
        # How each world's episode ended, repeated while it waits for its reset (so that a world
        # truncated in an earlier held step of a FrameSkipTransform still reports truncation).
        self._ended = np.zeros((B, 2), bool)
        self._ended[:, 0] = True  # not reset yet: done
        self._seeds = np.random.default_rng()
        self._explicit: list[int] | None = None
        self.full_done_spec = Composite(
            done=Categorical(2, shape=torch.Size((B, 1)), dtype=torch.bool, device=device),
            terminated=Categorical(2, shape=torch.Size((B, 1)), dtype=torch.bool, device=device),
            truncated=Categorical(2, shape=torch.Size((B, 1)), dtype=torch.bool, device=device),
            shape=(B,),
            device=torch.device(device),
        )
        return specs[0]

    def client_of(self, k: int | np.integer[Any]) -> Client:
        """The client of the daemon that holds world ``k``."""
        return self.clients[int(self.shard[k])]

    def render(self, mode: str = "rgb_array", env_index: int = 0, size: int = 400) -> np.ndarray:
        """World ``env_index`` now, as an RGB array uint8 [H, W, 3] (the longer side ``size``
        pixels): agents, obstacles and goals, drawn by the PettingZoo envs' ``render`` (one state
        request). ``mode`` and ``env_index`` as VMAS's ``render``; only ``"rgb_array"``."""
        if mode != "rgb_array":
            raise ValueError(f"render mode {mode!r} is not supported (use 'rgb_array')")
        k = int(env_index)
        if not 0 <= k < self.batch_size[0]:
            raise IndexError(f"env_index {env_index} is not a world of the {self.batch_size[0]}")
        state = self.client_of(k).state(self.worlds[k])
        return drawing.draw(self.world_spec["bounds"], state.agents, state.obstacles, size=size)

    def _set_seed(self, seed: int | None) -> None:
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

    def _reset_worlds(self, tensordict: TensorDict | None) -> torch.Tensor:
        """Resets the worlds TorchRL asks for (all, or those under ``_reset``); returns the
        observations tensor [B, …]."""
        t0 = time.perf_counter()
        try:
            return self._reset_worlds_timed(tensordict)
        finally:
            self.timing["reset_s"] += time.perf_counter() - t0
            self.timing["resets"] += 1

    def _reset_worlds_timed(self, tensordict: TensorDict | None) -> torch.Tensor:
        B = self.batch_size[0]
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(B, -1).any(-1).cpu().numpy()
        live = np.arange(B) if mask is None else np.flatnonzero(mask)
        drawn_from = self._seeds.bit_generator.state
        seeds = [self._explicit[k] if self._explicit is not None else int(self._seeds.integers(2**62)) for k in live]
        raw = request_across([(self.client_of(k), *self.client_of(k).reset_request(self.worlds[k], seed)) for k, seed in zip(live, seeds, strict=True)])
        replies = self.client.reset_replies(raw)
        ok = np.array([not isinstance(r, Exception) for r in replies], bool)
        rows = np.empty((int(ok.sum()),) + self._obs.shape[1:], np.float32)
        # pyright: ignore below: the ok mask keeps the (observations, episode) replies only.
        for i, (k, (obs, episode)) in enumerate((k, r) for k, r, good in zip(live, replies, ok, strict=True) if good):  # pyright: ignore[reportGeneralTypeIssues]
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

    def _step_worlds(self, actions: NDArray[np.float32], width: int) -> tuple[NDArray[np.intp], NDArray[np.float32] | None, NDArray[np.float32] | None]:
        """Steps the worlds still running with ``actions`` [B, rows, width]; returns the stepped
        worlds' indices, their observations [L, …] and rewards [L, obstacles]. The episodes'
        ends land in ``_ended``."""
        live = np.flatnonzero(~self._done)
        if not len(live):
            return live, None, None
        t = time.perf_counter()
        # One batched request per shard, all sent before any reply is awaited.
        parts = [live] if len(self.clients) == 1 else [live[self.shard[live] == s] for s in range(len(self.clients))]
        parts = [(s, part) for s, part in enumerate(parts) if len(part)]
        requests = []
        for s, part in parts:
            names = self.worlds if len(part) == len(self.worlds) else [self.worlds[k] for k in part]
            requests.append(
                (self.clients[s], *self.clients[s].step_batch_request(names, self._episodes[part], self._steps[part], actions[part].reshape(-1, width)))
            )
        replies = request_across(requests)
        self.timing["request_s"] += time.perf_counter() - t
        failed = [r for r in replies if isinstance(r, Exception)]
        if failed:
            raise failed[0]
        obs_parts, rew_parts = [], []
        for (_, part), reply in zip(parts, replies, strict=True):
            obs, rew, outcomes = self.clients[0].step_reply(reply)  # pyright: ignore[reportArgumentType] -- the failed replies were raised above
            if len(outcomes) != len(part):
                raise ProtocolMismatch(f"a step of {len(part)} worlds was answered for {len(outcomes)}", "malformed")
            self._steps[part] = outcomes.step
            self._ended[part, 0], self._ended[part, 1] = outcomes.terminated, outcomes.truncated
            self._done[part] = outcomes.terminated | outcomes.truncated
            self.finished.extend((int(part[i]), summary) for i, summary in sorted(outcomes.finished.items()))
            obs_parts.append(obs.reshape((len(part),) + self._obs.shape[1:]))
            rew_parts.append(rew.reshape(len(part), -1))
        self.timing["world_steps"] += len(live)
        if len(obs_parts) == 1:
            return live, obs_parts[0], rew_parts[0]
        return live, np.concatenate(obs_parts), np.concatenate(rew_parts)

    def _observations_after(self, live: Sequence[int] | NDArray[np.intp] = (), rows: NDArray[np.float32] | None = None) -> torch.Tensor:
        """The observations tensor [B, …] once ``rows`` replaced worlds ``live``. The tensor is
        the caller's own copy: neither a later step nor an in-place edit by the caller touches
        the other."""
        if len(live):
            self._obs[live] = rows
        return torch.tensor(self._obs, device=self.device)

    def _flags(self) -> dict[str, torch.Tensor]:
        """``done``, ``terminated``, ``truncated`` [B, 1] after a step."""
        B = self.batch_size[0]
        t = torch.as_tensor(self._ended[:, 0].reshape(B, 1).copy(), device=self.device)
        u = torch.as_tensor(self._ended[:, 1].reshape(B, 1).copy(), device=self.device)
        return {"done": t | u, "terminated": t, "truncated": u}

    def _reset_flags(self) -> dict[str, torch.Tensor]:
        zeros = torch.zeros((self.batch_size[0], 1), dtype=torch.bool, device=self.device)
        return {"done": zeros, "terminated": zeros.clone(), "truncated": zeros.clone()}

    def close(self, *, raise_if_closed: bool = True) -> None:
        clients, worlds = getattr(self, "clients", []), getattr(self, "worlds", [])
        shard = getattr(self, "shard", np.zeros(len(worlds), np.int64))
        for s, c in enumerate(clients):
            # The private daemon (spawn_daemon, one shard only) goes with the last client.
            release(c, getattr(self, "_daemon", None) if s == len(clients) - 1 else None, [w for w, k in zip(worlds, shard, strict=False) if k == s])
        daemon = getattr(self, "_daemon", None)
        if not clients and daemon is not None:
            daemon.stop()
        self.clients = []
        self._daemon = None
        try:
            super().close(raise_if_closed=raise_if_closed)
        except TypeError:
            super().close()
