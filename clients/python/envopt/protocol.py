"""The wire format, in Python (mirrors the Rust crate ``envopt-protocol``).

A frame is an 8-byte prefix (``b"EO"``, u16 version, u32 header length, little-endian), a JSON
header ``{"v", "world", "episode", "step", "body": {"kind", ...}, "arrays": [...]}``, then the
arrays' little-endian bytes, each at a multiple of 8. Arrays decode with ``numpy.frombuffer``:
no per-element Python loops.
"""

import json
import struct
from dataclasses import dataclass, field

import numpy as np

PROTOCOL_VERSION = 1
MAGIC = b"EO"
PREFIX = struct.Struct("<2sHI")
MAX_FRAME_BYTES = 64 << 20
MAX_HEADER_BYTES = 1 << 20
MAX_ARRAYS = 64
_ALIGN = 8
_DTYPES = {"f32": np.dtype("<f4"), "u8": np.dtype("u1"), "u32": np.dtype("<u4")}


class DecodeError(ValueError):
    """Bytes that are not a frame of this protocol."""


class VersionMismatch(DecodeError):
    def __init__(self, peer, ours):
        super().__init__(f"protocol version mismatch: peer speaks {peer}, this side speaks {ours}")
        self.peer = peer
        self.ours = ours


@dataclass
class Frame:
    world: str
    episode: int
    step: int
    body: dict
    arrays: dict = field(default_factory=dict)  # name -> numpy array (shaped)
    v: int = PROTOCOL_VERSION

    @property
    def kind(self):
        return self.body.get("kind")


def _wire_dtype(name, a):
    for kind, dt in _DTYPES.items():
        if a.dtype in (dt, dt.newbyteorder(">")):
            return kind
    raise TypeError(f"array {name!r}: dtype {a.dtype} is not f32, u8 or u32")


def _align(n):
    return -(-n // _ALIGN) * _ALIGN


def encode(frame):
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
        json.dumps(frame.body, separators=(",", ":")),
    )
    guess = len(head) + 2
    while True:
        offset = _align(PREFIX.size + guess)
        metas = []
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
        out[m["offset"] : m["offset"] + m["nbytes"]] = a.astype(_DTYPES[m["dtype"]], copy=False).tobytes()
    return bytes(out)


def decode(buf):
    """The frame in ``buf``; raises :class:`DecodeError` (or :class:`VersionMismatch`)."""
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
    try:
        header = json.loads(bytes(buf[PREFIX.size : end]))
        world, episode, step, body = header["world"], header["episode"], header["step"], header["body"]
        metas = header.get("arrays", [])
        if not isinstance(body, dict) or not isinstance(metas, list):
            raise TypeError("body must be an object and arrays a list")
    except (ValueError, KeyError, TypeError) as e:
        raise DecodeError(f"header is not valid JSON for this protocol: {e}") from None
    if len(metas) > MAX_ARRAYS:
        raise DecodeError(f"{len(metas)} arrays, more than the {MAX_ARRAYS} allowed")
    arrays = {}
    cursor = end
    for m in metas:
        try:
            name, dtype, shape, offset, nbytes = m["name"], _DTYPES[m["dtype"]], tuple(int(d) for d in m["shape"]), int(m["offset"]), int(m["nbytes"])
        except (KeyError, TypeError, ValueError) as e:
            raise DecodeError(f"bad array entry {m!r}: {e}") from None
        count = int(np.prod(shape, dtype=np.int64)) if shape else 1
        if any(d < 0 for d in shape) or count * dtype.itemsize != nbytes:
            raise DecodeError(f"array {name!r}: shape {shape} does not match {nbytes} bytes")
        if offset < cursor or offset % _ALIGN or offset + nbytes > n or name in arrays:
            raise DecodeError(f"array {name!r}: bad offset {offset}")
        arrays[name] = np.frombuffer(buf, dtype=dtype, count=count, offset=offset).reshape(shape)
        cursor = offset + nbytes
    return Frame(world=world, episode=episode, step=step, body=body, arrays=arrays, v=version)


# Key expressions (see protocol/README.md).
def namespace_ctl(ns):
    return f"envopt/{ns}/ctl"


def world_ctl(ns, world):
    return f"envopt/{ns}/{world}/ctl"


def observation_key(ns, world, obstacle):
    return f"envopt/{ns}/{world}/obs/{obstacle}"


def action_key(ns, world, obstacle):
    return f"envopt/{ns}/{world}/act/{obstacle}"


def state_key(ns, world):
    return f"envopt/{ns}/{world}/state"


def daemon_token(ns):
    return f"envopt/{ns}/daemon"
