"""envopt's BenchMARL environment: the tasks ``EnvOptTask.ONLINE`` and ``EnvOptTask.OFFLINE``.

``ONLINE``: :class:`envopt.torchrl.EnvOptEnv`, the obstacles as agents of one group ``"agents"``
(``MarlGroupMapType.ALL_IN_ONE_GROUP``, as BenchMARL's VMAS tasks), continuous actions (each
obstacle's desired velocity). ``OFFLINE``: :class:`envopt.benchmarl.OfflineDesignerEnv`, the
centralized designer as the one agent of ``"agents"``, discrete actions (the move of the
obstacle whose turn it is). Both are batched (``num_envs`` worlds in one env, stepped in one
request), so BenchMARL does not wrap them in a ``SerialEnv``.

The task's config is the YAML file ``conf/<task>.yaml`` beside this module (``get_from_yaml()``),
checked against :class:`OnlineConfig` / :class:`OfflineConfig`: the daemon's ``endpoint`` and
``namespace``, or ``spawn_daemon: true`` for a private daemon per env (the test env and the
collector's), the world's size and the scenario's TOML overrides.
"""

import dataclasses
import functools
import pathlib
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, cast

# BenchMARL lives in make's overlay (target/benchmarl-overlay, torchrl 0.11), not in .venv where the type checker looks.
from benchmarl.environments.common import Task, TaskClass  # pyright: ignore[reportMissingImports]
from benchmarl.utils import _read_yaml_config  # pyright: ignore[reportMissingImports]
from torchrl.envs import EnvBase
from torchrl.envs.utils import MarlGroupMapType

from ..client import DEFAULT_ENDPOINT

if TYPE_CHECKING:
    import torch
    from torchrl.data import Composite

    from ..torchrl._batch import WorldBatch
    from ..torchrl.env import EnvOptEnv
    from .designer import OfflineDesignerEnv

CONF = pathlib.Path(__file__).resolve().parent / "conf"


@dataclasses.dataclass
class _Daemon:
    """The keys both tasks share: where the daemon is, and the obstacles per world."""

    endpoint: str = DEFAULT_ENDPOINT
    namespace: str = "default"
    spawn_daemon: bool = False
    timeout: float = 10.0
    obstacles: int = 10


@dataclasses.dataclass
class OnlineConfig(_Daemon):
    """``conf/online.yaml``: the keys of :class:`envopt.torchrl.EnvOptEnv` that a task sets."""

    # The episode's length in steps (also BenchMARL's evaluation rollout length).
    max_steps: int = 500
    # More TOML for the world (e.g. "[rewards]\n..."), appended to the [online] table.
    config: str = ""


@dataclasses.dataclass
class OfflineConfig(_Daemon):
    """``conf/offline.yaml``: the keys of :class:`envopt.torchrl.OfflineEnvOptEnv` that a task sets."""

    # More keys of the [offline] table (rounds, guidance, corridor_plane) and further tables.
    offline: str = ""
    config: str = ""


CONFIGS = {"ONLINE": OnlineConfig, "OFFLINE": OfflineConfig}


def _base(env: EnvBase) -> "EnvOptEnv | OfflineDesignerEnv":
    """The envopt env under BenchMARL's ``TransformedEnv`` layers."""
    while hasattr(env, "base_env"):
        env = cast(EnvBase, env.base_env)  # a TransformedEnv's
    return cast("EnvOptEnv | OfflineDesignerEnv", env)  # what _make built


def _make(scenario: str, num_envs: int, seed: int | None, device: "str | torch.device", **config: Any) -> "WorldBatch":
    """One batched env of ``num_envs`` worlds: the online ``EnvOptEnv`` (its obstacles in the
    group ``"agents"``) or the offline designer; ``config``: the task's (checked) YAML keys."""
    if scenario == "ONLINE":
        from ..torchrl import EnvOptEnv

        env = EnvOptEnv(num_worlds=num_envs, device=device, group_map=MarlGroupMapType.ALL_IN_ONE_GROUP, **config)
    else:
        from .designer import OfflineDesignerEnv

        env = OfflineDesignerEnv(num_worlds=num_envs, device=device, **config)
    if seed is not None:
        env.set_seed(seed)
    return env


class EnvOptTaskClass(TaskClass):
    """BenchMARL's ``TaskClass`` for envopt's two scenarios (see the module)."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None, device: "str | torch.device") -> Callable[[], EnvBase]:
        config = CONFIGS[self.name](**self.config).__dict__  # a dict set by hand is checked too
        # A partial of a module-level function: picklable, unlike a lambda.
        return functools.partial(_make, self.name, int(num_envs), seed, device, **config)

    def supports_continuous_actions(self) -> bool:
        return self.name == "ONLINE"

    def supports_discrete_actions(self) -> bool:
        return self.name == "OFFLINE"

    def max_steps(self, env: EnvBase) -> int:
        base = _base(env)
        if self.name == "ONLINE":
            return int(base.world_spec["max_steps"])
        return int(base.world_spec["grid"]["turns"])  # one design turn per step

    def has_render(self, env: EnvBase) -> bool:
        return self.name == "ONLINE"

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return {g: list(agents) for g, agents in _base(env).group_map.items()}

    def observation_spec(self, env: EnvBase) -> "Composite":
        return env.full_observation_spec_unbatched.clone()

    def info_spec(self, env: EnvBase) -> None:
        return None

    def state_spec(self, env: EnvBase) -> None:
        return None

    def action_spec(self, env: EnvBase) -> "Composite":
        return env.full_action_spec_unbatched.clone()

    def action_mask_spec(self, env: EnvBase) -> None:
        return None

    @staticmethod
    def env_name() -> str:
        return "envopt"


class EnvOptTask(Task):
    """envopt's tasks: ``EnvOptTask.ONLINE.get_from_yaml()`` or ``.get_task({...})``."""

    ONLINE = None
    OFFLINE = None

    @staticmethod
    def associated_class() -> type[EnvOptTaskClass]:
        return EnvOptTaskClass

    def get_from_yaml(self, path: str | None = None) -> EnvOptTaskClass:
        """The task with its config from ``path``, by default ``conf/<task>.yaml`` beside this
        module (BenchMARL's own tasks read ``benchmarl/conf/task``), checked against its dataclass."""
        file = pathlib.Path(path) if path is not None else CONF / f"{self.name.lower()}.yaml"
        return self.get_task(config=self.check_config(_read_yaml_config(str(file))))

    def check_config(self, config: dict[str, Any]) -> dict[str, Any]:
        """``config`` with every key checked (an unknown key raises ``TypeError``) and the defaults filled in."""
        return dataclasses.asdict(CONFIGS[self.name](**config))
