"""``python -m envopt.rollout --sweep``: the same trials under realtime periods and injected
faults, a table, a JSON record and a figure; the faults really happen."""

import json
import subprocess

from envopt.daemon import SpawnedDaemon

from conftest import BIN, online_spec, random_policy_file, rollout_argv


def test_sweep_runs_every_point_on_the_same_trials(tmp_path):
    d = SpawnedDaemon("--no-state", binary=BIN)
    try:
        policy = random_policy_file(tmp_path / "p.npz", online_spec(d.endpoint, 4), seed=4)
        argv = rollout_argv(policy, 4, "--sweep", "--episodes", "2", "--max-steps", "40")
        argv += ["--periods", "20", "--drops", "0.5", "--delays", "60", "--base-period-ms", "30", "--endpoint", d.endpoint, "--out", str(tmp_path / "o")]
        out = subprocess.run(argv, check=False, capture_output=True, text=True, timeout=300)
    finally:
        d.stop()
    assert out.returncode == 0, out.stderr
    assert "| knob | value | SPL | PCTSpeed |" in out.stdout, out.stdout
    record = json.loads((tmp_path / "o" / "sweep.json").read_text())
    points = {(p["knob"], p["value"]): p for p in record["points"]}
    # The base period joins the periods: it is the zero of the fault axes.
    assert list(points) == [("lockstep", 0), ("period_ms", 20), ("period_ms", 30), ("drop", 0.5), ("delay_ms", 60.0)], list(points)
    for p in points.values():
        assert [r["seed"] for r in p["rows"]] == [1_000_000, 1_000_001], "every point runs the same trials"
        assert set(p["vs_lockstep"]) == {"spl", "pct_speed", "success_rate"}
    assert points[("lockstep", 0)]["defaulted_per_episode"] == 0
    assert points[("lockstep", 0)]["vs_lockstep"]["spl"]["mean"] == 0
    # Half the actions withheld: the world steps on without them.
    assert points[("drop", 0.5)]["defaulted_per_episode"] > 0.2 * 4 * 40, points[("drop", 0.5)]
    # Actions 60 ms late at a 30 ms period never make their tick.
    assert points[("delay_ms", 60.0)]["defaulted_per_episode"] > 0.8 * 4 * 40, points[("delay_ms", 60.0)]
    assert (tmp_path / "o" / "sweep.png").stat().st_size > 10_000
    assert (tmp_path / "o" / "sweep.md").read_text().count("\n") == 2 + len(points)


def test_sweep_refuses_bad_knobs_with_usage_errors(tmp_path):
    for extra, message in (
        (["--drops", "1.5"], "--drops: [1.5] outside"),
        (["--periods", "ten"], "--periods 'ten'"),
        ([], "--sweep needs --out"),
    ):
        argv = rollout_argv("x.npz", 2, "--sweep", *extra)
        if extra:
            argv += ["--out", str(tmp_path)]
        out = subprocess.run(argv, check=False, capture_output=True, text=True, timeout=60)
        assert out.returncode == 2 and message in out.stderr, (extra, out.stderr)
        assert "Traceback" not in out.stderr
