"""The energy sweep (`python -m envopt.energy`): a speed-penalty weight per run, the same trials
for every weight, the halving weight and its paired SPL cost."""

import json
import os
import warnings

import pytest

pytest.importorskip("torch")
warnings.filterwarnings("ignore", message=".*PettingZoo.*")

from envopt.learn import energy  # noqa: E402


def row(seed, spl, travel):
    return {"seed": seed, "spl": spl, "pct_speed": 0.5, "success_rate": 1.0, "collisions": 0.0, "stopped_moves": 0.0, "obstacle_travel": travel}


def test_the_halving_weight_is_the_smallest_that_halves_the_travel():
    rows = {
        14: {
            0.0: [row(1, 0.9, 10.0), row(2, 0.8, 10.0)],
            0.1: [row(2, 0.8, 6.0), row(1, 0.9, 6.0)],  # 40 % less: not half
            0.3: [row(1, 0.8, 5.0), row(2, 0.6, 5.0)],  # exactly half
            1.0: [row(1, 0.5, 1.0), row(2, 0.5, 1.0)],
        }
    }
    a = energy.analyse(rows)[14]
    assert a["reference"] == 0.0 and a["halving_weight"] == 0.3
    p = next(p for p in a["points"] if p["weight"] == 0.3)
    assert p["spl_vs_reference"]["mean"] == pytest.approx(-0.15)  # paired by seed: −0.1 and −0.2
    assert next(p for p in a["points"] if p["weight"] == 0.1)["spl_vs_reference"]["mean"] == pytest.approx(0.0)
    assert "w = 0.3 is the smallest weight that halves the travel (5.0 m against 10.0 m)" in energy.table({14: a})
    rows[14].pop(0.3)
    rows[14].pop(1.0)
    assert energy.analyse(rows)[14]["halving_weight"] is None


def test_the_sweep_trains_each_weight_once_and_evaluates_them_on_the_same_trials(daemon, tmp_path):
    base = tmp_path / "base.toml"
    base.write_text("worlds = 2\nsteps_per_batch = 8\nminibatch = 8\nhidden = 8\nepochs = 1\ncheckpoint_every = 1\n")
    out = tmp_path / "sweep"
    argv = [
        "--weights",
        "0,0.5",
        "--frames",
        "16",
        "--obstacles",
        "10",
        "--trials",
        "2",
        "--config",
        str(base),
        "--out",
        str(out),
        "--endpoint",
        daemon.endpoint,
    ]
    assert energy.main(argv) == 0
    for w in ("w0", "w0.5"):
        cfg = json.load(open(out / "runs" / w / "config.json"))
        assert cfg["energy_saving"] == (w == "w0.5") and cfg["worlds"] == 2
        assert cfg["speed_penalty"] == (0.5 if w == "w0.5" else 1.0)
    stamp = os.path.getmtime(out / "runs" / "w0.5" / "checkpoint.pt")
    data = json.load(open(out / "energy.json"))
    eps = data["episodes"]["10"]
    assert [e["seed"] for e in eps["0"]] == [e["seed"] for e in eps["0.5"]] == [1_000_000, 1_000_001]
    assert "| 10 | 0.5 |" in open(out / "energy.md").read()
    # Run again: nothing is trained again.
    assert energy.main(argv) == 0
    assert os.path.getmtime(out / "runs" / "w0.5" / "checkpoint.pt") == stamp
    assert energy.main(["--weights", "-1", "--out", str(out)]) == 2
