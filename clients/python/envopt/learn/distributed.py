"""Collection on a Ray cluster: TorchRL's ``RayCollector`` over envopt worlds.

Each collector is a Ray actor (one CPU) holding one batched env of the online scenario. Its
worlds live on a daemon it can reach: one it starts on its own node from the package's binary
(``spawn_daemon``, the wheel's ``envopt``, or ``ENVOPT_BIN`` where it is set), or the endpoint
given for its node. The learner keeps the networks and does the updates; the weights go out by
TorchRL's own weight sync (``RayCollector``'s default, ``RayWeightSyncScheme``).

Why ``RayCollector``: it is the distributed collector of the torchrl this package pins (0.15;
``Collector(backend="ray")`` builds the same class), it runs any TorchRL env and policy as they
are, and it places collectors by Ray's resources, so that a cluster of N nodes with a CPU each
gets a collector on each.

A remote env cannot hand the learner its finished episodes' summaries (``WorldBatch.finished``)
nor say where it ran, so :class:`ClusterEnvOptEnv` puts both into the data: under
``("collector", …)``, the node's id on every step, and the spl, pct_speed and success_rate of
the episodes that ended on a step (NaN where none did).
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import sys
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Composite, Unbounded

from ..errors import EnvOptError
from ..torchrl import EnvOptEnv, OfflineEnvOptEnv
from ..torchrl._batch import WorldBatch

if TYPE_CHECKING:
    from torchrl.collectors.distributed import RayCollector

    from .config import TrainConfig

# Where the collectors' extra entries live in the data, and which episode metrics they carry.
KEY = "collector"
EPISODE_METRICS = ("spl", "pct_speed", "success_rate", "obstacle_travel")


def node_tag(node_id: str) -> int:
    """A Ray node id (hex) as a non-negative int64, the form the data can carry."""
    return int.from_bytes(hashlib.blake2b(node_id.encode(), digest_size=8).digest(), "little") & (2**63 - 1)


def _this_node() -> str:
    import ray

    return ray.get_runtime_context().get_node_id() if ray.is_initialized() else "local"


class RolloutFailed(RuntimeError):
    """A collector's env failed (its daemon gone, say), named with the node. Under
    ``RayCollector`` (torchrl 0.15, Ray 2.61) an exception raised in a collector's rollout kills
    the actor's worker (Ray's storing of the task error fails with a TypeError) rather than
    reaching the learner as a task error; the worker's traceback, with this message, reaches it
    in the actor's death report, which :meth:`RayRun.next` reads."""


class _Cluster(WorldBatch):
    """What a batched env of either scenario adds on a cluster: the steps also carry
    ``(collector, node)`` (int64 [B, 1]: :func:`node_tag` of the Ray node it runs on) and, per
    episode metric, ``(collector, metric)`` (f32 [B, 1]: the value of the episode that ended,
    NaN elsewhere). The finished episodes are taken out of ``finished`` as they are reported,
    so that a remote env nobody drains does not grow."""

    def _cluster_init(self) -> None:
        B = self.batch_size[0]
        self._tag = node_tag(_this_node())
        self.node = node_names().get(self._tag, _this_node()) if _this_node() != "local" else "local"
        self._pending: dict[int, dict[str, Any]] = {}
        specs = {"node": Unbounded(shape=torch.Size((B, 1)), dtype=torch.int64, device=self.device)}
        specs |= {m: Unbounded(shape=torch.Size((B, 1)), dtype=torch.float32, device=self.device) for m in EPISODE_METRICS}
        self.full_observation_spec[KEY] = Composite(specs, shape=(B,), device=self.device)

    def _entries(self) -> TensorDict:
        B = self.batch_size[0]
        # An episode's summary stays with its world until the world is reset: a step of the
        # other worlds (a held decision's next sub-step) must not hide it.
        for k, summary in self.finished:
            self._pending[k] = summary
        self.finished.clear()
        values = {m: torch.full((B, 1), math.nan, dtype=torch.float32) for m in EPISODE_METRICS}
        for k, summary in self._pending.items():
            for m in EPISODE_METRICS:
                values[m][k, 0] = float(summary.get(m, math.nan))
        out = {"node": torch.full((B, 1), self._tag, dtype=torch.int64, device=self.device)}
        out |= {m: v.to(self.device) for m, v in values.items()}
        return TensorDict(out, batch_size=(B,), device=self.device)

    def _step(self, tensordict: TensorDict) -> TensorDict:
        try:
            out = super()._step(tensordict)  # pyright: ignore[reportAbstractUsage] -- the scenario's env, next in the MRO
        except EnvOptError as e:
            raise RolloutFailed(f"{type(e).__name__}: {e} (on node {self.node})") from None
        out.set(KEY, self._entries())
        return out

    def _reset(self, tensordict: TensorDict | None = None, **kwargs: object) -> TensorDict:
        try:
            out = super()._reset(tensordict, **kwargs)  # pyright: ignore[reportAbstractUsage] -- the scenario's env, next in the MRO
        except EnvOptError as e:
            raise RolloutFailed(f"{type(e).__name__}: {e} (on node {self.node})") from None
        B = self.batch_size[0]
        if tensordict is not None and "_reset" in tensordict.keys():
            reset = torch.nonzero(tensordict.get("_reset").reshape(B, -1).any(-1)).reshape(-1).tolist()
        else:
            reset = range(B)
        for k in reset:
            self._pending.pop(int(k), None)
        out.set(KEY, self._entries())
        return out


class ClusterEnvOptEnv(_Cluster, EnvOptEnv):
    """An :class:`~envopt.torchrl.EnvOptEnv` (online) with the entries of :class:`_Cluster`."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:  # noqa: ANN401 (EnvOptEnv's own arguments)
        super().__init__(*args, **kwargs)
        self._cluster_init()


class ClusterOfflineEnvOptEnv(_Cluster, OfflineEnvOptEnv):
    """An :class:`~envopt.torchrl.OfflineEnvOptEnv` (the designer's) with the entries of :class:`_Cluster`."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:  # noqa: ANN401 (OfflineEnvOptEnv's own arguments)
        super().__init__(*args, **kwargs)
        self._cluster_init()


def env_factory(config: TrainConfig, obstacles: int, worlds: int, seed: int, endpoint: str | None, transform: Callable[[Any], Any]) -> Callable[[], Any]:
    """What a collector calls on its node: the env of the settings' scenario with ``worlds``
    worlds of ``obstacles`` obstacles, on the daemon at ``endpoint`` or (None) on one it starts
    there, seeded with ``seed`` and wrapped by ``transform`` (the trainer's transforms)."""
    toml, offline = config.rewards_toml(), config.offline_toml() if config.scenario == "offline" else None

    def make() -> Any:  # noqa: ANN401 (a TransformedEnv or the env itself)
        kwargs: dict[str, Any] = {"num_worlds": worlds, "obstacles": obstacles, "config": toml}
        kwargs |= {"spawn_daemon": True} if endpoint is None else {"endpoint": endpoint}
        env = transform(ClusterEnvOptEnv(**kwargs) if offline is None else ClusterOfflineEnvOptEnv(offline=offline, **kwargs))
        env.set_seed(seed)
        return env

    return make


def ray_collector(
    config: TrainConfig,
    actor: Any,  # noqa: ANN401 (a TensorDictModule: the trainer's actor)
    collectors: int,
    transform: Callable[[Any], Any] = lambda env: env,
    endpoints: Sequence[str] | None = None,
    seed_stride: int = 1_000_003,
) -> RayCollector:
    """A ``RayCollector`` of ``collectors`` collectors, each with the config's worlds (one
    obstacle count), on a CPU of the Ray cluster this process is connected to (``ray.init``).
    ``endpoints``: the daemon of each collector (one per collector), or None for a daemon each
    collector starts on its node. Collector ``k``'s episodes are seeded from ``config.seed + k ×
    seed_stride``. Sync: each batch stacks one rollout of every collector."""
    from torchrl.collectors.distributed import RayCollector

    counts = config.counts()
    if len(counts) != 1:
        raise ValueError(f"collection on Ray takes one obstacle count; the settings ask for {counts}")
    if collectors < 1:
        raise ValueError(f"collectors must be at least 1, got {collectors}")
    if endpoints is not None and len(endpoints) != collectors:
        raise ValueError(f"{len(endpoints)} endpoints for {collectors} collectors: give one per collector")
    factories = [
        env_factory(config, counts[0], config.worlds, config.seed + k * seed_stride, None if endpoints is None else endpoints[k], transform)
        for k in range(collectors)
    ]
    remote = _remote_options()
    return RayCollector(
        factories,
        policy=actor,
        frames_per_batch=collectors * config.worlds * config.steps_per_batch,
        # No end of its own (the learner stops asking): its sync loop reads -1 as "none left".
        total_frames=sys.maxsize,
        remote_configs=remote,
        num_collectors=collectors,
        sync=True,
    )


def frames_by_node(data: TensorDictBase) -> Counter[int]:
    """Frames of a collected batch per node tag (``(next, collector, node)``)."""
    tags = data.get(("next", KEY, "node")).reshape(-1).tolist()
    return Counter(int(t) for t in tags)


def finished_episodes(data: TensorDictBase) -> list[dict[str, float]]:
    """The episode summaries (the metrics of :data:`EPISODE_METRICS`) that ended in a batch:
    those of its frames that are done."""
    values = {m: data.get(("next", KEY, m)).reshape(-1) for m in EPISODE_METRICS}
    ended = data.get(("next", "done")).reshape(-1) & ~torch.isnan(values[EPISODE_METRICS[0]])
    return [{m: float(values[m][i]) for m in EPISODE_METRICS} for i in torch.nonzero(ended).reshape(-1).tolist()]


def node_names() -> dict[int, str]:
    """The tags of the cluster's live nodes, each with its name: the node's address and the
    start of its id (nodes of one machine share the address)."""
    import ray

    return {node_tag(n["NodeID"]): f"{n.get('NodeManagerAddress', '?')}/{n['NodeID'][:6]}" for n in ray.nodes() if n.get("Alive")}


@dataclass
class RaySettings:
    """``--ray``, ``--collectors`` and ``--collector-endpoints`` of ``envopt.train``. ``endpoints``:
    the daemon of each collector, or None for a daemon each collector starts on its node."""

    address: str
    collectors: int = 1
    endpoints: Sequence[str] | None = None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("collection on a Ray cluster (the ray extra)")
    g.add_argument("--ray", metavar="ADDRESS", help="collect on the Ray cluster at ADDRESS (auto: this machine's cluster); the learner stays in this process")
    g.add_argument("--collectors", type=int, default=1, help="with --ray: collectors, one CPU each, each with --worlds worlds (default 1)")
    g.add_argument(
        "--collector-endpoints",
        metavar="E1,E2,…",
        help="with --ray: the daemon endpoint of each collector (default: --endpoint, seen from each collector's node, or with --spawn-daemon a daemon each collector starts there)",
    )


def from_arguments(args: argparse.Namespace) -> RaySettings | None:
    """The Ray settings of parsed arguments, or None without ``--ray``; ValueError names a bad one."""
    endpoints = [e.strip() for e in args.collector_endpoints.split(",") if e.strip()] if args.collector_endpoints else None
    if args.ray is None:
        if endpoints is not None or args.collectors != 1:
            raise ValueError("--collectors and --collector-endpoints need --ray ADDRESS")
        return None
    if args.collectors < 1:
        raise ValueError(f"--collectors must be at least 1, got {args.collectors}")
    if endpoints is not None and len(endpoints) != args.collectors:
        raise ValueError(f"--collector-endpoints names {len(endpoints)} endpoints for {args.collectors} collectors: give one per collector")
    if endpoints is None and not args.spawn_daemon:
        # As without Ray: --endpoint, here from each collector's node (the default, a loopback
        # address, is the daemon of that node).
        endpoints = [args.endpoint] * args.collectors
    return RaySettings(args.ray, args.collectors, endpoints)


def _probe_spec(config_toml: str, obstacles: int, endpoint: str | None, offline: str | None) -> dict[str, Any]:
    kwargs: dict[str, Any] = {"num_worlds": 1, "obstacles": obstacles, "config": config_toml}
    kwargs |= {"spawn_daemon": True} if endpoint is None else {"endpoint": endpoint}
    env = EnvOptEnv(**kwargs) if offline is None else OfflineEnvOptEnv(offline=offline, **kwargs)
    try:
        return env.world_spec
    finally:
        env.close()


def _task_node(error: Any, names: dict[int, str]) -> str:  # noqa: ANN401 (a RayTaskError)
    """The address of the node a failed Ray task ran on, as far as the error says."""
    node = getattr(error, "node_id", None) or getattr(getattr(error, "cause", None), "node_id", None)
    if isinstance(node, str) and node:
        return names.get(node_tag(node), node)
    ip = getattr(error, "ip", None)
    return str(ip) if ip else "(unknown)"


# Passed on to the collectors when the learner has them: a checkout's daemon binary (not a
# wheel's), and the zenoh configuration (TLS) of every client (a path that must exist on every node).
PASSED_ON = ("ENVOPT_BIN", "ENVOPT_ZENOH_CONFIG")


def _remote_options() -> dict[str, Any]:
    remote: dict[str, Any] = {"num_cpus": 1, "num_gpus": 0, "memory": 0}
    env_vars = {k: os.environ[k] for k in PASSED_ON if os.environ.get(k)}
    if env_vars:
        remote["runtime_env"] = {"env_vars": env_vars}
    return remote


class RayRun:
    """The Ray side of a training run: the connection, the world spec, the collector, and the
    frames each node collected (for metrics.csv and the log)."""

    def __init__(self, config: TrainConfig, settings: RaySettings) -> None:
        import ray

        if len(config.counts()) != 1:
            raise ValueError(f"--ray takes one obstacle count; the settings ask for {config.counts()}")
        self.config, self.settings = config, settings
        if not ray.is_initialized():
            try:
                ray.init(address=settings.address, log_to_driver=False)
            except (ConnectionError, ValueError, RuntimeError) as e:
                raise ValueError(f"--ray {settings.address}: no Ray cluster to connect to ({e})") from e
        options: dict[str, Any] = {**_remote_options(), "num_cpus": 0}
        endpoint = None if settings.endpoints is None else settings.endpoints[0]
        probe = ray.remote(**options)(_probe_spec)
        offline = config.offline_toml() if config.scenario == "offline" else None
        self.spec: dict[str, Any] = ray.get(probe.remote(config.rewards_toml(), config.counts()[0], endpoint, offline), timeout=120)
        self.frames: Counter[int] = Counter()
        self._names: dict[int, str] = node_names()

    def collector(self, actor: Any, transform: Callable[[Any], Any]) -> RayCollector:  # noqa: ANN401 (the trainer's actor)
        return ray_collector(self.config, actor, self.settings.collectors, transform, self.settings.endpoints)

    def columns(self, datas: Sequence[TensorDictBase]) -> dict[str, Any]:
        """metrics.csv's Ray columns for an iteration's batches (and the running totals)."""
        for d in datas:
            self.frames.update(frames_by_node(d))
        names = node_names()
        return {
            "collectors": self.settings.collectors,
            "nodes": len(self.frames),
            "frames_by_node": " ".join(f"{names.get(t, hex(t))}={n}" for t, n in sorted(self.frames.items(), key=lambda kv: names.get(kv[0], ""))),
        }

    def next(self, it: Any) -> TensorDictBase:  # noqa: ANN401 (the collector's iterator)
        """The collector's next batch, or :class:`CollectorLost` naming the node that failed."""
        data = self._guarded(lambda: next(it))
        self._names |= node_names()
        return data

    def update_weights(self, collector: RayCollector, actor: Any) -> None:  # noqa: ANN401 (the trainer's actor)
        """Sends the learner's weights to the collectors, or :class:`CollectorLost` as for a batch:
        a node that dies while the weights are on their way fails here (it did in CI), not in
        :meth:`next`."""
        self._guarded(lambda: collector.update_policy_weights_(actor))

    def _guarded(self, call: Callable[[], Any]) -> Any:  # noqa: ANN401 (whatever the collector returns)
        import ray.exceptions as E

        known = node_names() if not self.frames else {t: a for t, a in self._names.items() if t in self.frames}
        try:
            return call()
        except (E.RayActorError, E.NodeDiedError, E.WorkerCrashedError, E.ObjectLostError, E.OwnerDiedError) as e:
            # An env's error kills its actor (see RolloutFailed); the actor's death report
            # carries the worker's traceback, and so the error.
            failed = next((line.split("RolloutFailed:", 1)[1].strip() for line in str(e).splitlines() if "RolloutFailed:" in line), None)
            if failed:
                raise CollectorLost(f"a collector's rollout failed: {failed}") from e
            alive = node_names()
            gone = sorted(a for t, a in known.items() if t not in alive)
            where = f"node {', '.join(gone)} left the cluster" if gone else "its node is still in the cluster"
            said = "; ".join(line.strip() for line in str(e).splitlines() if line.strip())[:600]
            raise CollectorLost(f"a collector was lost ({where}): {type(e).__name__}: {said}") from e
        except E.RayTaskError as e:
            cause = getattr(e, "cause", None) or e
            raise CollectorLost(f"a collector's rollout failed on node {_task_node(e, self._names)}: {type(cause).__name__}: {cause}") from e

    def summary(self) -> str:
        names = node_names()
        parts = ", ".join(f"{names.get(t, hex(t))}: {n} frames" for t, n in sorted(self.frames.items(), key=lambda kv: names.get(kv[0], "")))
        return f"collectors: {self.settings.collectors} on {len(self.frames)} nodes ({parts})"


RAY_COLUMNS = ["collectors", "nodes", "frames_by_node"]


class CollectorLost(RuntimeError):
    """A collector's batch did not come: its node died, its actor died, or its env failed (its
    daemon gone, say). Training stops here, naming the node; the checkpoint of the iterations
    done is kept, and ``--resume`` continues from it."""
