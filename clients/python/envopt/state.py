"""A world's full state (the ``state`` message), as :meth:`envopt.Client.state` returns it."""

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import protocol as P
from .errors import ProtocolMismatch

AGENT_COLUMNS = ("x", "y", "vx", "vy", "radius", "goal_x", "goal_y")
OBSTACLE_COLUMNS = ("x", "y", "vx", "vy", "half_width", "half_height")


@dataclass(frozen=True)
class WorldState:
    """One snapshot of a world: positions in metres, velocities in m/s.

    ``agents`` f32 [n, 7]: columns :data:`AGENT_COLUMNS` (x, y, vx, vy, radius, goal x, goal y);
    ``obstacles`` f32 [m, 6]: columns :data:`OBSTACLE_COLUMNS` (x, y, vx, vy, half width, half
    height). ``step`` counts the steps of ``episode`` taken so far. The arrays are the caller's
    own (writable) copies.
    """

    world: str
    episode: int
    step: int
    agents: NDArray[np.float32]
    obstacles: NDArray[np.float32]

    @classmethod
    def from_frame(cls, frame: P.Frame) -> "WorldState":
        """The state in a ``state`` frame; raises :class:`ProtocolMismatch` when it is not one."""
        if frame.kind != "state":
            raise ProtocolMismatch(f"expected a state reply, got {frame.kind!r}", "unexpected_message")
        arrays: dict[str, NDArray[np.float32]] = {}
        for name, columns in (("agents", AGENT_COLUMNS), ("obstacles", OBSTACLE_COLUMNS)):
            a = frame.arrays.get(name)
            if a is None or a.ndim != 2 or a.shape[1] != len(columns):
                shape = None if a is None else a.shape
                raise ProtocolMismatch(f"state of {frame.world!r}: {name} must be f32 [rows, {len(columns)}], got {shape}", "malformed")
            arrays[name] = np.array(a, dtype=np.float32)
        return cls(frame.world, int(frame.episode), int(frame.step), arrays["agents"], arrays["obstacles"])
