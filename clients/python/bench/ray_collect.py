"""Training frames/s on a simulated Ray cluster against ``envopt.train`` without Ray, in one run.

Starts ``ray.cluster_utils.Cluster`` with ``--nodes`` nodes of one CPU each (on this machine),
then trains the same settings three ways, in turn, for ``--frames`` frames each: without Ray
(one env, the learner's own daemon), and on the cluster with 1 and with 2 collectors (each
collector a Ray actor with its own daemon). Prints one JSON line per way: frames/s, and per
iteration the medians of the time to collect a batch and of the PPO update; then a summary line
with the Ray overhead per batch (1 collector's collection time minus the local one's, for the
same frames) and the speedup of 2 collectors over 1.

    ENVOPT_BIN=target/release/envopt python clients/python/bench/ray_collect.py [--frames 6400] [--worlds 8] [--steps 50]
"""

import argparse
import json
import os
import statistics
import sys
import tempfile
import time

import ray
from ray.cluster_utils import Cluster

from envopt.learn import config as C
from envopt.learn.distributed import RaySettings
from envopt.learn.train import Trainer


def run(config: C.TrainConfig, ray_settings: RaySettings | None) -> dict:
    t0 = time.perf_counter()
    trainer = Trainer(config, spawn_daemon=ray_settings is None, ray=ray_settings)
    setup_s = time.perf_counter() - t0
    try:
        rows = trainer.train(progress=False)
    finally:
        trainer.close()
    later = rows[1:] or rows  # the first batch starts the collectors: counted apart
    frames = sum(int(r["frames"]) for r in later[-1:]) - (int(rows[0]["frames"]) if len(rows) > 1 else 0)
    seconds = sum(float(r["collect_s"]) + float(r["train_s"]) for r in later)
    return {
        "collectors": 0 if ray_settings is None else ray_settings.collectors,
        "frames": frames,
        "frames_per_s": frames / max(seconds, 1e-9),
        "collect_s_p50": statistics.median(float(r["collect_s"]) for r in later),
        "train_s_p50": statistics.median(float(r["train_s"]) for r in later),
        "setup_s": setup_s,
        "first_batch_s": float(rows[0]["collect_s"]),
        "nodes": None if ray_settings is None else int(rows[-1]["nodes"]),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=6400, help="frames per way (after the first batch)")
    p.add_argument("--worlds", type=int, default=8, help="worlds per env (per collector on Ray)")
    p.add_argument("--steps", type=int, default=50, help="steps per world in a batch")
    p.add_argument("--nodes", type=int, default=2)
    a = p.parse_args()
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    for _ in range(a.nodes - 1):
        cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes(timeout=60)
    ray.init(address=cluster.address, log_to_driver=False)
    results = []
    try:
        with tempfile.TemporaryDirectory() as out:
            for collectors in (0, 1, 2):
                per_batch = max(collectors, 1) * a.worlds * a.steps
                config = C.TrainConfig(worlds=a.worlds, steps_per_batch=a.steps, frames=a.frames + per_batch, out=os.path.join(out, str(collectors))).validate()
                r = run(config, None if collectors == 0 else RaySettings(cluster.address, collectors))
                results.append(r)
                print(json.dumps({"bench": "ray_collect", **{k: round(v, 4) if isinstance(v, float) else v for k, v in r.items()}}), flush=True)
    finally:
        ray.shutdown()
        cluster.shutdown()
    local, one, two = results
    summary = {
        "bench": "ray_collect_summary",
        "ray_overhead_per_batch_s": round(one["collect_s_p50"] - local["collect_s_p50"], 4),
        "ray_1_vs_local": round(one["frames_per_s"] / local["frames_per_s"], 3),
        "ray_2_vs_1": round(two["frames_per_s"] / one["frames_per_s"], 3),
        "cores": os.cpu_count(),
    }
    print(json.dumps(summary), flush=True)


if __name__ == "__main__":
    sys.exit(main())
