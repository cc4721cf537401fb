"""Training speed, then: does it learn?

Speed: the same short run (``--speed-frames``, seed 0, one private daemon) three times, one after
the other in this run:

- ``before``: the code before the speed work of December 2026 (commit ``BEFORE_COMMIT``, taken
  from this repository's history with ``git archive`` and run in a child process) with its
  settings of then (20 epochs of minibatches of 200, 2 torch threads, the paper's reward);
- ``settings_only``: that code with the settings of ``BEFORE_COMMIT`` (10 × 400, 1 thread, the
  time penalty), the first half of the work;
- ``after``: this code with today's defaults.

Each prints frames/s and the split between collection and PPO updates; then the ratios
(``speed_after_over_before``). Without git or the commit (an exported tree), ``before`` and
``settings_only`` run this code with those settings instead, and say so (``code``).

Learning: trains the online GNN policy with the defaults for ``--frames``, then evaluates, in the
same run, the trained policy, the untrained initial policy (same seed), and the daemon's `none`
and `heuristic` controllers on the same 20 trials. Prints one JSON object per measurement and a
summary with ratios; exits 1 when the trained policy does not beat both the initial policy and
`none` on mean SPL.

python clients/python/bench/learning.py [--frames 400000] [--speed-frames 16000] [--obstacles 10] [--trials 20]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings

warnings.filterwarnings("ignore")

from envopt.daemon import SpawnedDaemon  # noqa: E402
from envopt.learn import config as C  # noqa: E402
from envopt.learn import evaluate as E  # noqa: E402
from envopt.train import Trainer  # noqa: E402

# The last commit before the update's code was made faster (sparse first layer, minibatches of
# the loss's keys, fused Adam); its defaults were already 10 × 400 and 1 thread.
BEFORE_COMMIT = "46d51e07a0540da6343d1fba60de947482b9e5ea"
# The settings before the speed work (the defaults until December 2026), as overrides.
BEFORE = {"epochs": 20, "minibatch": 200, "threads": 2, "time_penalty": 0.0}
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))


def old_code(folder):
    """The envopt package of ``BEFORE_COMMIT`` extracted under ``folder``, or None (no git, no
    history)."""
    try:
        archive = subprocess.run(["git", "-C", REPO, "archive", BEFORE_COMMIT, "clients/python/envopt"], check=True, capture_output=True, timeout=60).stdout
        subprocess.run(["tar", "-x", "-C", folder], input=archive, check=True, capture_output=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return None
    return os.path.join(folder, "clients", "python")


def timed_run(endpoint, folder, frames, obstacles, **overrides):
    """Trains ``frames`` with the defaults and ``overrides``; frames/s and the time split."""
    cfg = C.TrainConfig(frames=frames, obstacles=obstacles, out=folder).update(overrides, "bench").validate()
    trainer = Trainer(cfg, endpoint)
    try:
        t0 = time.perf_counter()
        rows = trainer.train(progress=False)
        seconds = time.perf_counter() - t0
    finally:
        trainer.close()
    collect = sum(r["collect_s"] for r in rows)
    update = sum(r["train_s"] for r in rows)
    return trainer, {
        "frames": trainer.frames,
        "iterations": len(rows),
        "seconds": round(seconds, 1),
        "frames_per_s": round(trainer.frames / seconds, 1),
        "collect_s": round(collect, 1),
        "update_s": round(update, 1),
        "update_share": round(update / max(collect + update, 1e-9), 3),
        "epochs": cfg.epochs,
        "minibatch": cfg.minibatch,
        "threads": cfg.threads,
    }


def run_elsewhere(code, endpoint, folder, frames, obstacles, overrides):
    """:func:`timed_run` in a child process that imports envopt from ``code`` (the old tree)."""
    env = dict(os.environ, PYTHONPATH=code + os.pathsep + os.environ.get("PYTHONPATH", ""))
    argv = [sys.executable, os.path.abspath(__file__), "--child-run", json.dumps(overrides), "--endpoint", endpoint, "--out", folder]
    argv += ["--speed-frames", str(frames), "--obstacles", str(obstacles)]
    out = subprocess.run(argv, env=env, check=True, capture_output=True, text=True, timeout=3600).stdout
    result = json.loads(out.strip().splitlines()[-1])
    if not result.pop("envopt").startswith(code):
        raise RuntimeError(f"the child run did not import envopt from {code}")
    return result


def speed_comparison(endpoint, tmp, frames, obstacles):
    code = old_code(tmp)
    runs = (("before", BEFORE), ("settings_only", {}), ("after", {}))
    speed = {}
    for name, overrides in runs:
        folder = os.path.join(tmp, f"speed_{name}")
        if name != "after" and code is not None:
            speed[name] = {"code": BEFORE_COMMIT[:7], **run_elsewhere(code, endpoint, folder, frames, obstacles, overrides)}
        else:
            speed[name] = {"code": "this", **timed_run(endpoint, folder, frames, obstacles, **overrides)[1]}
        print(json.dumps({"bench": "training_speed", "settings": name, **speed[name]}), flush=True)

    def ratio(a, b, key):
        return round(speed[a][key] / max(speed[b][key], 1e-9), 2)

    print(
        json.dumps(
            {
                "bench": "training_speed_ratio",
                "speed_after_over_before": ratio("after", "before", "frames_per_s"),
                "speed_settings_only_over_before": ratio("settings_only", "before", "frames_per_s"),
                "speed_after_over_settings_only": ratio("after", "settings_only", "frames_per_s"),
                "update_s_before_over_after": ratio("before", "after", "update_s"),
                "update_s_settings_only_over_after": ratio("settings_only", "after", "update_s"),
            }
        ),
        flush=True,
    )


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--frames", type=int, default=C.TrainConfig().frames, help="frames of the learning check (0: the speed comparison only)")
    p.add_argument("--obstacles", type=int, default=10)
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--seed", type=int, default=1_000_000)
    p.add_argument("--speed-frames", type=int, default=16_000, help="frames of each run of the speed comparison (0: skip it)")
    p.add_argument("--child-run", help=argparse.SUPPRESS)  # internal: one timed run, for the old code
    p.add_argument("--endpoint", help=argparse.SUPPRESS)
    p.add_argument("--out", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.child_run is not None:
        import envopt

        _, result = timed_run(a.endpoint, a.out, a.speed_frames, a.obstacles, **json.loads(a.child_run))
        print(json.dumps({"envopt": os.path.dirname(envopt.__file__), **result}), flush=True)
        return 0
    daemon = SpawnedDaemon("--no-state")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            if a.speed_frames > 0:
                speed_comparison(daemon.endpoint, tmp, a.speed_frames, a.obstacles)
            if a.frames <= 0:  # the speed comparison only
                return 0
            cfg = C.TrainConfig(frames=a.frames, obstacles=a.obstacles, out=os.path.join(tmp, "run")).validate()
            initial = os.path.join(tmp, "initial.pt")
            trainer = Trainer(cfg, daemon.endpoint)
            try:
                trainer.save(initial)
            finally:
                trainer.close()
            trainer, run = timed_run(daemon.endpoint, cfg.out, a.frames, a.obstacles)
            print(json.dumps({"bench": "training", **run}), flush=True)
            seeds = [a.seed + t for t in range(a.trials)]
            summaries = {}
            for name, path in (("learned", os.path.join(cfg.out, "checkpoint.pt")), ("initial", initial)):
                eps, _ = E.LearnedPolicy(path).rollout(a.obstacles, seeds, daemon.endpoint)
                summaries[name] = E.summarize(eps)
            for c in ("none", "heuristic"):
                summaries[c] = E.summarize(E.run_controller(c, "online", a.obstacles, a.trials, a.seed))
            spl = {name: s["spl"] for name, s in summaries.items()}
            for name, s in summaries.items():
                print(
                    json.dumps(
                        {
                            "bench": "evaluation",
                            "method": name,
                            "obstacles": a.obstacles,
                            "trials": a.trials,
                            "spl_mean": round(s["spl"]["mean"], 4),
                            "spl_std": round(s["spl"]["std"], 4),
                            "pct_speed_mean": round(s["pct_speed"]["mean"], 4),
                            "success_rate": round(s["success_rate"]["mean"], 4),
                            "obstacle_travel_m": round(s["obstacle_travel"]["mean"], 2),
                        }
                    ),
                    flush=True,
                )
    finally:
        daemon.stop()
    learned = spl["learned"]["mean"]
    summary = {
        "bench": "learning",
        "frames": a.frames,
        "spl_learned_over_initial": round(learned / max(spl["initial"]["mean"], 1e-9), 3),
        "spl_learned_over_none": round(learned / max(spl["none"]["mean"], 1e-9), 3),
        "spl_learned_over_heuristic": round(learned / max(spl["heuristic"]["mean"], 1e-9), 3),
        "learns": learned > spl["initial"]["mean"] and learned > spl["none"]["mean"],
    }
    print(json.dumps(summary), flush=True)
    return 0 if summary["learns"] else 1


if __name__ == "__main__":
    sys.exit(main())
