"""The Python codec against the golden frames the Rust crate writes (protocol/testdata)."""

import json
import pathlib
import re

import numpy as np
import pytest

from envopt import protocol as P

TESTDATA = pathlib.Path(__file__).resolve().parents[3] / "protocol" / "testdata"


def load(name):
    return (TESTDATA / name).read_bytes()


def test_step_request():
    f = P.decode(load("step.bin"))
    assert (f.world, f.episode, f.step, f.kind) == ("w0", 3, 17, "step")
    assert f.body["worlds"] == [{"world": "w0", "episode": 3, "step": 17}]
    a = f.arrays["actions"]
    assert a.dtype == np.float32 and a.shape == (2, 2)
    np.testing.assert_array_equal(a, np.array([[0.05, -0.05], [0.0, 0.1]], dtype=np.float32))


def test_step_reply():
    f = P.decode(load("step_reply.bin"))
    assert (f.world, f.episode, f.step) == ("", 0, 0)
    out = P.StepReply(f)
    assert len(out) == 2
    np.testing.assert_array_equal(out.step, [18, 500])
    np.testing.assert_array_equal(out.terminated, [False, False])
    np.testing.assert_array_equal(out.truncated, [False, True])
    assert out.state_hash.dtype == np.uint64 and int(out.state_hash[1]) == 2**64 - 1
    w = out[1]
    assert (w["episode"], w["step"], w["terminated"], w["truncated"]) == (1, 500, False, True)
    assert w["info"]["blocked"] == [1] and w["info"]["arrived"] == [2]
    assert (w["info"]["agent_agent_overlaps"], w["info"]["agent_obstacle_overlaps"]) == (0, 2)
    assert w["info"]["state_hash"] == "ffffffffffffffff" and out[0]["info"]["state_hash"] == "0123456789abcdef"
    assert w["info"]["episode"]["seed"] == 9 and out[0]["info"]["episode"] is None
    assert [o["step"] for o in out] == [18, 500]
    obs = f.arrays["observations"]
    assert obs.shape == (4, 3)
    np.testing.assert_array_equal(obs.ravel()[:6], np.array([0.0, 1.5, -2.25, 3.0, 1e-3, np.finfo(np.float32).max], dtype=np.float32))
    np.testing.assert_array_equal(f.arrays["rewards"], np.array([0.5, -1.0, 0.25, 2.0], dtype=np.float32))


def test_malformed_step_replies_are_decode_errors():
    f = P.decode(load("step_reply.bin"))
    f.arrays["arrived"] = f.arrays["arrived"][:-1]
    with pytest.raises(P.DecodeError, match="counts"):
        P.StepReply(f)
    g = P.decode(load("step_reply.bin"))
    g.body["finished"][0]["index"] = 7
    with pytest.raises(P.DecodeError, match="outside"):
        P.StepReply(g)
    with pytest.raises(P.DecodeError, match="step_reply"):
        P.StepReply(P.decode(load("hello.bin")))


def test_other_golden_messages():
    h = P.decode(load("hello.bin"))
    assert h.body == {"kind": "hello", "client": "golden", "capabilities": ["batch"]}
    s = P.decode(load("spec_reply.bin")).body["spec"]
    assert (s["scenario"], s["obstacles"], s["observation"]["width"], s["action"]["high"]) == ("online_continuous", 2, 3, pytest.approx(0.1))
    assert s["observation"]["low"] is None and s["grid"] is None
    g = P.decode(load("spec_reply_offline.bin")).body["spec"]["grid"]
    assert (g["width"], g["height"], g["planes"], g["turns"], g["turn_order"]) == (6, 8, 4, 6, [0, 1, 2])
    e = P.decode(load("error.bin"))
    assert e.world == "w9" and e.body["code"] == "world_not_found" and "w9" in e.body["message"]
    o = P.decode(load("observation.bin"))
    assert o.body == {"kind": "observation", "obstacle": 1}
    np.testing.assert_array_equal(o.arrays["observation"], [1.0, 2.0, 3.0])
    assert o.arrays["neighbours"].dtype == np.uint32 and o.arrays["neighbours"].tolist() == [4, 0, 2**32 - 1]
    assert o.arrays["listeners"].dtype == np.uint32 and o.arrays["listeners"].tolist() == [0, 4]
    msg = P.decode(load("message.bin"))
    assert (msg.body, msg.step) == ({"kind": "message", "obstacle": 2, "layer": 1}, 6)
    np.testing.assert_array_equal(msg.arrays["hidden"], [0.5, -0.25, 1.0, 0.0])
    np.testing.assert_array_equal(msg.arrays["position"], [3.5, 4.25])
    ep = P.decode(load("episode.bin")).body["summary"]
    assert (ep["seed"], ep["spl"], ep["pct_speed"], ep["steps"], ep["defaulted"]) == (7, 0.875, 0.75, 120, [0, 3])


@pytest.mark.parametrize("name", sorted(p.name for p in TESTDATA.glob("*.bin")))
def test_reencoding_reproduces_the_rust_bytes(name):
    raw = load(name)
    assert P.encode(P.decode(raw)) == raw


def test_refusals():
    raw = load("step.bin")
    with pytest.raises(P.DecodeError):
        P.decode(raw[:5])
    with pytest.raises(P.DecodeError):
        P.decode(b"XX" + raw[2:])
    with pytest.raises(P.DecodeError):
        P.decode(raw[:-4])
    bad = bytearray(raw)
    bad[2:4] = (9).to_bytes(2, "little")
    with pytest.raises(P.VersionMismatch) as e:
        P.decode(bytes(bad))
    assert "9" in str(e.value) and str(P.PROTOCOL_VERSION) in str(e.value)


def test_decoded_arrays_view_the_received_buffer():
    # Zero copy: every array is a view of the received bytes. (``.base`` is no proof: a reshaped
    # copy has a base too.)
    raw = load("step_reply.bin")
    received = np.frombuffer(raw, dtype=np.uint8)
    f = P.decode(raw)
    assert set(f.arrays) == {"observations", "rewards", "episode", "step", "done", "state_hash", "overlaps", "counts", "blocked", "arrived"}
    for name, a in f.arrays.items():
        assert np.shares_memory(a, received), f"{name} was copied out of the received buffer"


# The cases of protocol/src/keys.rs's own tests (`refuses_wildcards_and_reserved_characters`),
# copied as they are there: change them together, so that the Python and the Rust id checks
# cannot drift apart.
KEYS_RS_REFUSED = ["", "a*", "a/b", "$x", "q?", "h#", "a b", "**", "ü"]
KEYS_RS_RESERVED_WORLD = "ctl"
KEYS_RS_TOO_LONG_NAMESPACE = "x" * 65
KEYS_RS_VALID_WORLD = "w-1_a.b"


@pytest.mark.parametrize("bad", KEYS_RS_REFUSED)
def test_ids_refused_as_keys_rs_refuses_them(bad):
    for what in ("namespace", "world"):
        assert not P.valid_id(bad, what), (what, bad)
        with pytest.raises(ValueError, match=f"^{what} "):
            P.check_id(what, bad)


def test_ids_as_keys_rs_checks_them():
    assert not P.valid_id(KEYS_RS_RESERVED_WORLD, "world")
    assert not P.valid_id(KEYS_RS_TOO_LONG_NAMESPACE, "namespace")
    assert P.check_id("world", KEYS_RS_VALID_WORLD) == KEYS_RS_VALID_WORLD
    # The rules around those cases, as keys.rs has them: every reserved world id is refused as a
    # world and only there (a namespace or an owner may be called ctl); 64 characters are allowed.
    assert P.RESERVED_WORLD_IDS == ("ctl", "daemon", "owner")
    for reserved in P.RESERVED_WORLD_IDS:
        assert not P.valid_id(reserved, "world")
        assert P.valid_id(reserved, "namespace") and P.valid_id(reserved, "owner")
    assert P.valid_id("x" * 64, "world") and not P.valid_id("x" * 65, "world") and not P.valid_id("x" * 65, "owner")
    assert P.check_id("world", "ctl-1") == "ctl-1"
    with pytest.raises(ValueError, match=r"^world 'daemon': 1-64 ASCII letters, digits, '-', '_' or '\.', not 'ctl', 'daemon' or 'owner'$"):
        P.check_id("world", "daemon")
    with pytest.raises(ValueError, match="id kind"):
        P.valid_id("w", "worlds")
    assert not P.valid_id(None) and not P.valid_id(3, "owner")


def test_the_copied_cases_are_still_those_of_keys_rs():
    """The copy above against keys.rs itself: a case or a reserved id added on one side only fails here."""
    keys_rs = pathlib.Path(__file__).resolve().parents[3] / "protocol" / "src" / "keys.rs"
    if not keys_rs.exists():
        pytest.skip(f"{keys_rs} is not here (not a checkout)")
    import re

    text = keys_rs.read_text()
    cases = re.search(r"for bad in \[(.*?)\]", text).group(1)
    assert re.findall(r'"((?:[^"\\]|\\.)*)"', cases) == KEYS_RS_REFUSED
    reserved = re.search(r"RESERVED_WORLD_IDS: \[&str; \d+\] = \[(.*?)\];", text).group(1)
    assert tuple(re.findall(r'"([^"]*)"', reserved)) == P.RESERVED_WORLD_IDS
    assert int(re.search(r"MAX_ID_LEN: usize = (\d+);", text).group(1)) == P.MAX_ID_LEN
    assert f'world("{KEYS_RS_RESERVED_WORLD}").is_err()' in text
    assert 'namespace(&"x".repeat(65)).is_err()' in text and len(KEYS_RS_TOO_LONG_NAMESPACE) == 65
    assert f'world("{KEYS_RS_VALID_WORLD}"), Ok("{KEYS_RS_VALID_WORLD}")' in text


def test_the_action_encoder_gives_encodes_bytes():
    """``ActionEncoder`` (a host's action frames from a header template) gives exactly the bytes
    ``encode`` gives the same frame, across the digit counts that move the array's offset."""
    for world in ("w", "ro-1234567890", "x" * 40):
        enc = P.ActionEncoder(world)
        for episode in (0, 9, 10, 99, 12345, 2**40):
            for step in (0, 99, 100, 999, 1000, 123456):
                for j in (0, 7, 10, 999, 100_000):
                    a = np.array([0.1 * j % 1, -0.25], np.float32)
                    want = P.encode(P.Frame(world, episode, step, {"kind": "action", "obstacle": j}, {"action": a}))
                    assert enc(episode, step, j, a) == want, (world, episode, step, j)
                    assert P.decode(want).arrays["action"].tolist() == a.tolist()


def test_the_message_encoder_gives_encodes_bytes():
    """``MessageEncoder`` (a host's round messages from a header template, two arrays) gives
    exactly the bytes ``encode`` gives the same frame, across the digit counts that move the
    offsets and hidden widths that pad between the arrays; a wrong size is refused."""
    rng = np.random.default_rng(3)
    for world in ("w", "x" * 40):
        for hidden in (1, 3, 16, 33):
            enc = P.MessageEncoder(world, hidden)
            for episode in (0, 10, 2**40):
                for step in (0, 99, 100, 123456):
                    for j, layer in ((0, 1), (10, 2), (100_000, 12)):
                        h, pos = rng.standard_normal(hidden).astype(np.float32), rng.standard_normal(2).astype(np.float32)
                        body = {"kind": "message", "obstacle": j, "layer": layer}
                        want = P.encode(P.Frame(world, episode, step, body, {"hidden": h, "position": pos}))
                        assert enc(episode, step, j, layer, h, pos) == want, (world, hidden, episode, step, j, layer)
            with pytest.raises(ValueError, match="the frame's is"):
                enc(0, 0, 0, 1, np.zeros(hidden + 1, np.float32), np.zeros(2, np.float32))


def _frame_with_header(raw: bytes, header: bytes) -> bytes:
    """``raw`` (a frame) with its header text replaced by ``header`` (spaces up to the first
    array), the arrays' bytes where they were: the array offsets in ``header`` are those of ``raw``."""
    hlen = P.PREFIX.unpack_from(raw)[2]
    first = json.loads(raw[P.PREFIX.size : P.PREFIX.size + hlen])["arrays"][0]["offset"]
    pad = first - P.PREFIX.size - len(header)
    assert pad >= 0, "the new header must end before the first array"
    return P.PREFIX.pack(P.MAGIC, P.PROTOCOL_VERSION, len(header)) + header + b" " * pad + raw[first:]


def _same(a: P.Frame, b: P.Frame) -> None:
    assert (a.world, a.episode, a.step, a.body, a.v) == (b.world, b.episode, b.step, b.body, b.v)
    assert list(a.arrays) == list(b.arrays)
    for name in a.arrays:
        x, y = a.arrays[name], b.arrays[name]
        assert (x.dtype, x.shape) == (y.dtype, y.shape) and x.tobytes() == y.tobytes(), name


@pytest.mark.parametrize("name", sorted(p.name for p in TESTDATA.glob("*.bin")))
def test_a_remembered_array_list_decodes_as_the_full_parse(name):
    """The second frame with a header's array list takes decode's short path (the list read
    from memory): the same frame as the full parse, arrays still views of the received bytes."""
    raw = load(name)
    P._LAYOUTS.clear()
    first = P.decode(raw)
    if not first.arrays:
        assert not P._LAYOUTS
        return
    assert len(P._LAYOUTS) == 1, "an encoder's array list is remembered"
    second = P.decode(bytearray(raw))
    _same(first, second)
    received = np.frombuffer(raw, np.uint8)
    again = P.decode(raw)
    assert all(np.shares_memory(a, received) for a in again.arrays.values())


@pytest.mark.parametrize("head", [False, True], ids=["decode", "decode_head"])
def test_the_short_path_leaves_every_refusal_to_the_full_parse(head):
    """A frame whose array list is remembered but whose head is not a frame's, or whose arrays
    do not fit it, is refused as the full parse refuses it, not decoded from memory; by
    ``decode_head`` (no arrays built) as by ``decode``."""
    decode = (lambda b: P.decode_head(b)[0]) if head else P.decode
    raw = load("observation.bin")
    hlen = P.PREFIX.unpack_from(raw)[2]
    header = raw[P.PREFIX.size : P.PREFIX.size + hlen]
    P._LAYOUTS.clear()
    P.decode(raw)
    assert len(P._LAYOUTS) == 1
    cut = header.rfind(b',"arrays":[')
    # A head without "world": a KeyError on the short path, the full parse's DecodeError.
    with pytest.raises(P.DecodeError, match="header is not valid JSON"):
        decode(_frame_with_header(raw, header.replace(b'"world"', b'"wurld"', 1)))
    # A head that is not an object's start: '{' alone closes to {}, the full header does not parse.
    with pytest.raises(P.DecodeError, match="header is not valid JSON"):
        decode(_frame_with_header(raw, b"{" + header[cut:]))
    # A body that is not an object.
    bad_body = re.sub(rb'"body":\{[^}]*\}', b'"body":[1]', header[:cut]) + header[cut:]
    with pytest.raises(P.DecodeError, match="body must be an object"):
        decode(_frame_with_header(raw, bad_body))
    # The arrays' bytes cut short: the remembered offsets run past the frame.
    with pytest.raises(P.DecodeError, match="bad offset"):
        decode(raw[:-4])
    # A header that grew over the first array's offset (the full parse: offset before the header's end).
    long_head = header[:cut].replace(b'"world":"', b'"world":"' + b"w" * 64, 1) + header[cut:]
    grown = P.PREFIX.pack(P.MAGIC, P.PROTOCOL_VERSION, len(long_head)) + long_head + raw[P.PREFIX.size + len(long_head) :]
    with pytest.raises(P.DecodeError, match="bad offset"):
        decode(grown)
    # And the remembered list still serves the well-formed frame.
    _same(P.decode(raw), P.decode(bytes(raw)))


@pytest.mark.parametrize("name", sorted(p.name for p in TESTDATA.glob("*.bin")))
def test_the_head_of_a_frame_is_decodes_frame_without_the_arrays(name):
    """``decode_head`` gives ``decode``'s frame and the arrays' shapes: with the arrays the first
    time (the full parse), without them from the remembered list, whose shapes are the same."""
    raw = load(name)
    P._LAYOUTS.clear()
    full = P.decode(raw)
    P._LAYOUTS.clear()
    cold, cold_shapes = P.decode_head(raw)
    _same(full, cold)
    hot, shapes = P.decode_head(bytearray(raw))
    assert (hot.world, hot.episode, hot.step, hot.body, hot.v) == (full.world, full.episode, full.step, full.body, full.v)
    want = {k: a.shape for k, a in full.arrays.items()}
    assert dict(cold_shapes) == dict(shapes) == want
    if full.arrays:
        assert hot.arrays == {}, "no array is built on the short path"
        with pytest.raises(TypeError):
            shapes["x"] = (1,)  # type: ignore[index]  # the remembered shapes are read-only


def test_a_list_that_is_not_written_as_encoders_write_it_is_not_remembered():
    """Only array lists at the header's end, in the encoders' compact JSON, are remembered (so
    that rfind of their key finds them): spaces, another key order or a key after them are
    decoded in full every time."""
    raw = load("observation.bin")
    hlen = P.PREFIX.unpack_from(raw)[2]
    header = raw[P.PREFIX.size : P.PREFIX.size + hlen]
    cut = header.rfind(b',"arrays":[')
    variants = [
        header[:cut] + b', "arrays": [' + header[cut + len(b',"arrays":[') :],
        header[:cut] + header[cut:-1] + b',"x":1}',
    ]
    for v in variants:
        P._LAYOUTS.clear()
        frame = _frame_with_header(raw, v)
        a, b = P.decode(frame), P.decode(frame)
        _same(a, b)
        assert not P._LAYOUTS, v


def test_remembered_lists_serve_their_own_headers_only():
    """With every golden frame's list remembered, each frame decodes to itself again."""
    P._LAYOUTS.clear()
    names = sorted(p.name for p in TESTDATA.glob("*.bin"))
    firsts = {n: P.decode(load(n)) for n in names}
    assert len(P._LAYOUTS) >= 4
    for n in reversed(names):
        _same(P.decode(load(n)), firsts[n])


@pytest.mark.parametrize(
    "head",
    [
        b'{"v":2,"world":"w-1_a.b","episode":12,"step":0,"body":{"kind":"observation","obstacle":1}',
        b'{"v":2,"world":"a\\"b","episode":1,"step":2,"body":{"kind":"observation","obstacle":1}',
        b'{"v":2,"world":"w","episode":-1,"step":2,"body":{"kind":"observation","obstacle":1}',
        b'{"v":2,"world":"w","episode":01,"step":2,"body":{"kind":"observation","obstacle":1}',
        b'{"v":2,"world":"w","episode":1,"step":2.5,"body":{"kind":"observation","obstacle":1}',
        b'{"v":2,"world":"w","episode":1,"step":2,"body":{"kind":"observation"},"x":{"y":1}',
        b'{"v":2,"world":"w","episode":1,"step":2,"body":{"kind":"observation","n":[1,{"a":2}]}',
        b'{"v":2,"world":"w","episode":1,"step":2,"body":{"kind":"observation"} ',
        b'{"v":2,"world":"w","episode":1,"step":2,"body":{"kind":"observation"},"body":{"kind":"x"}',
        b'{"v":2,"world":"w","episode":1,"step":2,"body":{"kind":"observation"',
        b'{"v":2,"world":"w","episode":1,"body":{"kind":"observation"}',
    ],
)
def test_the_short_path_reads_any_head_as_the_full_parse(head):
    """With the array list remembered, a head is read as the full parse reads it: the encoders'
    form by a pattern, anything else (escapes, negative or non-integer numbers, extra keys, nested
    bodies, broken JSON) by json or by the full parse, to the same frame or the same error."""
    raw = load("observation.bin")
    hlen = P.PREFIX.unpack_from(raw)[2]
    header = raw[P.PREFIX.size : P.PREFIX.size + hlen]
    P._LAYOUTS.clear()
    P.decode(raw)
    frame = _frame_with_header(raw, head + header[header.rfind(b',"arrays":[') :])
    text = frame[P.PREFIX.size : P.PREFIX.size + P.PREFIX.unpack_from(frame)[2]]
    buf = memoryview(frame).cast("B")
    try:
        want = P._decode_full(buf, bytes(text), P.PREFIX.size + len(text), P.PROTOCOL_VERSION)
    except P.DecodeError as e:
        with pytest.raises(P.DecodeError) as got:
            P.decode(frame)
        assert str(got.value) == str(e)
        return
    _same(P.decode(frame), want)
    _same(P.decode(frame), want)


def test_a_decoded_body_is_the_callers_own():
    """Bodies are remembered by their text: each decode returns a fresh dict, so that a caller
    who changes one does not change the next frame's."""
    raw = load("observation.bin")
    P._LAYOUTS.clear()
    P._BODIES.clear()
    for _ in range(4):  # the full parse, the short one parsing the body, then twice from memory
        f = P.decode(raw)
        assert f.body == {"kind": "observation", "obstacle": 1}
        f.body["obstacle"] = 99
