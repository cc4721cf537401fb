"""Policy files: float32 weights and UTF-8 JSON metadata in one ``.npz`` (``__meta__``), read
and written the same way for the online GNN (:mod:`envopt.policy`) and the offline designer
(:mod:`envopt.designer`)."""

import json
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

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
