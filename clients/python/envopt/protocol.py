"""The wire format, in Python (mirrors the Rust crate ``envopt-protocol``).

A frame is an 8-byte prefix (``b"EO"``, u16 version, u32 header length, little-endian), a JSON
header ``{"v", "world", "episode", "step", "body": {"kind", ...}, "arrays": [...]}``, then the
arrays' little-endian bytes, each at a multiple of 8. Arrays decode with ``numpy.frombuffer``:
no per-element Python loops.
"""

import json
import math
import os
import re
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, TypedDict, TypeGuard, overload

import numpy as np

# Key expressions and ids, as protocol/src/keys.rs has them.
from .keys import MAX_ID_LEN as MAX_ID_LEN  # re-exported, as `name as name`: callers use protocol's names
from .keys import NO_NEIGHBOUR as NO_NEIGHBOUR
from .keys import RESERVED_WORLD_IDS as RESERVED_WORLD_IDS
from .keys import action_key as action_key
from .keys import check_id as check_id
from .keys import claim_token as claim_token
from .keys import daemon_token as daemon_token
from .keys import episode_key as episode_key
from .keys import id_error as id_error
from .keys import id_rule as id_rule
from .keys import inbox_key as inbox_key
from .keys import message_key as message_key
from .keys import namespace_ctl as namespace_ctl
from .keys import observation_key as observation_key
from .keys import owner_ctl as owner_ctl
from .keys import owner_token as owner_token
from .keys import state_key as state_key
from .keys import valid_id as valid_id
from .keys import worker_token as worker_token
from .keys import world_ctl as world_ctl

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    # Episodes, steps: a sequence of ints or an integer array.
    IntSequence = Sequence[int] | NDArray[np.integer[Any]]

# A JSON object as ``json.loads`` gives it: a frame's body, a world's spec, an episode summary.
JSONObject = dict[str, Any]


def is_json_object(value: object) -> TypeGuard[JSONObject]:
    """``isinstance(value, dict)``, telling the type checker that it is a :data:`JSONObject`."""
    return isinstance(value, dict)


PROTOCOL_VERSION = 2
MAGIC = b"EO"
PREFIX = struct.Struct("<2sHI")
MAX_FRAME_BYTES = 64 << 20
MAX_HEADER_BYTES = 1 << 20
MAX_ARRAYS = 64
_ALIGN = 8
_DTYPES = {"f32": np.dtype("<f4"), "u8": np.dtype("u1"), "u32": np.dtype("<u4"), "u64": np.dtype("<u8")}


class DecodeError(ValueError):
    """Bytes that are not a frame of this protocol."""


class VersionMismatch(DecodeError):
    def __init__(self, peer: int, ours: int) -> None:
        super().__init__(f"protocol version mismatch: peer speaks {peer}, this side speaks {ours}")
        self.peer = peer
        self.ours = ours


class BodyText(str):
    """A body already serialised as compact JSON, sent as it is. A batched step's world list
    built as text takes ~15 µs for 64 worlds, where ``json.dumps`` of the same dicts takes
    ~75 µs and building them ~50 µs more (:func:`step_request`)."""

    kind: str

    def __new__(cls, text: str, kind: str) -> "BodyText":
        o = super().__new__(cls, text)
        o.kind = kind
        return o

    def get(self, key: str, default: object = None) -> object:
        return self.kind if key == "kind" else default


_QUOTED: dict[str, str] = {}


def step_request(worlds: Sequence[str], episodes: "IntSequence", steps: "IntSequence", actions: "ArrayLike") -> "Frame":
    """The step request of ``worlds`` (ids) at ``episodes`` and ``steps`` (sequences or integer
    arrays of the same length), with ``actions`` [Σ rows, width] (at the world's key when one
    world is named, else the namespace's)."""
    if not (len(worlds) == len(episodes) == len(steps)):
        raise ValueError(f"{len(worlds)} worlds, {len(episodes)} episodes and {len(steps)} steps")
    episodes, steps = (np.asarray(v, dtype=np.int64).tolist() for v in (episodes, steps))  # %d is slower on numpy ints
    quoted = [_QUOTED.get(w) or _QUOTED.setdefault(w, json.dumps(w)) for w in worlds]
    if len(_QUOTED) > 65536:
        _QUOTED.clear()
    refs = ",".join(['{"world":%s,"episode":%d,"step":%d}' % r for r in zip(quoted, episodes, steps, strict=True)])  # noqa: UP031
    world, episode, step = (worlds[0], int(episodes[0]), int(steps[0])) if len(worlds) == 1 else ("", 0, 0)
    body = BodyText('{"kind":"step","worlds":[%s]}' % refs, "step")  # noqa: UP031
    # pyright: ignore below: the text stands in for the body dict (encode sends it as it is, Frame.kind asks it .get("kind")).
    return Frame(world, episode, step, body, {"actions": np.asarray(actions, dtype=np.float32)})  # pyright: ignore[reportArgumentType]


@dataclass
class Frame:
    world: str
    episode: int
    step: int
    body: JSONObject
    arrays: "dict[str, NDArray[Any]]" = field(default_factory=dict)  # name -> numpy array (shaped)
    v: int = PROTOCOL_VERSION

    @property
    def kind(self) -> str | None:
        return self.body.get("kind")


_KINDS = {(dt.kind, dt.itemsize): kind for kind, dt in _DTYPES.items()}


def _wire_dtype(name: str, a: "NDArray[Any]") -> str:
    kind = _KINDS.get((a.dtype.kind, a.dtype.itemsize))
    if kind is None:
        raise TypeError(f"array {name!r}: dtype {a.dtype} is not f32, u8, u32 or u64")
    return kind


def _align(n: int) -> int:
    return -(-n // _ALIGN) * _ALIGN


def encode(frame: Frame) -> bytes:
    """Bytes of a frame. Array offsets depend on the header's length, which depends on the
    offsets' digits: the (small) array list is iterated to a fixed point, the body is
    serialised once."""
    arrays = [(name, np.ascontiguousarray(a)) for name, a in frame.arrays.items()]
    kinds = [_wire_dtype(name, a) for name, a in arrays]
    # The same bytes as json.dumps of the whole header (keys in this order, no spaces).
    head = '{"v":%d,"world":%s,"episode":%d,"step":%d,"body":%s,"arrays":' % (  # noqa: UP031 (the template shows the header's JSON as it is sent)
        frame.v,
        json.dumps(frame.world),
        frame.episode,
        frame.step,
        frame.body if isinstance(frame.body, BodyText) else json.dumps(frame.body, separators=(",", ":")),
    )
    guess = len(head) + 2
    while True:
        offset = _align(PREFIX.size + guess)
        metas: list[JSONObject] = []
        for (name, a), kind in zip(arrays, kinds, strict=True):
            metas.append({"name": name, "dtype": kind, "shape": list(a.shape), "offset": offset, "nbytes": a.nbytes})
            offset = _align(offset + a.nbytes)
        text = (head + json.dumps(metas, separators=(",", ":")) + "}").encode()
        if len(text) == guess:
            break
        guess = len(text)
    end = metas[-1]["offset"] + metas[-1]["nbytes"] if metas else PREFIX.size + len(text)
    out = bytearray(end)
    out[: PREFIX.size] = PREFIX.pack(MAGIC, frame.v, len(text))
    out[PREFIX.size : PREFIX.size + len(text)] = text
    for (_, a), m in zip(arrays, metas, strict=True):
        out[m["offset"] : m["offset"] + m["nbytes"]] = np.ascontiguousarray(a, dtype=_DTYPES[m["dtype"]]).data.cast("B")
    return bytes(out)


class FrameEncoder:
    """The bytes of one kind of frame of one world, as :func:`encode` gives them, without building
    the frame (a host sends one per obstacle and step, or per obstacle and round): the header is
    a template of which only the numbers change, and the arrays' shapes are fixed.

    ``body`` is the body's JSON with ``%d`` where its numbers go, as ``json.dumps(body,
    separators=(",", ":"))`` writes it; ``arrays`` the (name, wire dtype, shape) of each array,
    in order. :meth:`frame` takes the numbers (episode, step, then the body's) and each array's
    values (converted to the dtype and checked for size)."""

    def __init__(self, world: str, body: str, arrays: "Sequence[tuple[str, str, tuple[int, ...]]]") -> None:
        self._head = '{"v":%d,"world":%s,"episode":%%d,"step":%%d,"body":' % (PROTOCOL_VERSION, json.dumps(world)) + body + ',"arrays":'  # noqa: UP031 (the header's JSON as it is sent)
        self._arrays = [(name, kind, tuple(int(n) for n in shape), _DTYPES[kind]) for name, kind, shape in arrays]
        self._sizes = [int(np.prod(shape, dtype=np.int64)) * dt.itemsize for _, _, shape, dt in self._arrays]
        # Between one array's bytes and the next's: the padding to the next aligned offset.
        self._pads = [b"\0" * (_align(n) - n) for n in self._sizes[:-1]] + [b""]
        # By the header start's length: the prefix and the bytes after it (_after).
        self._rest: dict[int, tuple[bytes, bytes]] = {}

    def frame(self, numbers: tuple[int, ...], values: "Sequence[NDArray[Any]]") -> bytes:
        head = (self._head % numbers).encode()
        rest = self._rest.get(len(head))
        if rest is None:
            rest = self._rest[len(head)] = self._after(len(head))
        prefix, tail = rest
        parts = [prefix, head, tail]
        for (_, _, shape, dt), size, pad, v in zip(self._arrays, self._sizes, self._pads, values, strict=True):
            data = np.asarray(v, dtype=dt).tobytes()
            if len(data) != size:
                raise ValueError(f"array of {np.shape(v)}: the frame's is {shape}")
            parts += (data, pad)
        return b"".join(parts)

    def _after(self, n: int) -> tuple[bytes, bytes]:
        """The prefix, and what follows a header start of ``n`` bytes up to the first array's
        bytes (the array list and the padding), as encode's fixed point gives them: the offsets'
        digits change the header's length. The same for every header start of that length."""
        guess = n + 2
        while True:
            offset = first = _align(PREFIX.size + guess)
            metas: list[JSONObject] = []
            for (name, kind, shape, _), size in zip(self._arrays, self._sizes, strict=True):
                metas.append({"name": name, "dtype": kind, "shape": list(shape), "offset": offset, "nbytes": size})
                offset = _align(offset + size)
            tail = (json.dumps(metas, separators=(",", ":")) + "}").encode()
            if n + len(tail) == guess:
                break
            guess = n + len(tail)
        return PREFIX.pack(MAGIC, PROTOCOL_VERSION, guess), tail + b"\0" * (first - PREFIX.size - guess)


class ActionEncoder(FrameEncoder):
    """Obstacle actions of one world: ``Frame(world, episode, step, {"kind": "action",
    "obstacle": j}, {"action": a})`` with ``a`` f32 [2]."""

    def __init__(self, world: str) -> None:
        super().__init__(world, '{"kind":"action","obstacle":%d}', [("action", "f32", (2,))])

    def __call__(self, episode: int, step: int, obstacle: int, action: "NDArray[Any]") -> bytes:
        return self.frame((episode, step, obstacle), (action,))


class MessageEncoder(FrameEncoder):
    """Round messages (K > 1) of one world: ``Frame(world, episode, step, {"kind": "message",
    "obstacle": j, "layer": l}, {"hidden": h, "position": p})``, ``h`` f32 [hidden], ``p`` f32 [2]."""

    def __init__(self, world: str, hidden: int) -> None:
        super().__init__(world, '{"kind":"message","obstacle":%d,"layer":%d}', [("hidden", "f32", (hidden,)), ("position", "f32", (2,))])

    def __call__(self, episode: int, step: int, obstacle: int, layer: int, hidden: "NDArray[Any]", position: "NDArray[Any]") -> bytes:
        return self.frame((episode, step, obstacle, layer), (hidden, position))


# A header's array list, checked: (name, dtype, count, shape, offset) per array, the first
# offset, where the last array ends, and the shapes by name.
_Layout = tuple[tuple[tuple[str, np.dtype[Any], int, tuple[int, ...], int], ...], int, int, Mapping[str, tuple[int, ...]]]
# The checked array lists of recent headers, by their JSON text (``,"arrays":[…]}``, the header's
# end). Frames of one kind differ from step to step in their episode, step and body, but rarely
# in their arrays: a worker's observations of 98 floats and a few neighbour ids decode in ~9 µs
# instead of ~24 with the list read from here (json.loads of the rest of the header, a
# frombuffer per array).
_LAYOUTS: dict[bytes, _Layout] = {}
_LAYOUTS_MAX = 4096
_ARRAYS_KEY = b',"arrays":['
# The rest of such a header as encoders write it: world an id (no escapes), episode and step
# plain non-negative integers, then the body (~1 µs against json.loads' ~4).
_HEAD = re.compile(rb'\{"v":\d{1,5},"world":"([A-Za-z0-9_.\-]{0,64})","episode":(0|[1-9]\d{0,17}),"step":(0|[1-9]\d{0,17}),"body":(\{.*\})\}', re.DOTALL)
# Bodies of scalar values only, by their JSON text, parsed (each decode returns a copy).
_BODIES: dict[bytes, JSONObject] = {}
_BODIES_MAX = 65536


def decode(buf: "bytes | bytearray | memoryview") -> Frame:
    """The frame in ``buf``; raises :class:`DecodeError` (or :class:`VersionMismatch`).

    A header whose array list was decoded before (the same JSON text, at the header's end, as
    encoders write it) has only the text before it parsed: the same frame as a full parse,
    since that text followed by ``}`` is a JSON object only where the list can follow it. Any
    doubt on that path (a field missing, an offset outside this frame) takes the full parse,
    so that errors stay those of the full parse."""
    return _decode(buf, True)[0]


def decode_head(buf: "bytes | bytearray | memoryview") -> "tuple[Frame, Mapping[str, tuple[int, ...]]]":
    """The frame in ``buf`` as :func:`decode` checks it, and its arrays' shapes by name; on the
    short path without building the arrays (``Frame.arrays`` is then empty: a worker host
    answering an obstacle that holds its decision needs the step, not the observation).
    Raises what :func:`decode` raises, for the same bytes."""
    return _decode(buf, False)


def _decode(buf: "bytes | bytearray | memoryview", views: bool) -> "tuple[Frame, Mapping[str, tuple[int, ...]]]":
    buf = memoryview(buf).cast("B")
    n = len(buf)
    if n < PREFIX.size:
        raise DecodeError(f"frame too short: {n} bytes")
    if n > MAX_FRAME_BYTES:
        raise DecodeError(f"frame of {n} bytes exceeds the limit")
    magic, version, hlen = PREFIX.unpack_from(buf)
    if magic != MAGIC:
        raise DecodeError(f"bad magic bytes {bytes(magic)!r}")
    if version != PROTOCOL_VERSION:
        raise VersionMismatch(version, PROTOCOL_VERSION)
    if hlen > n - PREFIX.size or hlen > MAX_HEADER_BYTES:
        raise DecodeError(f"header length {hlen} exceeds the frame")
    end = PREFIX.size + hlen
    text = bytes(buf[PREFIX.size : end])
    cut = text.rfind(_ARRAYS_KEY)
    layout = _LAYOUTS.get(text[cut:]) if cut > 0 else None
    if layout is not None:
        frame = _decode_known(buf, text[:cut] + b"}", layout, end, version, views)
        if frame is not None:
            return frame, layout[3]
    frame = _decode_full(buf, text, end, version)
    return frame, MappingProxyType({name: a.shape for name, a in frame.arrays.items()})


def _decode_known(buf: memoryview, head: bytes, layout: _Layout, end: int, version: int, views: bool = True) -> Frame | None:
    """The frame whose header is ``head`` (without its array list) and whose arrays are
    ``layout`` (not built without ``views``); None where the full parse must decide."""
    arrays_list, first, last, _ = layout
    if first < end or last > len(buf):
        return None
    m = _HEAD.fullmatch(head)
    if m is None:
        try:
            header: JSONObject = json.loads(head)
            world, episode, step, body = header["world"], header["episode"], header["step"], header["body"]
        except (ValueError, KeyError, TypeError):
            return None
        if not is_json_object(body):
            return None
    else:
        world, episode, step = m[1].decode(), int(m[2]), int(m[3])
        body = _body(m[4])
        if body is None:
            return None
    arrays: dict[str, NDArray[Any]] = {}
    for name, dtype, count, shape, offset in arrays_list if views else ():
        a = np.frombuffer(buf, dtype, count, offset)  # (positional: ~1 µs less than by keyword)
        arrays[name] = a if len(shape) == 1 else a.reshape(shape)
    return Frame(world=world, episode=episode, step=step, body=body, arrays=arrays, v=version)


def _body(text: bytes) -> JSONObject | None:
    """The object ``text`` holds (a fresh dict), or None where it is not one JSON object."""
    known = _BODIES.get(text)
    if known is not None:
        return dict(known)
    try:
        body = json.loads(text)
    except ValueError:
        return None
    if not is_json_object(body):
        return None
    if all(v is None or isinstance(v, (str, int, float)) for v in body.values()):
        if len(_BODIES) >= _BODIES_MAX:
            _BODIES.clear()
        _BODIES[text] = dict(body)
    return body


def _decode_full(buf: memoryview, text: bytes, end: int, version: int) -> Frame:
    n = len(buf)
    try:
        header: JSONObject = json.loads(text)
        world, episode, step = header["world"], header["episode"], header["step"]
        body: JSONObject = header["body"]
        metas: list[JSONObject] = header.get("arrays", [])
        # The header is untrusted JSON: the annotations say what it must hold, this check makes it so.
        if not isinstance(body, dict) or not isinstance(metas, list):  # pyright: ignore[reportUnnecessaryIsInstance]
            raise TypeError("body must be an object and arrays a list")
    except (ValueError, KeyError, TypeError) as e:
        raise DecodeError(f"header is not valid JSON for this protocol: {e}") from None
    if len(metas) > MAX_ARRAYS:
        raise DecodeError(f"{len(metas)} arrays, more than the {MAX_ARRAYS} allowed")
    arrays: dict[str, NDArray[Any]] = {}
    checked: list[tuple[str, np.dtype[Any], int, tuple[int, ...], int]] = []
    cursor = end
    for m in metas:
        try:
            name, dtype, shape, offset, nbytes = m["name"], _DTYPES[m["dtype"]], tuple(int(d) for d in m["shape"]), int(m["offset"]), int(m["nbytes"])
        except (KeyError, TypeError, ValueError) as e:
            raise DecodeError(f"bad array entry {m!r}: {e}") from None
        count = math.prod(shape)
        if any(d < 0 for d in shape) or count * dtype.itemsize != nbytes:
            raise DecodeError(f"array {name!r}: shape {shape} does not match {nbytes} bytes")
        if offset < cursor or offset % _ALIGN or offset + nbytes > n or name in arrays:
            raise DecodeError(f"array {name!r}: bad offset {offset}")
        arrays[name] = np.frombuffer(buf, dtype=dtype, count=count, offset=offset).reshape(shape)
        checked.append((name, dtype, count, shape, offset))
        cursor = offset + nbytes
    _remember(text, metas, checked, cursor)
    return Frame(world=world, episode=episode, step=step, body=body, arrays=arrays, v=version)


def _remember(text: bytes, metas: list[JSONObject], checked: list[tuple[str, np.dtype[Any], int, tuple[int, ...], int]], last: int) -> None:
    """Keeps a checked array list for :func:`decode`'s short path, when the header ends with it
    written as encoders write it (and so where ``rfind`` of its key finds it)."""
    if not checked:
        return
    try:
        tail = b',"arrays":' + json.dumps(metas, separators=(",", ":")).encode() + b"}"
    except (TypeError, ValueError):
        return
    if not text.endswith(tail) or text.rfind(_ARRAYS_KEY) != len(text) - len(tail):
        return
    if len(_LAYOUTS) >= _LAYOUTS_MAX:
        _LAYOUTS.clear()
    _LAYOUTS[tail] = (tuple(checked), checked[0][4], last, MappingProxyType({c[0]: c[3] for c in checked}))


# What a recording file (``envopt serve --record``) starts with; then frames, each after its
# length (u32, little-endian). A file without it is one frame (recordings before streaming).
RECORDING_MAGIC = b"EOREC\x02\r\n"


def read_recording(path: "str | os.PathLike[str]") -> list[Frame]:
    """The frames of a recording, in order: each a chunk of steps (``actions`` f32 [steps, rows,
    width], ``state_hash`` u64 [steps]; the header's step is the chunk's first)."""
    with open(path, "rb") as fh:
        data = fh.read()
    if not data.startswith(RECORDING_MAGIC):
        return [decode(data)]
    frames: list[Frame] = []
    at = len(RECORDING_MAGIC)
    while at < len(data):
        if at + 4 > len(data):
            raise DecodeError(f"{path}: a chunk's length is cut short")
        n: int = struct.unpack_from("<I", data, at)[0]
        if at + 4 + n > len(data):
            raise DecodeError(f"{path}: a chunk is cut short ({len(data) - at - 4} of {n} bytes)")
        frames.append(decode(data[at + 4 : at + 4 + n]))
        at += 4 + n
    return frames


def write_recording(path: "str | os.PathLike[str]", frames: Sequence[Frame]) -> None:
    """Writes ``frames`` as a recording file (tools, tests)."""
    with open(path, "wb") as fh:
        fh.write(RECORDING_MAGIC)
        for f in frames:
            b = encode(f)
            fh.write(struct.pack("<I", len(b)))
            fh.write(b)


class StepInfo(TypedDict):
    """A world's step outcome's ``info`` (see :class:`StepReply`)."""

    blocked: list[int]
    agent_agent_overlaps: int
    agent_obstacle_overlaps: int
    arrived: list[int]
    episode: JSONObject | None
    state_hash: str


class StepOutcome(TypedDict):
    """A world's step outcome, as protocol 1 sent it (see :class:`StepReply`)."""

    episode: int
    step: int
    terminated: bool
    truncated: bool
    info: StepInfo


class StepReply(Sequence[StepOutcome]):
    """The outcomes of a (batched) step reply, one per world in the order of the request.

    The reply carries them as arrays (``protocol/README.md``), exposed here without a copy:
    ``episode``, ``step``, ``state_hash`` [W] u64; ``terminated``, ``truncated`` [W] bool;
    ``overlaps`` [W, 2] u32 (agent–agent, agent–obstacle); ``counts`` [W, 3] u32 (observation
    rows, obstacles, agents); ``blocked`` [Σ obstacles] and ``arrived`` [Σ agents] bool;
    ``finished``: {world index: episode summary} for the episodes that ended.

    Indexing gives world ``k``'s outcome as a dict with the names of protocol 1's
    ``{"episode", "step", "terminated", "truncated", "info": {"blocked", "arrived",
    "agent_agent_overlaps", "agent_obstacle_overlaps", "episode", "state_hash"}}`` (the hash as
    16 hex digits), built only when asked for.
    """

    def __init__(self, frame: Frame) -> None:
        if frame.kind != "step_reply":
            raise DecodeError(f"expected a step_reply, got {frame.kind!r}")
        a = frame.arrays
        try:
            self.counts = a["counts"].reshape(-1, 3)
            n = len(self.counts)
            self.episode, self.step, self.state_hash = a["episode"], a["step"], a["state_hash"]
            done = a["done"].reshape(n, 2).astype(bool)
            self.terminated, self.truncated = done[:, 0], done[:, 1]
            self.overlaps = a["overlaps"].reshape(n, 2)
            self.blocked, self.arrived = a["blocked"].astype(bool), a["arrived"].astype(bool)
            sizes = (self.episode.shape, self.step.shape, self.state_hash.shape)
            if any(s != (n,) for s in sizes) or len(self.blocked) != int(self.counts[:, 1].sum()) or len(self.arrived) != int(self.counts[:, 2].sum()):
                raise ValueError("array lengths disagree with the counts")
            self.finished: dict[int, JSONObject] = {int(e["index"]): e["summary"] for e in frame.body.get("finished", [])}
            if any(not 0 <= k < n for k in self.finished):
                raise ValueError("a finished episode names a world outside the reply")
        except (KeyError, ValueError, TypeError) as e:
            raise DecodeError(f"malformed step reply: {e}") from None
        self._starts: NDArray[np.int64] | None = None

    def __len__(self) -> int:
        return len(self.counts)

    @overload
    def __getitem__(self, k: int) -> StepOutcome: ...
    @overload
    def __getitem__(self, k: slice) -> list[StepOutcome]: ...
    def __getitem__(self, k: int | slice) -> StepOutcome | list[StepOutcome]:
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        n = len(self)
        if not -n <= k < n:
            raise IndexError(k)
        k %= n
        if self._starts is None:
            c = self.counts[:, 1:].astype(np.int64)
            self._starts = np.vstack([np.zeros((1, 2), np.int64), np.cumsum(c, axis=0)])
        (o0, a0), (o1, a1) = self._starts[k], self._starts[k + 1]
        return {
            "episode": int(self.episode[k]),
            "step": int(self.step[k]),
            "terminated": bool(self.terminated[k]),
            "truncated": bool(self.truncated[k]),
            "info": {
                "blocked": np.flatnonzero(self.blocked[o0:o1]).tolist(),
                "agent_agent_overlaps": int(self.overlaps[k, 0]),
                "agent_obstacle_overlaps": int(self.overlaps[k, 1]),
                "arrived": np.flatnonzero(self.arrived[a0:a1]).tolist(),
                "episode": self.finished.get(k),
                "state_hash": f"{int(self.state_hash[k]):016x}",
            },
        }
