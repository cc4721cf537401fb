"""``scripts/scale_evaluation.py`` over several training seeds: the baselines run once and are
paired with each policy's own decentralized episodes, and ``scale_seeds.md`` aggregates the seeds
(``envopt.seeds``); a repeated seed is refused."""

import json
import os
import subprocess
import sys

from conftest import BIN, REPO

SCRIPT = REPO / "scripts" / "scale_evaluation.py"
POLICIES = [REPO / "policies" / "online_s0.npz", REPO / "policies" / "online_s1.npz"]


def _run(tmp_path, *policies, extra=()):
    argv = [sys.executable, str(SCRIPT)]
    for p in policies:
        argv += ["--policy", str(p)]
    argv += ["--counts", "20", "--trials", "2", "--split", "test", "--hosts", "1", "--frames", "tile"]
    argv += ["--controllers", "heuristic,heuristic_paper", "--spawn-daemon", "--out", str(tmp_path / "o"), *extra]
    env = dict(os.environ, ENVOPT_BIN=str(BIN))
    return subprocess.run(argv, capture_output=True, text=True, timeout=600, env=env)


def test_two_seeds_share_the_baselines_and_are_aggregated(tmp_path):
    out = _run(tmp_path, *POLICIES)
    assert out.returncode == 0, out.stderr[-3000:]
    runs = [json.loads((tmp_path / "o" / f"seed{s}" / "results.json").read_text()) for s in (0, 1)]
    for r in runs:
        assert r["seed"] == 7_000_000 and r["split"] == "test" and r["learned_frame"] == "learned_tile"
        assert sorted(r["episodes"]["20"]) == ["heuristic", "heuristic_paper", "learned"]
        assert [e["seed"] for e in r["episodes"]["20"]["learned"]] == [7_000_000, 7_000_001]
    # the same baseline episodes in both; each policy's own learned episodes
    assert runs[0]["episodes"]["20"]["heuristic"] == runs[1]["episodes"]["20"]["heuristic"]
    assert runs[0]["episodes"]["20"]["learned"] != runs[1]["episodes"]["20"]["learned"]
    text = (tmp_path / "o" / "scale_seeds.md").read_text()
    assert "Trained with 2 seeds (0, 1)" in text and "test trials, seeds 7000000..7000001" in text
    assert "Target (issue 25)" in text and "| 20 |" in text


def test_a_repeated_training_seed_is_refused(tmp_path):
    out = _run(tmp_path, POLICIES[0], POLICIES[0])
    assert out.returncode == 2 and "labels repeat (seed0, seed0)" in out.stderr, out.stderr
