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
    a = energy.analyse_seed(rows[14])
    assert a["reference"] == 0.0 and a["halving_weight"] == 0.3
    p = next(p for p in a["points"] if p["weight"] == 0.3)
    assert p["spl_vs_reference"]["mean"] == pytest.approx(-0.15)  # paired by seed: −0.1 and −0.2
    assert next(p for p in a["points"] if p["weight"] == 0.1)["spl_vs_reference"]["mean"] == pytest.approx(0.0)
    assert "w = 0.3 is the smallest weight that halves the travel (5.0 m against 10.0 m)" in energy.table(energy.analyse({14: {0: rows[14]}}))
    rows[14].pop(0.3)
    rows[14].pop(1.0)
    assert energy.analyse_seed(rows[14])["halving_weight"] is None


def test_over_seeds_the_means_decide_and_the_best_trade_off_is_named():
    """Two training seeds: the halving weight and the best trade-off within 0.02 are read from the
    seeds' means of the travel and of the paired differences, each seed's interval kept."""
    seed0 = {0.0: [row(1, 0.9, 10.0), row(2, 0.9, 10.0)], 0.1: [row(1, 0.9, 7.0), row(2, 0.88, 7.0)], 0.3: [row(1, 0.85, 4.0), row(2, 0.85, 4.0)]}
    seed1 = {0.0: [row(1, 0.8, 12.0), row(2, 0.8, 12.0)], 0.1: [row(1, 0.8, 5.0), row(2, 0.79, 5.0)], 0.3: [row(1, 0.8, 6.0), row(2, 0.8, 6.0)]}
    a = energy.analyse({14: {0: seed0, 1: seed1}})[14]
    assert a["seeds"] == [0, 1]
    p = {q["weight"]: q for q in a["points"]}
    assert p[0.1]["obstacle_travel"]["mean"] == pytest.approx(6.0) and p[0.3]["obstacle_travel"]["mean"] == pytest.approx(5.0)
    # Half of the seed-mean 11 m is 5.5: w = 0.1's 6.0 m is not, w = 0.3's 5.0 m is.
    assert a["halving_weight"] == 0.3
    assert p[0.3]["spl_vs_reference"]["mean"] == pytest.approx(-0.025)  # seeds: −0.05 and 0
    assert [d["mean"] for d in p[0.3]["spl_vs_reference"]["per_seed"]] == pytest.approx([-0.05, 0.0])
    # w = 0.3 costs 0.025 SPL (beyond 0.02); w = 0.1 costs 0.0075: the best within 0.02.
    assert a["best_within_tolerance"] == 0.1
    md = energy.table({14: a})
    assert "not within 0.02 on both" in md and "Best trade-off within 0.02 on both metrics: w = 0.1, 0.55 of the travel" in md
    # A second weight within 0.02 that saves less travel (w = 0.03: 9 m, free): the best is still
    # the one that saves the most.
    seed0[0.03], seed1[0.03] = [row(1, 0.9, 9.0), row(2, 0.9, 9.0)], [row(1, 0.8, 9.0), row(2, 0.8, 9.0)]
    assert energy.analyse({14: {0: seed0, 1: seed1}})[14]["best_within_tolerance"] == 0.1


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
        "--seeds",
        "0,1",
        "--config",
        str(base),
        "--out",
        str(out),
        "--endpoint",
        daemon.endpoint,
    ]
    assert energy.main(argv) == 0
    for s, w in ((s, w) for s in (0, 1) for w in ("w0", "w0.5")):
        cfg = json.load(open(out / "runs" / f"s{s}" / w / "config.json"))
        assert cfg["energy_saving"] == (w == "w0.5") and cfg["worlds"] == 2 and cfg["seed"] == s
        assert cfg["speed_penalty"] == (0.5 if w == "w0.5" else 1.0)
    stamp = os.path.getmtime(out / "runs" / "s0" / "w0.5" / "checkpoint.pt")
    data = json.load(open(out / "energy.json"))
    eps = data["episodes"]["10"]["0"]
    assert [e["seed"] for e in eps["0"]] == [e["seed"] for e in eps["0.5"]] == [1_000_000, 1_000_001]
    assert [e["seed"] for e in data["episodes"]["10"]["1"]["0.5"]] == [1_000_000, 1_000_001]
    assert data["seeds"] == [0, 1] and data["analysis"]["10"]["seeds"] == [0, 1]
    md = open(out / "energy.md").read()
    assert "| 10 | 0.5 |" in md and (out / "energy.png").exists()
    assert md.startswith("Energy sweep: training seed(s) 0, 1, 16 frames per weight; 2 trials per count, validation trials, seeds 1000000..1000001")
    # Run again: nothing is trained again.
    assert energy.main(argv) == 0
    assert os.path.getmtime(out / "runs" / "s0" / "w0.5" / "checkpoint.pt") == stamp
    assert energy.main(["--weights", "-1", "--out", str(out)]) == 2
