"""Training speed, then: does it learn?

Speed: the same short run (``--speed-frames``, seed 0, one private daemon) with the settings
before the speed work of December 2026 (20 epochs of minibatches of 200, 2 torch threads, the
paper's reward) and with today's defaults, one after the other in this process: frames/s and
the split between collection and PPO updates for each, and the ratio
(``speed_after_over_before``).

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
import sys
import tempfile
import time
import warnings

warnings.filterwarnings("ignore")

from envopt import config as C  # noqa: E402
from envopt import evaluate as E  # noqa: E402
from envopt.daemon import SpawnedDaemon  # noqa: E402
from envopt.train import Trainer  # noqa: E402

# The settings before the speed work (the defaults until December 2026), as overrides.
BEFORE = {"epochs": 20, "minibatch": 200, "threads": 2, "time_penalty": 0.0}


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


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--frames", type=int, default=C.TrainConfig().frames, help="frames of the learning check (0: the speed comparison only)")
    p.add_argument("--obstacles", type=int, default=10)
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--seed", type=int, default=1_000_000)
    p.add_argument("--speed-frames", type=int, default=16_000, help="frames of each run of the speed comparison (0: skip it)")
    a = p.parse_args()
    daemon = SpawnedDaemon("--no-state")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            speed = {}
            if a.speed_frames > 0:
                for name, overrides in (("before", BEFORE), ("after", {})):
                    _, speed[name] = timed_run(daemon.endpoint, os.path.join(tmp, f"speed_{name}"), a.speed_frames, a.obstacles, **overrides)
                    print(json.dumps({"bench": "training_speed", "settings": name, **speed[name]}), flush=True)
                print(
                    json.dumps(
                        {
                            "bench": "training_speed_ratio",
                            "speed_after_over_before": round(speed["after"]["frames_per_s"] / max(speed["before"]["frames_per_s"], 1e-9), 2),
                            "update_s_before_over_after": round(speed["before"]["update_s"] / max(speed["after"]["update_s"], 1e-9), 2),
                        }
                    ),
                    flush=True,
                )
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
