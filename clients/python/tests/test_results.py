"""The statistics the reports rest on: paired differences with t intervals, matched by seed."""

import math

import pytest

from envopt.results import paired, paired_results, paired_table, summarize, table


def row(seed, spl, pct=0.5, success=1.0):
    return {"seed": seed, "spl": spl, "pct_speed": pct, "success_rate": success, "collisions": 0.0, "stopped_moves": 2.0, "obstacle_travel": 1.0}


def test_paired_interval_by_hand():
    # Differences 1, 2, 3: mean 2, sample std 1, t(2 dof) = 4.303, half-width 4.303 / sqrt(3).
    d = paired([2.0, 4.0, 6.0], [1.0, 2.0, 3.0])
    assert d["n"] == 3 and d["mean"] == pytest.approx(2.0)
    assert d["high"] - d["mean"] == pytest.approx(4.303 / math.sqrt(3))
    assert d["mean"] - d["low"] == pytest.approx(4.303 / math.sqrt(3))
    one = paired([1.0], [0.0])
    assert one["mean"] == 1.0 and math.isnan(one["low"]) and math.isnan(one["high"])


def test_paired_results_match_trials_by_seed():
    episodes = {
        10: {
            "learned": [row(1, 0.9, 0.8), row(2, 0.7, 0.6), row(3, 0.5, 0.4, success=0.0)],
            # in another order, and missing seed 3: only seeds 1 and 2 pair
            "heuristic": [row(2, 0.6, 0.7), row(1, 0.8, 0.9)],
        },
        14: {"heuristic": [row(1, 0.5)]},  # no learned policy here: left out
    }
    out = paired_results(episodes)
    assert list(out) == [10]
    r = out[10]["heuristic"]
    assert r["n"] == 2
    assert r["spl"]["mean"] == pytest.approx(0.1) and r["spl"]["low"] == pytest.approx(0.1) == pytest.approx(r["spl"]["high"])
    assert r["pct_speed"]["mean"] == pytest.approx(-0.1)
    assert r["success"] == (1.0, 1.0)
    md = paired_table(out)
    assert "| 10 | heuristic | 2 | +0.100 [+0.100, +0.100] | -0.100 [-0.100, -0.100] | 1.00 / 1.00 |" in md


def test_table_carries_every_metric():
    md = table({10: {"learned": summarize([row(1, 0.9), row(2, 0.7)])}})
    assert "stopped moves" in md.splitlines()[0] and "PCTSpeed" in md and "success" in md
    assert "| 10 | learned | 0.800 ± 0.100 | 0.500 ± 0.000 | 1.00 | 0.0 | 2.0 | 1.0 |" in md
