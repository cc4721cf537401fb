"""The PettingZoo arguments both envs take the same way: ``max_cycles`` and ``render_mode``."""

import tomllib
import uuid
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ..daemon import connect
from . import render as R

if TYPE_CHECKING:
    from ..client import Client
    from ..daemon import SpawnedDaemon
    from ..protocol import JSONObject


class _WorldEnv(Protocol):
    """What :func:`open_world` sets and calls on either env (typing only: naming the two env
    classes here would import each of them back from the module they import)."""

    client: "Client"
    _daemon: "SpawnedDaemon | None"
    world: str

    def close(self) -> None: ...


def with_max_cycles(config: str, max_cycles: int | None, key: str, limit: int, meaning: str) -> str:
    """``config`` (TOML of the scenario's table) with ``key = max_cycles`` put first; a
    ``ValueError`` for a value outside 1..``limit`` or for ``key`` given in ``config`` as well."""
    if max_cycles is None:
        return config
    if isinstance(max_cycles, bool) or not isinstance(max_cycles, int | np.integer) or not 1 <= max_cycles <= limit:
        raise ValueError(f"max_cycles must be an integer in 1..{limit} ({meaning}), got {max_cycles!r}")
    try:
        given = key in tomllib.loads(config)
    except tomllib.TOMLDecodeError:
        given = False  # the daemon names what is wrong with the TOML
    if given:
        raise ValueError(f"give the {meaning} once: max_cycles, or {key} in config")
    return f"{key} = {int(max_cycles)}\n{config}"


def window_for(metadata: dict[str, Any], render_mode: str | None) -> "R.Window | None":
    """Checks ``render_mode`` against ``metadata``; for ``"human"`` opens the window now, so that
    with no display the error (``NoDisplay``) comes before any world is created."""
    if render_mode not in (None, *metadata["render_modes"]):
        raise ValueError(f"render_mode {render_mode!r} is not supported (use 'human' or 'rgb_array')")
    return R.Window(metadata["name"], metadata["render_fps"]) if render_mode == "human" else None


def open_world(env: _WorldEnv, endpoint: str, namespace: str, spawn_daemon: bool, timeout: float, scenario: str, toml: str) -> "JSONObject":
    """Connects ``env`` (its ``client``, private ``_daemon`` and ``world``) and creates its world;
    returns the spec. On failure ``env.close()`` releases whatever was opened (its window too)."""
    try:
        env.client, env._daemon = connect(endpoint, namespace, spawn_daemon, timeout)
        env.world = f"pz-{uuid.uuid4().hex[:12]}"
        return env.client.create(env.world, scenario, toml)
    except BaseException:
        env.close()
        raise
