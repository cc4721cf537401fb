"""Headline numbers over training seeds (`python -m envopt.seeds`): the spread is across seeds,
the differences are paired on the same trials, and evaluations of other trials are refused."""

import json

import pytest

from envopt.learn import seeds


def row(seed, spl, pct):
    return {"seed": seed, "spl": spl, "pct_speed": pct, "success_rate": 1.0, "collisions": 0.0, "stopped_moves": 1.0, "obstacle_travel": 2.0}


def evaluation(tmp_path, name, training_seed, learned, trial_seed=100, baselines=None):
    run = tmp_path / f"run{name}"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"seed": training_seed}))
    folder = tmp_path / name
    folder.mkdir()
    heuristic = [row(trial_seed, 0.8, 0.9), row(trial_seed + 1, 0.6, 0.7)]
    others = {b: [row(trial_seed + i, sp, pc) for i, (sp, pc) in enumerate(v)] for b, v in (baselines or {}).items()}
    episodes = {"10": {"heuristic": heuristic, **others, "learned": [row(trial_seed + i, s, p) for i, (s, p) in enumerate(learned)]}}
    data = {"checkpoint": str(run / "checkpoint.pt"), "seed": trial_seed, "trials": 2, "episodes": episodes}
    (folder / "results.json").write_text(json.dumps(data))
    (folder / "results.md").write_text(f"table of {name}\n")
    return str(folder)


def two_seeds(folder, learned, baselines):
    folder.mkdir()
    return [evaluation(folder, name, s, learned, baselines=baselines) for name, s in (("a", 0), ("b", 1))]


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


def test_the_online_target_wants_heuristic_paper_beaten_and_heuristic_not_lost_to(tmp_path):
    # heuristic: (0.8, 0.9), (0.6, 0.7). Learned is +0.1 SPL on both trials and 0.004 PCTSpeed
    # below: within the slack. heuristic_paper is 0.05 below the learned SPL and 0.01 below its
    # PCTSpeed on every trial, for both seeds: above, with every interval a point above 0.
    learned = [(0.9, 0.896), (0.7, 0.696)]
    paper = {"heuristic_paper": [(0.85, 0.886), (0.65, 0.686)]}
    runs = seeds.load(two_seeds(tmp_path / "met", learned, paper))
    lines = seeds.target(seeds.aggregate(runs))
    assert lines[0].startswith("Target (issue 25): learned above `heuristic_paper`")
    assert lines[-1] == "Met at 1 of 1 counts." and lines[-3].endswith("| yes |")
    # 0.006 below heuristic on PCTSpeed is beyond the slack; heuristic_paper 0.001 above on
    # PCTSpeed puts every seed's interval below 0.
    learned = [(0.9, 0.894), (0.7, 0.694)]
    paper = {"heuristic_paper": [(0.85, 0.895), (0.65, 0.695)]}
    runs = seeds.load(two_seeds(tmp_path / "missed", learned, paper))
    agg = seeds.aggregate(runs)
    lines = seeds.target(agg)
    assert lines[-1] == "Met at 0 of 1 counts; not met at 10."
    row10 = lines[-3]
    assert "-0.001 (2 of 2 below 0) ✗" in row10 and "-0.006 (2 of 2 below 0) ✗" in row10 and "+0.100 (0 of 2 below 0) |" in row10
    text = seeds.markdown(agg, runs)
    assert "Target (issue 25)" in text and text.endswith("not met at 10.")
    # above heuristic_paper by the seeds' mean (+0.004) but one seed's interval below 0: not met
    (tmp_path / "one").mkdir()
    paper = {"heuristic_paper": [(0.85, 0.89), (0.65, 0.69)]}
    runs = seeds.load(
        [
            evaluation(tmp_path / "one", "a", 0, [(0.9, 0.90), (0.7, 0.70)], baselines=paper),  # PCTSpeed +0.010
            evaluation(tmp_path / "one", "b", 1, [(0.9, 0.888), (0.7, 0.688)], baselines=paper),  # PCTSpeed -0.002
        ]
    )
    lines = seeds.target(seeds.aggregate(runs))
    assert "+0.004 (1 of 2 below 0) ✗" in lines[-3] and lines[-1] == "Met at 0 of 1 counts; not met at 10."


def test_the_offline_target_is_heuristic_corridor_by_the_seeds_mean(tmp_path):
    corridor = {"heuristic_corridor": [(0.9, 0.9), (0.7, 0.7)]}
    runs = seeds.load([evaluation(tmp_path, "a", 0, [(0.9, 0.9), (0.7, 0.7)], baselines=corridor)])
    lines = seeds.target(seeds.aggregate(runs))
    assert "at least `heuristic_corridor`" in lines[0] and lines[-1] == "Met at 1 of 1 counts."
    # without any baseline a target names, no target section
    (tmp_path / "x").mkdir()
    runs = seeds.load([evaluation(tmp_path / "x", "a", 0, [(0.9, 0.9), (0.7, 0.7)])])
    assert seeds.target(seeds.aggregate(runs)) == []


def test_evaluations_of_other_trials_are_refused(tmp_path, capsys):
    a = evaluation(tmp_path, "a", 0, [(0.9, 0.9), (0.7, 0.7)])
    b = evaluation(tmp_path, "b", 1, [(0.9, 0.9), (0.7, 0.7)], trial_seed=200)
    assert seeds.main([a, b, "--out", str(tmp_path / "x.md")]) == 2
    assert "ran other trials" in capsys.readouterr().err
