"""The trial ranges (``envopt.trials``): validation to choose on, test to report on, and the
evaluation command's ``--split``."""

import json

import pytest

from envopt import trials


def test_the_splits_are_apart_and_named():
    assert trials.first_seed("validation") == 1_000_000 and trials.first_seed("test") == 7_000_000
    assert trials.VALIDATION + trials.MAX_TRIALS <= trials.TEST
    with pytest.raises(ValueError, match="unknown trial split 'train' \\(known: validation, test\\)"):
        trials.first_seed("train")


@pytest.mark.parametrize(
    "seed,count,split",
    [(1_000_000, 50, "validation"), (1_000_020, 30, "validation"), (7_000_000, 50, "test"), (0, 20, "custom"), (6_999_990, 20, "custom")],
)
def test_a_range_of_trials_is_told_by_its_split(seed, count, split):
    assert trials.split_of(seed, count) == split
    assert trials.describe(seed, count).endswith(f"seeds {seed}..{seed + count - 1}")


def test_the_evaluation_command_runs_the_split_it_is_given(daemon, client, tmp_path, capsys):
    """(``client``: the daemon is up and serving before the command runs, and so stops cleanly.)"""
    pytest.importorskip("torch")
    from envopt.learn import evaluate as E

    out = tmp_path / "eval"
    argv = ["--scenario", "online", "--obstacles", "10", "--trials", "2", "--controllers", "none", "--no-figures", "--endpoint", daemon.endpoint]
    assert E.main([*argv, "--split", "test", "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    assert (results["seed"], results["split"]) == (7_000_000, "test")
    assert [e["seed"] for e in results["episodes"]["10"]["none"]] == [7_000_000, 7_000_001]
    assert E.main([*argv, "--out", str(tmp_path / "default")]) == 0
    assert json.loads((tmp_path / "default" / "results.json").read_text())["seed"] == 1_000_000
    with pytest.raises(SystemExit):
        E.main([*argv, "--split", "train"])
    assert "invalid choice: 'train'" in capsys.readouterr().err


def test_the_offline_guidance_is_the_evaluations_choice(daemon, client, tmp_path, capsys):
    """``--guidance`` sets how the agents navigate offline, for the baselines (and a policy) alike;
    online it is refused by name. Straight guidance deadlocks the unmodified grid where A* does not."""
    from envopt.learn import evaluate as E

    argv = ["--scenario", "offline", "--obstacles", "16", "--trials", "12", "--controllers", "none,heuristic_corridor", "--no-figures"]
    argv += ["--endpoint", daemon.endpoint]
    success = {}
    for guidance in ("astar", "straight"):
        out = tmp_path / guidance
        assert E.main([*argv, "--guidance", guidance, "--out", str(out)]) == 0
        results = json.loads((out / "results.json").read_text())
        assert results["guidance"] == guidance
        success[guidance] = {c: results["results"]["16"][c]["success_rate"]["mean"] for c in ("none", "heuristic_corridor")}
    assert success["straight"]["none"] < success["astar"]["none"], success
    assert success["straight"]["heuristic_corridor"] > success["straight"]["none"], success
    assert E.main(["--scenario", "online", "--guidance", "astar", "--obstacles", "10", "--trials", "1", "--endpoint", daemon.endpoint]) == 2
    assert "--guidance is an offline setting" in capsys.readouterr().err
