"""PPO training of the obstacle policies with TorchRL.

    python -m envopt.train --scenario online --obstacles 10 [--energy-saving] [--frames N] [--out DIR]
    python -m envopt.train --resume DIR/checkpoint.pt [--frames N]

Online: the GNN policy (``envopt.models``) acts for every obstacle of B worlds stepped in one
request (``envopt.torchrl.EnvOptEnv``), collected by TorchRL's ``Collector``; advantages by GAE;
TorchRL's ``ClipPPOLoss``. Offline: the CNN designer on the batched offline env. Each obstacle's
reward is the daemon's: the team reward plus β times its local penalty (paper Eq. 3), with the
speed penalty under ``--energy-saving``.

Writes ``metrics.csv`` (one row per iteration), TensorBoard events when ``tensorboard`` is
installed, and ``checkpoint.pt`` (atomically: a temporary file renamed over the old one) every
``--checkpoint-every`` iterations and at the end. ``--resume`` continues the iteration and frame
counts, the optimizer and the random generators from a checkpoint.
"""

import argparse
import csv
import functools
import json
import os
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

warnings.filterwarnings("ignore", message=".*PettingZoo.*")
warnings.filterwarnings("ignore", message=".*advantage normalization.*")
warnings.filterwarnings("ignore", message=".*missing transforms required by the policy.*")

from tensordict.nn import TensorDictModule  # noqa: E402
from torchrl.collectors import Collector  # noqa: E402
from torchrl.envs import Compose, FrameSkipTransform, RewardScaling, Transform, TransformedEnv  # noqa: E402
from torchrl.modules import ProbabilisticActor, TanhNormal  # noqa: E402
from torchrl.objectives import ClipPPOLoss, ValueEstimators  # noqa: E402

from .. import connection, cpu  # noqa: E402
from ..client import DEFAULT_ENDPOINT  # noqa: E402
from ..daemon import SpawnedDaemon  # noqa: E402
from ..errors import EnvOptError  # noqa: E402
from . import config as C  # noqa: E402
from . import distributed  # noqa: E402
from .checkpoint import build_networks, load_checkpoint  # noqa: E402, F401 (both also re-exported for callers of envopt.train)

if TYPE_CHECKING:
    from tensordict import TensorDictBase
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    from ..protocol import JSONObject

# One row of metrics.csv (METRICS).
Row = dict[str, float]

GROUP = "obstacles"
# obstacle_mix: the env of the k-th count draws its episode seeds from seed + k × this.
MIX_SEED_STRIDE = 1_000_003
# ``reward``: the mean reward the learner saw per decision (after ``reward_scale``, summed over the
# ``action_repeat`` steps of a decision); spl, pct_speed, success_rate, obstacle_travel: means over
# the episodes that ended in the iteration (stochastic policy). Each episode counts once, when it
# ends, so the first iterations see the short, successful ones only and an iteration lags the
# policy by up to an episode: a trend, not a result (envopt.evaluate runs every trial to its end).
METRICS = [
    "iteration",
    "frames",
    "sim_steps",
    "seconds",
    "fps",
    "reward",
    "episodes",
    "spl",
    "pct_speed",
    "success_rate",
    "obstacle_travel",
    "loss_objective",
    "loss_critic",
    "loss_entropy",
    "collect_s",
    "request_s",
    "env_s",
    "train_s",
]


class Trainer:
    """Builds env, networks, collector and loss from a :class:`~envopt.config.TrainConfig`."""

    def __init__(
        self,
        config: C.TrainConfig,
        endpoint: str = DEFAULT_ENDPOINT,
        spawn_daemon: bool = False,
        state: dict[str, Any] | None = None,
        ray: distributed.RaySettings | None = None,
    ) -> None:
        self.config = config.validate()
        cpu.pin_torch()
        torch.set_num_threads(config.threads)
        torch.manual_seed(config.seed)
        # One batched env per obstacle count (obstacle_mix): the same policy collects from all,
        # and one update learns from all (``update``). The first is the env of a single count.
        self.base_envs: list[Any] = []
        self._daemon: SpawnedDaemon | None = None
        self.ray: distributed.RayRun | None = None
        try:
            if ray is not None:  # collection on the cluster (envopt.learn.distributed): no env here
                self.ray = distributed.RayRun(config, ray)
            elif config.scenario == "online":
                from ..torchrl import EnvOptEnv

                if spawn_daemon and len(config.counts()) > 1:  # one private daemon for every count's env
                    self._daemon = SpawnedDaemon()
                    endpoint, spawn_daemon = self._daemon.endpoint, False
                for m, worlds in config.world_split():
                    self.base_envs.append(EnvOptEnv(num_worlds=worlds, obstacles=m, endpoint=endpoint, spawn_daemon=spawn_daemon, config=config.rewards_toml()))
            else:
                from ..torchrl import OfflineEnvOptEnv

                self.base_envs.append(
                    OfflineEnvOptEnv(
                        num_worlds=config.worlds,
                        obstacles=config.obstacles,
                        endpoint=endpoint,
                        spawn_daemon=spawn_daemon,
                        config=config.rewards_toml(),
                        offline=config.offline_toml(),
                    )
                )
            self.base_env = self.base_envs[0] if self.base_envs else None
            self.world_spec = self.ray.spec if self.ray is not None else self.base_envs[0].world_spec
            self.envs = [self._transformed(b) for b in self.base_envs]
            for k, env in enumerate(self.envs):
                env.set_seed(config.seed + MIX_SEED_STRIDE * k)
            self.env = self.envs[0] if self.envs else None
            self.policy, self.critic = build_networks(config, self.world_spec)
            self.actor = make_actor(config, self.world_spec, self.policy)
            self.value = make_value(config, self.critic)
            self.loss = make_loss(config, self.actor, self.value)
            self.optim = torch.optim.Adam(self.loss.parameters(), lr=config.lr, fused=True)
            self.iteration, self.frames, self.seconds, self.sim_steps = 0, 0, 0.0, 0
            if state is not None:
                self.load_state(state)
            self.collectors: list[Any] = [
                Collector(env, self.actor, frames_per_batch=len(b.worlds) * config.steps_per_batch, total_frames=-1)
                for env, b in zip(self.envs, self.base_envs, strict=True)
            ]
            if self.ray is not None:
                self.collectors = [self.ray.collector(self.actor, functools.partial(transformed, config))]
            self.collector = self.collectors[0]
        except BaseException:
            for b in self.base_envs:
                b.close()
            if self._daemon is not None:
                self._daemon.stop()
            raise

    def _transformed(self, base: Any) -> Any:  # noqa: ANN401 (an EnvOptEnv or OfflineEnvOptEnv, and the TransformedEnv over it)
        return transformed(self.config, base)

    # -- checkpoints --------------------------------------------------------------------------

    def state(self) -> dict[str, Any]:
        return {
            "format": "envopt-checkpoint-1",
            "config": self.config.as_dict(),
            "world_spec": self.world_spec,
            "policy": self.policy.state_dict(),
            "critic": self.critic.state_dict(),
            "optimizer": self.optim.state_dict(),
            "iteration": self.iteration,
            "frames": self.frames,
            "sim_steps": self.sim_steps,
            "seconds": self.seconds,
            "torch_rng": torch.get_rng_state(),
            # None on Ray: the collectors' seed streams stay on their nodes.
            "episode_seeds": None if self.base_env is None else self.base_env._seeds.bit_generator.state,
            # obstacle_mix: the other counts' envs' seed streams, in the order of TrainConfig.counts
            "episode_seeds_mix": [b._seeds.bit_generator.state for b in self.base_envs[1:]],
            "cpu": cpu.status(),
        }

    def load_state(self, state: dict[str, Any]) -> None:
        self.policy.load_state_dict(state["policy"])
        self.critic.load_state_dict(state["critic"])
        self.optim.load_state_dict(state["optimizer"])
        self.iteration, self.frames, self.seconds = state["iteration"], state["frames"], state["seconds"]
        # Checkpoints written before world-steps were counted: the upper bound.
        self.sim_steps = state.get("sim_steps", self.frames * self.config.action_repeat)
        torch.set_rng_state(state["torch_rng"])
        if self.base_env is None:  # on Ray: the collectors seed their episodes from the settings' seed
            return
        if state["episode_seeds"] is not None:
            self.base_env._seeds.bit_generator.state = state["episode_seeds"]
        saved = C.TrainConfig.saved(state.get("config", {}), "the checkpoint").counts()
        if saved != self.config.counts():
            raise ValueError(f"the checkpoint was trained on obstacle counts {saved}, the settings ask for {self.config.counts()}")
        mix = state.get("episode_seeds_mix", [])
        if len(mix) != len(self.base_envs) - 1:
            raise ValueError(f"the checkpoint holds {len(mix) + 1} obstacle counts' episode seeds, the settings {len(self.base_envs)}")
        for b, seeds in zip(self.base_envs[1:], mix, strict=True):
            b._seeds.bit_generator.state = seeds

    def save(self, path: str) -> None:
        save_atomic(self.state(), path)

    # -- the loop -----------------------------------------------------------------------------

    def train(self, frames: int | None = None, out: str | None = None, progress: bool = True, log: Callable[[Row], object] | None = None) -> list[Row]:
        """Trains until ``frames`` world-steps in all (default: the config's); returns the rows logged."""
        cfg = self.config
        frames = cfg.frames if frames is None else frames
        out = cfg.out if out is None else out
        os.makedirs(out, exist_ok=True)
        with open(os.path.join(out, "config.json"), "w") as fh:
            json.dump(cfg.as_dict(), fh, indent=1)
        rows: list[Row] = []
        writer = _tensorboard(out)
        deadline = time.monotonic() + cfg.max_minutes * 60 if cfg.max_minutes > 0 else None
        bar = _progress(frames, self.frames, progress)
        csv_path = os.path.join(out, "metrics.csv")
        new_csv = not os.path.exists(csv_path) or self.iteration == 0
        if not new_csv:
            _keep_rows_up_to(csv_path, self.iteration)
        with open(csv_path, "w" if new_csv else "a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=METRICS + (distributed.RAY_COLUMNS if self.ray is not None else []))
            if new_csv:
                w.writeheader()
            its = [iter(c) for c in self.collectors]
            while self.frames < frames and (deadline is None or time.monotonic() < deadline):
                timing = self._timing()
                t0 = time.perf_counter()
                datas = [next(it) for it in its] if self.ray is None else [self.ray.next(it) for it in its]
                t1 = time.perf_counter()
                losses = self.update(datas)
                t2 = time.perf_counter()
                for c in self.collectors:
                    if self.ray is not None:
                        self.ray.update_weights(c, self.actor)
                    else:
                        c.update_policy_weights_()
                self.iteration += 1
                numel = sum(d.numel() for d in datas)
                self.frames += numel
                # Simulated world-steps: fewer than frames × action_repeat when an episode ends
                # inside a held decision.
                self.sim_steps += self._timing().get("world_steps", 0) - timing.get("world_steps", 0)
                if self.ray is not None:  # the collectors' envs count theirs: here the upper bound
                    self.sim_steps += numel * cfg.action_repeat
                self.seconds += t2 - t0
                row = self.row(datas, losses, t1 - t0, t2 - t1, timing)
                rows.append(row)
                w.writerow(row)
                fh.flush()
                if writer is not None:
                    for k, v in row.items():
                        if k not in ("iteration", "frames") and v == v:
                            writer.add_scalar(k, v, self.frames)
                if bar is not None:
                    bar.update(numel)
                    bar.set_postfix(fps=f"{row['fps']:.0f}", reward=f"{row['reward']:.3f}", spl=f"{row['spl']:.3f}")
                if log is not None:
                    log(row)
                if self.iteration % cfg.checkpoint_every == 0:
                    self.save(os.path.join(out, "checkpoint.pt"))
        self.save(os.path.join(out, "checkpoint.pt"))
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
        return rows

    def _timing(self) -> dict[str, float]:
        """The envs' timing counters, summed over the obstacle counts."""
        out: dict[str, float] = {}
        for b in self.base_envs:
            for k, v in getattr(b, "timing", {}).items():
                out[k] = out.get(k, 0) + v
        return out

    def update(self, datas: "Sequence[TensorDictBase] | TensorDictBase") -> dict[str, float]:
        """PPO epochs over one batch from each obstacle count's env (a single TensorDict: one
        count). Each count's advantages are its own; every epoch draws its minibatches from each
        count's samples in proportion to their number and takes them in turn."""
        cfg = self.config
        if not isinstance(datas, Sequence):
            datas = [datas]
        keys = self.loss.tensor_keys
        needed = dict.fromkeys([*self.actor.in_keys, *self.value.in_keys, keys.action, keys.sample_log_prob, keys.advantage, keys.value_target])
        flats = []
        for data in datas:
            if cfg.scenario == "online":
                shape = data.get(("next", GROUP, "reward")).shape
                for key in ("done", "terminated"):
                    data.set(("next", GROUP, key), data.get(("next", key)).unsqueeze(-1).expand(shape))
            with torch.no_grad():
                self.loss.value_estimator(data, params=self.loss.critic_network_params, target_params=self.loss.target_critic_network_params)
            # Only what the loss reads from a minibatch: indexing then copies 5 entries, not 16.
            flats.append(data.select(*needed).reshape(-1))  # pyright: ignore[reportArgumentType] -- torchrl types tensor_keys' fields loosely (list or None too); these are keys
        total_n = sum(f.numel() for f in flats)
        sizes = [min(cfg.minibatch * f.numel() // total_n, f.numel()) or 1 for f in flats] if len(flats) > 1 else [min(cfg.minibatch, flats[0].numel())]
        sums = {"loss_objective": 0.0, "loss_critic": 0.0, "loss_entropy": 0.0}
        n = 0
        for _ in range(cfg.epochs):
            batches = []
            for flat, size in zip(flats, sizes, strict=True):
                order = torch.randperm(flat.numel())
                batches.append([flat[order[start : start + size]] for start in range(0, flat.numel() - size + 1, size)])
            for step in range(max(len(b) for b in batches)):
                for b in batches:
                    if step >= len(b):
                        continue
                    lv = self.loss(b[step])
                    total = sum(v for k, v in lv.items() if k.startswith("loss_"))
                    self.optim.zero_grad()
                    total.backward()  # pyright: ignore[reportAttributeAccessIssue] -- a sum of loss tensors, not the int 0 sum() starts from
                    torch.nn.utils.clip_grad_norm_(self.loss.parameters(), cfg.max_grad_norm)
                    self.optim.step()
                    for k in sums:
                        if k in lv.keys():
                            sums[k] += float(lv[k].detach())
                    n += 1
        return {k: v / max(n, 1) for k, v in sums.items()}

    def row(self, datas: "Sequence[TensorDictBase]", losses: dict[str, float], collect_s: float, train_s: float, timing_before: dict[str, float]) -> Row:
        reward_key = ("next", GROUP, "reward") if self.config.scenario == "online" else ("next", "reward")
        episodes = [s for b in self.base_envs for _, s in b.finished]
        if self.ray is not None:
            episodes += [e for d in datas for e in distributed.finished_episodes(d)]
        for b in self.base_envs:
            b.finished.clear()
        rewards = [d.get(reward_key) for d in datas]
        reward = float(rewards[0].mean()) if len(rewards) == 1 else float(sum(r.sum() for r in rewards) / sum(r.numel() for r in rewards))
        numel = sum(d.numel() for d in datas)

        def mean(key: str) -> float:
            return float(np.mean([e[key] for e in episodes])) if episodes else float("nan")

        timing = self._timing()
        spent = {k: timing[k] - timing_before.get(k, 0.0) for k in timing}
        return {
            "iteration": self.iteration,
            "frames": self.frames,
            "sim_steps": self.sim_steps,
            "seconds": round(self.seconds, 3),
            "fps": numel / max(collect_s + train_s, 1e-9),
            "reward": reward,
            "episodes": len(episodes),
            "spl": mean("spl"),
            "pct_speed": mean("pct_speed"),
            "success_rate": mean("success_rate"),
            "obstacle_travel": mean("obstacle_travel"),
            **losses,
            "collect_s": round(collect_s, 4),
            "request_s": round(spent.get("request_s", float("nan")), 4),
            "env_s": round(spent.get("step_s", float("nan")), 4),
            "train_s": round(train_s, 4),
            **(self.ray.columns(datas) if self.ray is not None else {}),
        }

    def close(self) -> None:
        for c in self.collectors:
            try:
                c.shutdown()
            except Exception:
                pass
        for b in self.base_envs:
            b.close()
        if self._daemon is not None:
            self._daemon.stop()


class _First(torch.nn.Module):
    def __init__(self, net: torch.nn.Module, index: int) -> None:
        super().__init__()
        self.net, self.index = net, index

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)[self.index]


def transformed(config: C.TrainConfig, base: Any) -> Any:  # noqa: ANN401 (an EnvOptEnv or OfflineEnvOptEnv, and the TransformedEnv over it)
    """``base`` with the settings' transforms: decisions held for ``action_repeat`` steps, rewards scaled."""
    transforms: list[Transform] = []
    if config.action_repeat > 1:
        transforms.append(FrameSkipTransform(config.action_repeat))
    if config.reward_scale != 1.0:
        transforms.append(RewardScaling(0.0, config.reward_scale, in_keys=[base.reward_key]))
    return TransformedEnv(base, Compose(transforms)) if transforms else base


def make_actor(config: C.TrainConfig, spec: "JSONObject", policy: torch.nn.Module) -> ProbabilisticActor:
    if config.scenario == "online":
        high = float(spec["action"]["high"])
        module = TensorDictModule(policy, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "loc"), (GROUP, "scale")])
        return ProbabilisticActor(
            module,
            in_keys=[(GROUP, "loc"), (GROUP, "scale")],
            out_keys=[(GROUP, "action")],
            distribution_class=TanhNormal,
            distribution_kwargs={"low": -high, "high": high},
            return_log_prob=True,
            log_prob_key=(GROUP, "action_log_prob"),
        )
    from torch.distributions import Categorical as Cat

    module = TensorDictModule(_First(policy, 0), in_keys=["observation"], out_keys=["logits"])
    return ProbabilisticActor(module, in_keys=["logits"], out_keys=["action"], distribution_class=Cat, return_log_prob=True, log_prob_key="action_log_prob")


def make_value(config: C.TrainConfig, critic: torch.nn.Module) -> TensorDictModule:
    if config.scenario == "online":
        return TensorDictModule(critic, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "state_value")])
    return TensorDictModule(_First(critic, 1), in_keys=["observation"], out_keys=["state_value"])


def make_loss(config: C.TrainConfig, actor: ProbabilisticActor, value: TensorDictModule) -> ClipPPOLoss:
    loss = ClipPPOLoss(actor_network=actor, critic_network=value, clip_epsilon=config.clip_epsilon, entropy_coeff=config.entropy_coef, normalize_advantage=True)
    if config.scenario == "online":
        loss.set_keys(
            reward=(GROUP, "reward"),
            action=(GROUP, "action"),
            sample_log_prob=(GROUP, "action_log_prob"),
            value=(GROUP, "state_value"),
            done=(GROUP, "done"),
            terminated=(GROUP, "terminated"),
        )
    else:
        loss.set_keys(sample_log_prob="action_log_prob")
    # Without vmap: the GNN's sparse message pass (an edge list from the masks) has a
    # data-dependent size, which vmap cannot batch; the critic then runs once on the batch and
    # once on the next observations, the same values.
    loss.make_value_estimator(ValueEstimators.GAE, gamma=config.gamma, lmbda=config.lmbda, deactivate_vmap=True)
    return loss


def _keep_rows_up_to(path: str, iteration: int) -> None:
    """Drops rows logged after ``iteration`` (a run stopped between checkpoints), so that a
    resumed run does not log them twice."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    kept = [r for r in rows if int(r["iteration"]) <= iteration]
    if len(kept) != len(rows) or (rows and list(rows[0]) != METRICS):
        with open(path + ".tmp", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=METRICS, extrasaction="ignore")
            w.writeheader()
            w.writerows(kept)
        os.replace(path + ".tmp", path)


def save_atomic(state: dict[str, Any], path: str) -> None:
    """Writes ``state`` to ``path`` through a temporary file in the same folder and a rename, so
    a crash leaves either the old checkpoint or the new one, never a torn file."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    tmp = os.path.join(folder, f".{os.path.basename(path)}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        torch.save(state, fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _tensorboard(out: str) -> "SummaryWriter | None":
    try:
        from torch.utils.tensorboard import SummaryWriter
    except Exception:  # tensorboard is optional
        return None
    return SummaryWriter(out)


def _progress(total: int, initial: int, enabled: bool) -> "tqdm[Any] | None":
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, initial=initial, unit="frame", dynamic_ncols=True, file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m envopt.train", description="PPO training of the envopt obstacle policies (TorchRL).")
    C.add_arguments(p)
    p.add_argument("--resume", help="checkpoint to continue from (its settings, overridden by flags given)")
    connection.add_arguments(p, namespace=False, spawn_daemon=True, endpoint_help=f"daemon endpoint (default: {DEFAULT_ENDPOINT})")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    distributed.add_arguments(p)
    args = p.parse_args(argv)
    state = None
    try:
        if args.resume:
            state = load_checkpoint(args.resume)
            base = C.TrainConfig.saved(state["config"], args.resume)
            config = C.from_arguments(args, base)
            if config.scenario != base.scenario:
                raise ValueError(f"{args.resume} holds a {base.scenario} policy; it cannot resume as {config.scenario}")
            if args.out is None:
                config.out = os.path.dirname(os.path.abspath(args.resume))
        else:
            config = C.from_arguments(args)
        ray = distributed.from_arguments(args)
    except (ValueError, OSError) as e:
        print(f"envopt.train: {e}", file=sys.stderr)
        return 2
    try:
        trainer = Trainer(config, args.endpoint, args.spawn_daemon, state, ray)
    except EnvOptError as e:
        print(f"envopt.train: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    except (RuntimeError, KeyError) as e:  # load_state_dict: the checkpoint does not fit the settings
        print(f"envopt.train: the checkpoint does not fit these settings: {e}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError) as e:  # FileNotFoundError: --spawn-daemon without a binary
        print(f"envopt.train: {e}", file=sys.stderr)
        return 2
    try:
        rows = trainer.train(progress=not args.no_progress)
    except KeyboardInterrupt:
        trainer.save(os.path.join(config.out, "checkpoint.pt"))
        print(f"interrupted; checkpoint at {os.path.join(config.out, 'checkpoint.pt')}", file=sys.stderr)
        return 130
    except distributed.CollectorLost as e:
        trainer.save(os.path.join(config.out, "checkpoint.pt"))
        print(f"envopt.train: {e}; the {trainer.iteration} iterations done are in {os.path.join(config.out, 'checkpoint.pt')} (--resume)", file=sys.stderr)
        return 1
    finally:
        trainer.close()
    last = rows[-1] if rows else {}
    if trainer.ray is not None:
        print(trainer.ray.summary())
    print(
        f"trained {trainer.frames} frames in {trainer.seconds:.0f} s; last SPL {last.get('spl', float('nan')):.3f}; checkpoint {os.path.join(config.out, 'checkpoint.pt')}"
    )
    return 0


if __name__ == "__main__":
    from ..cpu import reexec_pinned

    reexec_pinned("python -m envopt.train")
    sys.exit(main())
