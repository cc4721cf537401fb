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
    assert (f.world, f.episode, f.step) == ("w0", 3, 18)
    w = f.body["worlds"][0]
    assert (w["terminated"], w["truncated"]) == (False, True)
    assert w["info"]["blocked"] == [1] and w["info"]["timed_out"] == [2]
    obs = f.arrays["observations"]
    assert obs.shape == (2, 3)
    np.testing.assert_array_equal(obs.ravel(), np.array([0.0, 1.5, -2.25, 3.0, 1e-3, np.finfo(np.float32).max], dtype=np.float32))
    np.testing.assert_array_equal(f.arrays["rewards"], np.array([0.5, -1.0], dtype=np.float32))


def test_other_golden_messages():
    h = P.decode(load("hello.bin"))
    assert h.body == {"kind": "hello", "client": "golden", "capabilities": ["batch"]}
    s = P.decode(load("spec_reply.bin")).body["spec"]
    assert (s["scenario"], s["obstacles"], s["observation"]["width"], s["action"]["high"]) == ("online_continuous", 2, 3, pytest.approx(0.1))
    assert s["observation"]["low"] is None
    e = P.decode(load("error.bin"))
    assert e.world == "w9" and e.body["code"] == "world_not_found" and "w9" in e.body["message"]
    o = P.decode(load("observation.bin"))
    assert o.body == {"kind": "observation", "obstacle": 1}
    np.testing.assert_array_equal(o.arrays["observation"], [1.0, 2.0, 3.0])
    ep = P.decode(load("episode.bin")).body["summary"]
    assert (ep["seed"], ep["spl"], ep["pct_speed"], ep["steps"]) == (7, 0.875, 0.75, 120)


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
    assert set(f.arrays) == {"observations", "rewards"}
    for name, a in f.arrays.items():
        assert np.shares_memory(a, received), f"{name} was copied out of the received buffer"
