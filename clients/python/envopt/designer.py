"""A trained offline CNN designer that runs without the training stack: numpy only.

``python -m envopt.export CHECKPOINT OUT.npz`` writes an offline checkpoint's designer as a
``.npz`` of format ``envopt-designer-1``: one float32 array per weight of the policy side
(``convs.{0,2,4,6}`` and ``policy``, named as in :class:`envopt.learn.models.CNNDesigner`'s
``state_dict``; the value head stays behind) and ``__meta__``, UTF-8 JSON with the grid's planes
and size, the training settings (``config``: the rounds, the guidance, the corridor plane, the
rewards) and the world spec it was trained on. :class:`DesignerFile` loads it and computes the
move logits with the same arithmetic as the torch designer, in float64; the designer acts by its
most likely move, as :mod:`envopt.learn.evaluate` acts. :func:`design_rollout` runs it on offline
worlds of the daemon through a :class:`~envopt.client.Client`.

:func:`envopt.policy.load_policy` reads either kind of file by its format.
"""

import os
from collections.abc import Mapping, Sequence
from typing import Any, Self

import numpy as np
from numpy.typing import ArrayLike

from .client import Client
from .npz import PolicyNpz, check_format, fit_weights
from .results import Episode, episode_row

FORMAT = "envopt-designer-1"
MOVES = 5  # stay, right, left, up, down (the daemon's GridMove order)


def weight_shapes(planes: int, size: int, features: int = 25, layers: int = 4) -> dict[str, tuple[int, ...]]:
    """The designer's policy-side ``state_dict`` names and shapes."""
    shapes: dict[str, tuple[int, ...]] = {}
    c, s = planes, size
    for k in range(layers):
        shapes[f"convs.{2 * k}.weight"], shapes[f"convs.{2 * k}.bias"] = (features, c, 2, 2), (features,)
        c, s = features, s - 1
    if s < 1:
        raise ValueError(f"{layers} 2×2 convolutions do not fit a {size}×{size} grid")
    return shapes | {"policy.weight": (MOVES, features * s * s), "policy.bias": (MOVES,)}


def _conv2x2(x: np.ndarray, w: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A 2×2 convolution, stride 1, no padding: x [N, C, H, W] → [N, F, H−1, W−1]."""
    # The four taps as one product: patches [N, C, H−1, W−1, 2, 2] (the last two: dy, dx) · w [F, C, 2, 2].
    patches = np.stack([np.stack([x[:, :, dy : dy + x.shape[2] - 1, dx : dx + x.shape[3] - 1] for dx in (0, 1)], -1) for dy in (0, 1)], -2)
    out = np.einsum("ncyxij,fcij->nfyx", patches, w, optimize=True)
    return out + b[None, :, None, None]


class DesignerFile(PolicyNpz):
    """The offline CNN designer's policy in numpy (see the module); :meth:`load` and :meth:`save`
    as every policy file kind (:class:`envopt.npz.PolicyNpz`)."""

    FORMAT = FORMAT

    def __init__(self, weights: Mapping[str, ArrayLike], meta: Mapping[str, Any], source: str = "<memory>") -> None:
        self.meta, self.source = dict(meta), str(source)
        check_format(self.meta, FORMAT, source)
        try:
            self.planes, self.size = int(self.meta["planes"]), int(self.meta["size"])
            self.features, self.layers = int(self.meta.get("features", 25)), int(self.meta.get("layers", 4))
            config = self.meta["config"]
            if not isinstance(config, dict):
                raise TypeError(f"config is {type(config).__name__}, not an object")
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{source}: metadata incomplete or malformed ({type(e).__name__}: {e})") from None
        if min(self.planes, self.size, self.features, self.layers) < 1:
            raise ValueError(f"{source}: planes, size, features and layers must be positive")
        shapes = weight_shapes(self.planes, self.size, self.features, self.layers)
        self.weights = fit_weights(weights, shapes, f"a designer of {self.planes} planes on {self.size}×{self.size}", source)
        self._w = {k: v.astype(np.float64) for k, v in self.weights.items()}

    @classmethod
    def from_checkpoint(cls, path: "str | os.PathLike[str]") -> Self:
        """The designer of an offline training checkpoint (needs torch)."""
        from .learn.checkpoint import designer_export

        weights, meta = designer_export(path)
        return cls.exported(weights, meta, path)

    @property
    def config(self) -> dict[str, Any]:
        """The training settings it was trained with (``envopt.learn.config.TrainConfig`` fields)."""
        return dict(self.meta["config"])

    @property
    def width(self) -> int:
        """The observation's width: planes × size × size."""
        return self.planes * self.size * self.size

    def logits(self, observations: ArrayLike) -> np.ndarray:
        """Grid observations [..., planes·size·size] (or [..., planes, size, size]) → the move
        logits [..., 5] (float64)."""
        x = np.asarray(observations, dtype=np.float64)
        lead = x.shape[:-3] if x.shape[-3:] == (self.planes, self.size, self.size) else x.shape[:-1]
        if x.shape[len(lead) :] not in ((self.width,), (self.planes, self.size, self.size)):
            raise ValueError(
                f"{self.source}: observations of shape {x.shape}; the designer needs [..., {self.width}] or [..., {self.planes}, {self.size}, {self.size}]"
            )
        h = x.reshape(-1, self.planes, self.size, self.size)
        for k in range(self.layers):
            h = np.maximum(_conv2x2(h, self._w[f"convs.{2 * k}.weight"], self._w[f"convs.{2 * k}.bias"]), 0.0)
        out = h.reshape(h.shape[0], -1) @ self._w["policy.weight"].T + self._w["policy.bias"]
        return out.reshape(*lead, MOVES)

    def act(self, observations: ArrayLike) -> np.ndarray:
        """The most likely move [...] (int64; the first of equal logits, as torch's argmax)."""
        return np.argmax(self.logits(observations), -1)

    def __repr__(self) -> str:
        return f"DesignerFile({self.source!r}, planes={self.planes}, size={self.size}, rounds={self.config.get('rounds')}, guidance={self.config.get('guidance')!r})"


def design_rollout(designer: DesignerFile, obstacles: int, seeds: Sequence[int], endpoint: str, config: str, namespace: str = "default") -> list[Episode]:
    """One offline episode per seed under ``designer`` (its most likely move on every turn), in
    seed order: ``config`` is the world's TOML after ``obstacles`` (the designer's ``[offline]``
    settings and ``[rewards]``)."""
    client = Client(endpoint, namespace)
    world = f"de-{os.urandom(5).hex()}"
    rows: list[Episode] = []
    created = False
    try:
        spec = client.create(world, "offline_grid", f"[offline]\nobstacles = {int(obstacles)}\n{config}")
        created = True
        width = int(spec["observation"]["width"])
        if width != designer.width:
            raise ValueError(f"{designer.source}: the world's grid observation has {width} values, the designer takes {designer.width}")
        for seed in seeds:
            obs, episode = client.reset(world, int(seed))
            step = 0
            while True:
                move = int(designer.act(obs.reshape(-1)[: designer.width]))
                obs, _, outcome = client.step(world, episode, step, np.array([[float(move)]], np.float32))
                step = outcome["step"]
                if outcome["terminated"] or outcome["truncated"]:
                    summary = outcome["info"]["episode"]
                    if summary is None:
                        raise RuntimeError(f"world {world}: the episode of seed {seed} ended without its summary")
                    rows.append(episode_row(summary))
                    break
    finally:
        try:
            if created:
                client.close_world(world)
        finally:
            client.close()
    return rows
