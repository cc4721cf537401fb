"""Training configuration: every setting in one place, with the defaults used by ``make demo``.

The defaults are what ``make demo`` trains with. They were chosen from short runs on this
machine (README, "Learning"): decisions held for 5 simulation steps (correlated exploration, 5×
fewer samples per simulated second), γ = 0.95 per decision (≈ 0.99 per step), 10 PPO epochs of
minibatches of 400 over each batch of 1 600 decisions, rewards scaled by 0.1 for the critic's
smooth-L1 loss, a time penalty of 1 per waiting agent and step in the team reward (ours: the
paper's progress term alone sums to the same total however late the agents arrive), and one
torch thread (two collapse beside any other busy process).

A TOML file (``--config FILE``, flat ``key = value`` lines) overrides the defaults, and each
setting also has its own command-line flag (``--hidden 128``, ``--energy-saving``), which
overrides the file. Unknown keys and values of the wrong type are refused with the key named.
"""

import argparse
import dataclasses
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Self


@dataclass
class TrainConfig:
    # what to train
    scenario: str = field(default="online", metadata={"help": "online (GNN) or offline (CNN)", "choices": ["online", "offline"]})
    obstacles: int = field(default=10, metadata={"help": "obstacles per world (the paper trains on 10)"})
    obstacle_mix: str = field(
        default="",
        metadata={
            "help": "online, ours: the obstacle counts of the worlds of one batch, comma-separated (e.g. 10,14,18: the worlds split among them as evenly as they go, one PPO update over all; --obstacles is then not used); empty: every world has --obstacles"
        },
    )
    energy_saving: bool = field(default=False, metadata={"help": "add the speed penalty to the local reward (paper Fig. 4b)"})
    beta: float = field(default=0.5, metadata={"help": "weight of the local reward (paper Eq. 3)"})
    speed_penalty: float = field(
        default=1.0, metadata={"help": "weight of the energy-saving speed penalty per unit of speed relative to the maximum (with --energy-saving)"}
    )
    time_penalty: float = field(
        default=1.0,
        metadata={"help": "ours, not the paper's: subtracted from the team reward per step for every agent not yet arrived (online; 0 = the paper's reward)"},
    )
    seed: int = field(default=0, metadata={"help": "seed of torch and of the episode seeds"})
    rounds: int = field(default=2, metadata={"help": "offline: design rounds (one move per obstacle each; the daemon allows up to 10 000)"})
    guidance: str = field(
        default="astar",
        metadata={
            "help": "offline: the agents follow A* paths (astar) or head straight for their goals (straight: the unmodified layout deadlocks)",
            "choices": ["astar", "straight"],
        },
    )
    shaping: float = field(
        default=0.0,
        metadata={
            "help": "offline, ours: weight of the design shaping reward, paid per move for the agents' start-goal corridors its obstacle leaves (minus those it enters); 0 = the paper's reward"
        },
    )
    corridor_plane: bool = field(
        default=False,
        metadata={"help": "offline, ours: one more observation plane, each cell's corridor contacts (how many agents' start-goal lines meet it)"},
    )
    # collection
    worlds: int = field(default=32, metadata={"help": "worlds stepped per request (batched EnvOptEnv)"})
    steps_per_batch: int = field(default=50, metadata={"help": "steps per world in one collected batch"})
    action_repeat: int = field(default=5, metadata={"help": "simulation steps each decision is held for (TorchRL FrameSkipTransform)"})
    reward_scale: float = field(
        default=0.1, metadata={"help": "factor on the rewards the learner sees (TorchRL RewardScaling); SPL and the other episode metrics are unaffected"}
    )
    frames: int = field(default=400_000, metadata={"help": "total decisions to train for, summed over the worlds (TorchRL frames)"})
    max_minutes: float = field(default=0.0, metadata={"help": "stop after this many minutes (0: no limit)"})
    # model
    hidden: int = field(default=32, metadata={"help": "hidden width of the MLPs"})
    layers: int = field(default=1, metadata={"help": "GNN layers K (1 = decentralized from the own observation alone)"})
    critic: str = field(default="central", metadata={"help": "central (MAPPO) or local (IPPO) critic", "choices": ["central", "local"]})
    # PPO
    lr: float = field(default=5e-4, metadata={"help": "Adam learning rate"})
    gamma: float = field(default=0.95, metadata={"help": "discount"})
    lmbda: float = field(default=0.9, metadata={"help": "GAE lambda"})
    clip_epsilon: float = field(default=0.2, metadata={"help": "PPO clip range"})
    entropy_coef: float = field(default=0.0, metadata={"help": "entropy bonus"})
    epochs: int = field(default=10, metadata={"help": "passes over each batch"})
    minibatch: int = field(default=400, metadata={"help": "world-steps per minibatch"})
    max_grad_norm: float = field(default=1.0, metadata={"help": "gradient clipping"})
    # output
    out: str = field(default="runs/online", metadata={"help": "folder for checkpoints and metrics.csv"})
    checkpoint_every: int = field(default=10, metadata={"help": "iterations between checkpoints"})
    threads: int = field(default=1, metadata={"help": "torch CPU threads"})

    def validate(self) -> Self:
        if self.scenario == "offline" and self.action_repeat != 1:
            raise ValueError(
                f"action_repeat must be 1 for the offline scenario (each decision is the design turn of a different obstacle), got {self.action_repeat}"
            )
        for f in dataclasses.fields(self):
            choices = f.metadata.get("choices")
            if choices and getattr(self, f.name) not in choices:
                raise ValueError(f"{f.name} must be one of {choices}, got {getattr(self, f.name)!r}")
        positive = [
            "obstacles",
            "action_repeat",
            "worlds",
            "steps_per_batch",
            "frames",
            "hidden",
            "layers",
            "epochs",
            "minibatch",
            "lr",
            "checkpoint_every",
            "threads",
            "rounds",
            "reward_scale",
        ]
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        for name in ("speed_penalty", "time_penalty", "shaping"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must not be negative, got {getattr(self, name)!r}")
        self.counts()  # a malformed obstacle_mix is refused here
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"beta must lie in [0, 1], got {self.beta}")
        if not (0.0 < self.gamma <= 1.0 and 0.0 <= self.lmbda <= 1.0):
            raise ValueError(f"gamma must lie in (0, 1] and lmbda in [0, 1], got {self.gamma}, {self.lmbda}")
        return self

    def counts(self) -> list[int]:
        """The obstacle counts of the worlds of a batch: ``obstacle_mix``'s, else ``[obstacles]``."""
        if not self.obstacle_mix.strip():
            return [self.obstacles]
        try:
            counts = [int(x) for x in self.obstacle_mix.split(",") if x.strip()]
        except ValueError:
            raise ValueError(f"obstacle_mix must be comma-separated obstacle counts, got {self.obstacle_mix!r}") from None
        if not counts or min(counts) < 1 or len(set(counts)) != len(counts):
            raise ValueError(f"obstacle_mix must list distinct positive counts, got {self.obstacle_mix!r}")
        if self.scenario != "online":
            raise ValueError("obstacle_mix is an online setting (the offline designer trains on one count)")
        if len(counts) > self.worlds:
            raise ValueError(f"obstacle_mix lists {len(counts)} counts for {self.worlds} worlds: at least one world each")
        return counts

    def world_split(self) -> list[tuple[int, int]]:
        """(obstacles, worlds) per count of :meth:`counts`: ``worlds`` split as evenly as it goes,
        the first counts taking one more."""
        counts = self.counts()
        share, extra = divmod(self.worlds, len(counts))
        return [(m, share + (k < extra)) for k, m in enumerate(counts)]

    def update(self, values: Mapping[str, Any], origin: "str | os.PathLike[str]") -> Self:
        names = {f.name: f for f in dataclasses.fields(self)}
        for key, value in values.items():
            name = key.replace("-", "_")
            if name not in names:
                raise ValueError(f"{origin}: unknown setting {key!r} (known: {', '.join(sorted(names))})")
            want = type(getattr(TrainConfig(), name))
            if want is float and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            if not isinstance(value, want) or (want is int and isinstance(value, bool)):
                raise ValueError(f"{origin}: {key} must be {want.__name__}, got {value!r}")
            setattr(self, name, value)
        return self

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def saved(cls, values: Mapping[str, Any], origin: "str | os.PathLike[str]") -> Self:
        """The settings a checkpoint was trained with: its saved ``values``, and for settings
        added since it was written, the behaviour it had (``SAVED_BEFORE``), not today's
        default, so that resuming an old run does not silently change its reward."""
        missing = {k: v for k, v in SAVED_BEFORE.items() if k not in values}
        return cls().update(missing, origin).update(values, origin)

    def offline_toml(self) -> str:
        """The keys of the daemon's ``[offline]`` table these settings fix."""
        return (
            f'rounds = {int(self.rounds)}\nguidance = "{self.guidance}"\nshaping = {float(self.shaping)!r}\n'
            f"corridor_plane = {'true' if self.corridor_plane else 'false'}\n"
        )

    def rewards_toml(self) -> str:
        return (
            f"[rewards]\nbeta = {float(self.beta)!r}\nenergy_saving = {'true' if self.energy_saving else 'false'}\n"
            f"speed_penalty = {float(self.speed_penalty)!r}\ntime_penalty = {float(self.time_penalty)!r}\n"
        )


# Settings added after checkpoints were first written, with the value that reproduces what those
# checkpoints were trained with (the time penalty and the offline shaping came on 15 December
# 2026; before them, the paper's reward).
SAVED_BEFORE: dict[str, Any] = {"time_penalty": 0.0, "shaping": 0.0, "corridor_plane": False}


# The offline designer's settings where they differ (docs/learning_levers.md, "Offline"): one
# decision per design turn (unscaled rewards), β = 0.1 (with β = 0.5 the stopped-move penalty
# swamped the team reward and the designer learned to stay put), the corridor plane and the
# shaping reward (ours), an entropy bonus of 0.05, and γ = 0.01 with λ = 0: each move is credited
# with its own shaping and stop penalty, the end-of-design SPL + PCTSpeed with the last move only.
# With the paper's observation and reward (γ 0.99, no shaping) the designer did not learn in
# 300 000 frames; with the shaping but γ 0.99 it did not either (the team reward's spread across
# layouts drowns a move's own effect).
OFFLINE_DEFAULTS: dict[str, Any] = {
    "action_repeat": 1,
    "epochs": 20,
    "time_penalty": 0.0,
    "gamma": 0.01,
    "lmbda": 0.0,
    "reward_scale": 1.0,
    "minibatch": 400,
    "beta": 0.1,
    "entropy_coef": 0.05,
    "shaping": 0.3,
    "corridor_plane": True,
    "frames": 400_000,
    "out": "runs/offline",
}


def defaults(scenario: str) -> TrainConfig:
    """The default settings of a scenario."""
    config = TrainConfig(scenario=scenario)
    if scenario == "offline":
        config.update(OFFLINE_DEFAULTS, "offline defaults")
    return config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One flag per setting; defaults are None so that only flags given override the file."""
    for f in dataclasses.fields(TrainConfig):
        flag = "--" + f.name.replace("_", "-")
        help = f"{f.metadata.get('help', '')} (default: {f.default})"
        if f.type is bool or isinstance(f.default, bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=help)
        else:
            parser.add_argument(flag, type=type(f.default), default=None, choices=f.metadata.get("choices"), help=help)
    parser.add_argument("--config", help="TOML file of settings (flat key = value)")


def read_file(path: "str | os.PathLike[str]") -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: {e}") from None


def given_flags(args: argparse.Namespace) -> dict[str, Any]:
    return {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig) if getattr(args, f.name, None) is not None}


def from_arguments(args: argparse.Namespace, base: TrainConfig | None = None) -> TrainConfig:
    """Settings from ``base`` (default: the scenario's defaults), then the ``--config`` file, then
    the flags given."""
    file = read_file(args.config) if getattr(args, "config", None) else {}
    flags = given_flags(args)
    if base is None:
        scenario = flags.get("scenario", file.get("scenario", "online"))
        if scenario not in ("online", "offline"):
            raise ValueError(f"scenario must be one of ['online', 'offline'], got {scenario!r}")
        base = defaults(scenario)
    return base.update(file, args.config or "").update(flags, "command line").validate()
