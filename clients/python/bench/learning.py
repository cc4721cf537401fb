"""Does it learn? Trains the online GNN policy for a frame budget against a private daemon, then
evaluates, in the same run, the trained policy, the untrained initial policy (same seed), and
the daemon's `none` and `heuristic` controllers on the same 20 trials. Prints one JSON object
per measurement and a summary with ratios; exits 1 when the trained policy does not beat both
the initial policy and `none` on mean SPL.

python clients/python/bench/learning.py [--frames 60000] [--obstacles 10] [--trials 20]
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


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--frames", type=int, default=C.TrainConfig().frames)
    p.add_argument("--obstacles", type=int, default=10)
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--seed", type=int, default=1_000_000)
    a = p.parse_args()
    daemon = SpawnedDaemon("--no-state")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            cfg = C.TrainConfig(frames=a.frames, obstacles=a.obstacles, out=os.path.join(tmp, "run")).validate()
            trainer = Trainer(cfg, daemon.endpoint)
            try:
                initial = os.path.join(tmp, "initial.pt")
                trainer.save(initial)
                t0 = time.perf_counter()
                rows = trainer.train(progress=False)
                seconds = time.perf_counter() - t0
            finally:
                trainer.close()
            collect = sum(r["collect_s"] for r in rows)
            update = sum(r["train_s"] for r in rows)
            print(
                json.dumps(
                    {
                        "bench": "training",
                        "frames": trainer.frames,
                        "iterations": len(rows),
                        "seconds": round(seconds, 1),
                        "frames_per_s": round(trainer.frames / seconds, 1),
                        "collect_s": round(collect, 1),
                        "update_s": round(update, 1),
                    }
                ),
                flush=True,
            )
            seeds = [a.seed + t for t in range(a.trials)]
            spl = {}
            for name, path in (("learned", os.path.join(cfg.out, "checkpoint.pt")), ("initial", initial)):
                eps, _ = E.LearnedPolicy(path).rollout(a.obstacles, seeds, daemon.endpoint)
                spl[name] = E.summarize(eps)["spl"]
            for c in ("none", "heuristic"):
                spl[c] = E.summarize(E.run_controller(c, "online", a.obstacles, a.trials, a.seed))["spl"]
            for name, s in spl.items():
                print(
                    json.dumps(
                        {
                            "bench": "evaluation",
                            "method": name,
                            "obstacles": a.obstacles,
                            "trials": a.trials,
                            "spl_mean": round(s["mean"], 4),
                            "spl_std": round(s["std"], 4),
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
