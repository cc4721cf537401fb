"""Headline numbers over training seeds (`python -m envopt.seeds`): the spread is across seeds,
the differences are paired on the same trials, and evaluations of other trials are refused."""

import json

import pytest

from envopt.learn import seeds


def row(seed, spl, pct):
    return {"seed": seed, "spl": spl, "pct_speed": pct, "success_rate": 1.0, "collisions": 0.0, "stopped_moves": 1.0, "obstacle_travel": 2.0}


def evaluation(tmp_path, name, training_seed, learned, trial_seed=100):
    run = tmp_path / f"run{name}"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"seed": training_seed}))
    folder = tmp_path / name
    folder.mkdir()
    heuristic = [row(trial_seed, 0.8, 0.9), row(trial_seed + 1, 0.6, 0.7)]
    episodes = {"10": {"heuristic": heuristic, "learned": [row(trial_seed + i, s, p) for i, (s, p) in enumerate(learned)]}}
    data = {"checkpoint": str(run / "checkpoint.pt"), "seed": trial_seed, "trials": 2, "episodes": episodes}
    (folder / "results.json").write_text(json.dumps(data))
    (folder / "results.md").write_text(f"table of {name}\n")
    return str(folder)


def test_spread_across_seeds_and_paired_differences(tmp_path):
    a = evaluation(tmp_path, "a", 0, [(0.9, 0.9), (0.7, 0.7)])  # +0.1 SPL on both trials, 0 and 0 PCTSpeed
    b = evaluation(tmp_path, "b", 1, [(0.8, 1.0), (0.6, 0.8)])  # 0 SPL, +0.1 PCTSpeed
    runs = seeds.load([a, b])
    agg = seeds.aggregate(runs)[10]
    mean, std, per_seed = agg["learned"]["spl"]
    assert per_seed == pytest.approx([0.8, 0.7]) and mean == pytest.approx(0.75) and std == pytest.approx(0.05)
    d = agg["paired"]["heuristic"]
    assert [x["mean"] for x in d["spl"]["per_seed"]] == pytest.approx([0.1, 0.0])
    assert d["spl"]["mean"] == pytest.approx(0.05) and d["pct_speed"]["mean"] == pytest.approx(0.05)
    out = tmp_path / "docs" / "results.md"
    copies = tmp_path / "docs" / "seeds"
    assert seeds.main([a, b, "--out", str(out), "--copy-to", str(copies), "--command", "make experiments"]) == 0
    text = out.read_text()
    assert "Trained with 2 seeds (0, 1)" in text and "make experiments" in text
    assert "| 10 | **learned** | 0.750 ± 0.050 |" in text
    assert "SPL ≥ heuristic by the seeds' mean (+0.050)" in text
    assert (copies / "seed0.md").read_text() == "table of a\n" and (copies / "seed1.md").exists()


def test_evaluations_of_other_trials_are_refused(tmp_path, capsys):
    a = evaluation(tmp_path, "a", 0, [(0.9, 0.9), (0.7, 0.7)])
    b = evaluation(tmp_path, "b", 1, [(0.9, 0.9), (0.7, 0.7)], trial_seed=200)
    assert seeds.main([a, b, "--out", str(tmp_path / "x.md")]) == 2
    assert "ran other trials" in capsys.readouterr().err
