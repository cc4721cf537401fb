"""A trained online policy that runs without the training stack: numpy only.

``python -m envopt.export CHECKPOINT OUT.npz`` writes the GNN actor of a checkpoint as a ``.npz``
file: one float32 array per weight, named as in the actor's ``state_dict``, and one array
``__meta__`` holding UTF-8 JSON (format ``envopt-policy-1``, the layout, the feature scales, the
action bound, ``action_repeat``, the world spec it was trained on). :class:`PolicyFile` loads it
and computes the deterministic action of the online actor, ``high * tanh(loc)`` (the location of
the tanh-normal, as :mod:`envopt.learn.evaluate` acts), with the same arithmetic as
:class:`envopt.learn.models.GNN`:

- :meth:`PolicyFile.first_layer`: an obstacle's own observation → its hidden state (layer 1);
- :meth:`PolicyFile.layer`: layer l = 2..K, its state and its neighbours' states → its new state
  (one communication round);
- :meth:`PolicyFile.head`: hidden state → action;
- :meth:`PolicyFile.act`: all three over one world's rows, the obstacle graph built from the
  positions in the observations; :meth:`PolicyFile.act_local`: one obstacle alone (K = 1).

The policy decides once every ``action_repeat`` simulation steps and holds the action in between,
as it was trained. The row layout comes from :mod:`envopt.layout` (re-exported here). Importing
this module does not import torch; only :meth:`PolicyFile.from_checkpoint` needs it, and
``load_checkpoint``, ``build_networks`` and ``CHECKPOINT_FORMAT``, which stay importable from
here but live in :mod:`envopt.learn.checkpoint`.
"""

import math
import os
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Self

import numpy as np
from numpy.typing import ArrayLike

from .layout import AGENT, NEIGHBOUR, OBSTACLE, OWN, split_rows, within_graph
from .npz import META as META  # part of this module's interface
from .npz import PolicyNpz, check_format, fit_weights, read_npz

if TYPE_CHECKING:
    from .designer import DesignerFile

FORMAT = "envopt-policy-1"
# Checkpoints are read by envopt.learn.checkpoint (torch); these names stay importable from here.
_FROM_CHECKPOINT = ("CHECKPOINT_FORMAT", "build_networks", "load_checkpoint")


def __getattr__(name: str) -> Any:  # noqa: ANN401 (a module's __getattr__: names of several types)
    """``CHECKPOINT_FORMAT``, ``build_networks`` and ``load_checkpoint``, from
    :mod:`envopt.learn.checkpoint` when first asked for (importing this module imports no torch)."""
    if name in _FROM_CHECKPOINT:
        from .learn import checkpoint

        return getattr(checkpoint, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _edge_shapes(prefix: str, node: int, edge: int, hidden: int) -> dict[str, tuple[int, ...]]:
    return {
        f"{prefix}.node.weight": (hidden, node),
        f"{prefix}.node.bias": (hidden,),
        f"{prefix}.edge.weight": (hidden, edge),
        f"{prefix}.out.weight": (hidden, hidden),
        f"{prefix}.out.bias": (hidden,),
    }


def _mlp_shapes(prefix: str, inputs: int, hidden: int) -> dict[str, tuple[int, ...]]:
    return {f"{prefix}.0.weight": (hidden, inputs), f"{prefix}.0.bias": (hidden,), f"{prefix}.2.weight": (hidden, hidden), f"{prefix}.2.bias": (hidden,)}


def weight_shapes(hidden: int, layers: int) -> dict[str, tuple[int, ...]]:
    """The GNN actor's ``state_dict`` names and shapes for a hidden width and K layers."""
    shapes = {
        **_mlp_shapes("gnn.embed", OWN, hidden),
        **_edge_shapes("gnn.message", hidden, NEIGHBOUR, hidden),
        **_mlp_shapes("gnn.update", 2 * hidden, hidden),
    }
    for k in range(layers - 1):
        shapes |= _edge_shapes(f"gnn.messages.{k}", hidden, hidden + 2, hidden) | _mlp_shapes(f"gnn.updates.{k}", 2 * hidden, hidden)
    return shapes | {"head.weight": (4, hidden), "head.bias": (4,)}


def load_policy(path: "str | os.PathLike[str]") -> "PolicyFile | DesignerFile":
    """An exported policy file of either kind, by the format its metadata names: the online GNN
    (:class:`PolicyFile`, ``envopt-policy-1``) or the offline designer
    (:class:`~envopt.designer.DesignerFile`, ``envopt-designer-1``)."""
    from .designer import FORMAT as DESIGNER
    from .designer import DesignerFile

    arrays, meta = read_npz(path, f"{FORMAT} or {DESIGNER}")
    kinds: dict[str, Any] = {FORMAT: PolicyFile, DESIGNER: DesignerFile}
    kind = kinds.get(str(meta.get("format")))
    if kind is None:
        raise ValueError(f"{path}: format {meta.get('format')!r}, expected {FORMAT!r} or {DESIGNER!r}")
    return kind(arrays, meta, os.fspath(path))


class _Linear:
    """y = x Wᵀ + b, with Wᵀ kept contiguous (float64)."""

    def __init__(self, weights: Mapping[str, np.ndarray], name: str, bias: bool = True) -> None:
        self.wt = np.ascontiguousarray(weights[f"{name}.weight"].T, dtype=np.float64)
        self.b = np.asarray(weights[f"{name}.bias"], dtype=np.float64) if bias else None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        y = x @ self.wt
        return y if self.b is None else y + self.b


class _MLP:
    """Linear, tanh, linear (``models.mlp`` with depth 2)."""

    def __init__(self, weights: Mapping[str, np.ndarray], name: str) -> None:
        self.first, self.second = _Linear(weights, f"{name}.0"), _Linear(weights, f"{name}.2")

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.second(np.tanh(self.first(x)))


class _Edge:
    """``models.EdgeMLP``: Σ_j mask_j (W2 tanh(W1 [h; x_j] + b1) + b2), with W2 applied to the sum."""

    def __init__(self, weights: Mapping[str, np.ndarray], name: str) -> None:
        self.node = _Linear(weights, f"{name}.node")
        self.edge = _Linear(weights, f"{name}.edge", bias=False)
        self.out = _Linear(weights, f"{name}.out", bias=False)
        self.out_bias = np.asarray(weights[f"{name}.out.bias"], dtype=np.float64)

    def __call__(self, h: np.ndarray, x: np.ndarray, mask: np.ndarray) -> np.ndarray:
        z = np.tanh(self.node(h)[..., None, :] + self.edge(x))
        return self.out((z * mask[..., None]).sum(-2)) + mask.sum(-1, keepdims=True) * self.out_bias


class PolicyFile(PolicyNpz):
    """The deterministic online GNN actor in numpy (see the module): ``weights`` named and shaped
    as the actor's ``state_dict`` (:func:`weight_shapes`), ``meta`` as in the file. Computes in
    float64; observations may be float32 (as the daemon sends them)."""

    FORMAT = FORMAT

    def __init__(self, weights: Mapping[str, ArrayLike], meta: Mapping[str, Any], source: str = "<memory>") -> None:
        self.meta, self.source = dict(meta), str(source)
        check_format(self.meta, FORMAT, source)
        try:
            hidden, layers = int(self.meta["hidden"]), int(self.meta["layers"])
            layout, scales = self.meta["layout"], self.meta["scales"]
            self.max_agents, self.max_obstacles = int(layout["max_agents"]), int(layout["max_obstacles"])
            self.radius, self.speed, self.extent = float(scales["radius"]), float(scales["speed"]), float(scales["extent"])
            self.center = np.asarray(scales["center"], dtype=np.float64).reshape(2)
            # None: the own position as the world gives it; a width: within its tile (in_tiles).
            self.tile_width: float | None = None
            self.meta["high"], self.meta["action_repeat"] = float(self.meta["high"]), int(self.meta["action_repeat"])
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{source}: metadata incomplete or malformed ({type(e).__name__}: {e})") from None
        if hidden < 1 or layers < 1:
            raise ValueError(f"{source}: hidden {hidden} and layers {layers} must be positive")
        want = OWN + self.max_agents * (AGENT + 1) + self.max_obstacles * (OBSTACLE + 1)
        if int(layout.get("width", want)) != want:
            raise ValueError(
                f"{source}: observation width {layout['width']} does not match {self.max_agents} agents and {self.max_obstacles} obstacles ({want})"
            )
        self.weights = fit_weights(weights, weight_shapes(hidden, layers), f"a {layers}-layer GNN of width {hidden}", source)
        self.meta["layout"] = {"max_agents": self.max_agents, "max_obstacles": self.max_obstacles, "width": want}
        self.embed, self.message, self.update = _MLP(self.weights, "gnn.embed"), _Edge(self.weights, "gnn.message"), _MLP(self.weights, "gnn.update")
        self.messages = [_Edge(self.weights, f"gnn.messages.{k}") for k in range(layers - 1)]
        self.updates = [_MLP(self.weights, f"gnn.updates.{k}") for k in range(layers - 1)]
        self.head_linear = _Linear(self.weights, "head")

    # -- files (load and save: envopt.npz.PolicyNpz) -------------------------------------------

    @classmethod
    def from_checkpoint(cls, path: "str | os.PathLike[str]") -> Self:
        """The actor of a training checkpoint (needs torch: :func:`envopt.learn.checkpoint.actor_export`).
        ValueError for an offline (CNN) one."""
        from .learn.checkpoint import actor_export

        weights, meta = actor_export(path)
        return cls.exported(weights, meta, path)

    # -- properties -----------------------------------------------------------------------------

    @property
    def layers(self) -> int:
        """K: 1 + the communication rounds per decision."""
        return int(self.meta["layers"])

    @property
    def hidden(self) -> int:
        return int(self.meta["hidden"])

    @property
    def action_repeat(self) -> int:
        """Simulation steps each decision is held for."""
        return int(self.meta["action_repeat"])

    @property
    def high(self) -> float:
        """The action bound: actions lie in [−high, high]."""
        return float(self.meta["high"])

    @property
    def width(self) -> int:
        """D, the width of an observation row."""
        return int(self.meta["layout"]["width"])

    # -- the forward pass -------------------------------------------------------------------------

    def _features(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``models.split_observation`` in numpy: [..., D] → (own [..., 6], neighbours [..., A+O, 9], mask [..., A+O])."""
        if obs.shape[-1] != self.width:
            raise ValueError(f"observations have width {obs.shape[-1]}, the policy needs {self.width}")
        a, o, lead = self.max_agents, self.max_obstacles, obs.shape[:-1]
        r, v, e = self.radius, self.speed, self.extent
        _, agents, agent_mask, obstacles, obstacle_mask = split_rows(obs, a, o)
        position = obs[..., 0:2]
        if self.tile_width is not None:
            position = np.stack([np.mod(position[..., 0], self.tile_width), position[..., 1]], -1)
        own = np.concatenate([(position - self.center) / e, obs[..., 2:4] / v, obs[..., 4:6] / r], -1)
        # agents: offset, velocity, goal offset, radius, arrived, is_agent = 1; obstacles: offset, velocity, half extents, 0, 0, 0
        na = np.concatenate(
            [agents[..., 0:2] / r, agents[..., 2:4] / v, agents[..., 4:6] / e, agents[..., 6:7] / r, agents[..., 7:8], np.ones((*lead, a, 1))], -1
        )
        no = np.concatenate([obstacles[..., 0:2] / r, obstacles[..., 2:4] / v, obstacles[..., 4:6] / r, np.zeros((*lead, o, 3))], -1)
        return own, np.concatenate([na, no], -2), np.concatenate([agent_mask, obstacle_mask], -1)

    def in_tiles(self, width: float | None) -> "PolicyFile":
        """Reads each obstacle's own position within its tile of a scaled world
        (``online.scale``: tiles ``width`` metres wide side by side along x): x modulo
        ``width``. A policy trained on one arena sees its own x in that arena's range only;
        every other input (neighbours, goals) is relative already. ``None`` undoes it. Returns
        the policy."""
        if width is not None and not (math.isfinite(width) and width > 0):
            raise ValueError(f"tile width {width}: must be a positive number of metres")
        self.tile_width = None if width is None else float(width)
        return self

    def first_layer(self, obs: ArrayLike) -> np.ndarray:
        """Layer 1 from each obstacle's own observation: [..., D] → h [..., hidden] (``GNN.local``)."""
        own, neighbours, mask = self._features(np.asarray(obs, dtype=np.float64))
        e = self.embed(own)
        return np.tanh(self.update(np.concatenate([e, self.message(e, neighbours, mask)], -1)))

    def layer(self, index: int, h: ArrayLike, neighbour_h: ArrayLike, offsets: ArrayLike, mask: ArrayLike) -> np.ndarray:
        """Layer ``index`` in 1..K−1 (layer 0 is :meth:`first_layer`) for obstacles with hidden
        states ``h`` [..., hidden] and N neighbour slots (the other obstacles): their states ``neighbour_h`` [..., N, hidden], ``offsets`` [..., N, 2] = p_j − p_i **in
        metres** (unscaled: divided by the communication radius here), ``mask`` [..., N] (1 for a
        neighbour within the radius, 0 for padding) → new h [..., hidden]. One communication round."""
        if not 1 <= index < self.layers:
            raise ValueError(f"layer index {index} out of range: this policy has layers 1..{self.layers - 1} after the first")
        h, hj = np.asarray(h, dtype=np.float64), np.asarray(neighbour_h, dtype=np.float64)
        x = np.concatenate([hj, np.asarray(offsets, dtype=np.float64) / self.radius], -1)
        m = self.messages[index - 1](h, x, np.asarray(mask, dtype=np.float64))
        return np.tanh(self.updates[index - 1](np.concatenate([h, m], -1)))

    def head(self, h: ArrayLike) -> np.ndarray:
        """Hidden states [..., hidden] → deterministic actions [..., 2] = high · tanh(loc)."""
        return self.high * np.tanh(self.head_linear(np.asarray(h, dtype=np.float64))[..., :2])

    def graph(self, positions: ArrayLike, neighbours: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The obstacle graph of one world: positions [..., M, 2] → (offsets [..., M, M, 2] =
        p_j − p_i in metres, mask [..., M, M], row i the obstacles i hears).

        Without ``neighbours`` the graph is the one ``GNN.forward`` builds, the daemon's rule for
        an observation's obstacle slots: the others whose centre lies within the radius, the
        nearest ``max_obstacles`` of them (ties by index), no self loops. With ``neighbours``, the
        ids of each obstacle's slots [..., M, O] as its observation message lists them (``u32``
        max in empty slots), exactly those: the graph the workers use."""
        p = np.asarray(positions, dtype=np.float64)
        offsets = p[..., None, :, :] - p[..., :, None, :]
        m: int = p.shape[-2]
        if neighbours is not None:
            ids = np.asarray(neighbours, dtype=np.int64)
            mask = (ids[..., :, :, None] == np.arange(m)).any(-2) & ~np.eye(m, dtype=bool)
            return offsets, mask.astype(np.float64)
        return offsets, within_graph(offsets / self.radius, self.max_obstacles).astype(np.float64)

    def act(self, observations: ArrayLike, neighbours: ArrayLike | None = None) -> np.ndarray:
        """One world's observation rows [M, D] (or [..., M, D]) → actions [M, 2] (float64): the
        K-layer forward, layers 2..K over :meth:`graph` (from the positions in the observations,
        or from the observation messages' ``neighbours`` ids if given)."""
        obs = np.asarray(observations, dtype=np.float64)
        if obs.ndim < 2:
            raise ValueError(f"act takes one world's rows [M, D], got shape {obs.shape}; use act_local for one obstacle")
        h = self.first_layer(obs)
        if self.layers > 1:
            offsets, mask = self.graph(obs[..., 0:2], neighbours)
            for index in range(1, self.layers):
                h = self.layer(index, h, np.broadcast_to(h[..., None, :, :], offsets.shape[:-1] + h.shape[-1:]), offsets, mask)
        return self.head(h)

    def act_local(self, observation: ArrayLike) -> np.ndarray:
        """One obstacle's action [2] from its own observation [D] alone (K = 1 only)."""
        if self.layers != 1:
            raise ValueError(f"act_local needs a 1-layer policy: with {self.layers} layers an obstacle also needs its neighbours' layer outputs (use layer())")
        obs = np.asarray(observation, dtype=np.float64)
        if obs.ndim != 1:
            raise ValueError(f"act_local takes one observation of shape [D], got {obs.shape}")
        return self.head(self.first_layer(obs))

    def deployed_actions(self, observations: ArrayLike) -> np.ndarray:
        """Actions [..., M, 2] (float32, as sent on the wire) for the rows [..., M, D] of one or
        more worlds, computed as the workers compute them: K = 1, each row alone
        (:meth:`act_local`, bit for bit a worker's action); K > 1, each world's K-layer forward
        (:meth:`act`, a worker's within 1e-5). What centralized references use."""
        obs = np.asarray(observations)
        if obs.ndim < 2:
            raise ValueError(f"deployed_actions takes rows [..., M, D], got shape {obs.shape}")
        if self.layers == 1:
            flat = obs.reshape(-1, obs.shape[-1])
            return np.stack([np.asarray(self.act_local(row), np.float32).reshape(2) for row in flat]).reshape(*obs.shape[:-1], 2)
        worlds = obs.reshape(-1, *obs.shape[-2:])
        return np.stack([np.asarray(self.act(w), np.float32) for w in worlds]).reshape(*obs.shape[:-1], 2)

    def __repr__(self) -> str:
        return f"PolicyFile({self.source!r}, layers={self.layers}, hidden={self.hidden}, action_repeat={self.action_repeat}, high={self.high})"
