"""The Python codec against the golden frames the Rust crate writes (protocol/testdata)."""

import pathlib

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
