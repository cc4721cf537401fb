"""Policy files: float32 weights and UTF-8 JSON metadata in one ``.npz`` (``__meta__``), read
and written the same way for the online GNN (:mod:`envopt.policy`) and the offline designer
(:mod:`envopt.designer`)."""

import json
import os
from collections.abc import Mapping
from typing import Any, ClassVar, Self

import numpy as np
from numpy.typing import ArrayLike

from .protocol import is_json_object

META = "__meta__"


def read_npz(path: "str | os.PathLike[str]", kind: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The float32 weights and the metadata of a policy ``.npz`` (``kind``: the format named in
    errors); FileNotFoundError, or ValueError naming ``path`` if it is not such a file."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except FileNotFoundError:
        raise FileNotFoundError(f"no policy file at {path}") from None
    except Exception as e:  # not a zip, a pickled array, a torn file
        raise ValueError(f"{path} is not a readable policy file ({kind} .npz): {type(e).__name__}: {e}") from None
    if META not in arrays:
        raise ValueError(f"{path} has no {META} entry: not a {kind} file")
    try:
        meta = json.loads(arrays.pop(META).tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: {META} is not UTF-8 JSON: {e}") from None
    if not is_json_object(meta):
        raise ValueError(f"{path}: {META} is not a JSON object")
    bad = sorted(k for k, a in arrays.items() if a.dtype != np.float32)
    if bad:
        raise ValueError(f"{path}: weights must be float32, these are not: {bad}")
    return arrays, meta


def write_npz(path: "str | os.PathLike[str]", weights: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> None:
    """Writes weights and metadata as a policy ``.npz`` at ``path`` (exactly that name), through a
    temporary file and a rename."""
    path = os.fspath(path)
    tmp = os.path.join(os.path.dirname(os.path.abspath(path)), f".{os.path.basename(path)}.{os.getpid()}.tmp")
    data = np.frombuffer(json.dumps(dict(meta)).encode("utf-8"), dtype=np.uint8)
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, **weights, **{META: data})  # pyright: ignore[reportArgumentType] -- no key is savez's allow_pickle: weight names and __meta__
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def check_format(meta: Mapping[str, Any], expected: str, source: str) -> None:
    """ValueError naming ``source`` unless the metadata's format is ``expected``."""
    if meta.get("format") != expected:
        raise ValueError(f"{source}: format {meta.get('format')!r}, expected {expected!r}")


def fit_weights(weights: Mapping[str, ArrayLike], shapes: Mapping[str, tuple[int, ...]], what: str, source: str) -> dict[str, np.ndarray]:
    """The weights as float32 arrays, exactly the names of ``shapes`` in their shapes; ValueError
    naming ``source`` and the missing, unexpected or misshapen ones (``what``: the network they
    should fit, for the error)."""
    arrays = {k: np.asarray(v) for k, v in weights.items()}
    missing, extra = sorted(set(shapes) - set(arrays)), sorted(set(arrays) - set(shapes))
    if missing or extra:
        raise ValueError(f"{source}: weights do not fit {what}: missing {missing}, unexpected {extra}")
    wrong = {k: (tuple(arrays[k].shape), s) for k, s in shapes.items() if tuple(arrays[k].shape) != s}
    if wrong:
        raise ValueError(f"{source}: wrong weight shapes (got, expected): {wrong}")
    return {k: arrays[k].astype(np.float32) for k in shapes}


class PolicyNpz:
    """What the policy file kinds share: :meth:`load` and :meth:`save` of their ``weights`` and
    ``meta``. A kind sets ``FORMAT`` and builds itself from ``(weights, meta, source)``."""

    FORMAT: ClassVar[str]
    weights: dict[str, np.ndarray]
    meta: dict[str, Any]

    def __init__(self, weights: Mapping[str, ArrayLike], meta: Mapping[str, Any], source: str = "<memory>") -> None:
        raise NotImplementedError  # every kind has its own

    @classmethod
    def exported(cls, weights: Mapping[str, ArrayLike], meta: Mapping[str, Any], source: "str | os.PathLike[str]") -> Self:
        """A file of this kind from exported ``weights`` and ``meta`` (a checkpoint's, which does
        not name the format): the kind's ``FORMAT`` goes first in the metadata."""
        return cls(weights, {"format": cls.FORMAT, **meta}, os.fspath(source))

    @classmethod
    def load(cls, path: "str | os.PathLike[str]") -> Self:
        """Reads a ``.npz`` written by :meth:`save`; ValueError naming ``path`` if it is not one."""
        arrays, meta = read_npz(path, cls.FORMAT)
        return cls(arrays, meta, os.fspath(path))

    def save(self, path: "str | os.PathLike[str]") -> None:
        """Writes the ``.npz`` at ``path`` (exactly that name) through a temporary file and a rename."""
        write_npz(path, self.weights, self.meta)
