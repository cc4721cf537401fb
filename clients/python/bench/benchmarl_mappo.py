"""A BenchMARL MAPPO run on an envopt task, with BenchMARL's CSV logger; writes the per-iteration
curve as one CSV (and a PNG with --png). Needs BenchMARL: scripts/benchmarl_overlay.sh lays it
over .venv, then

    PYTHONPATH=target/benchmarl-overlay ENVOPT_BIN=target/release/envopt .venv/bin/python clients/python/bench/benchmarl_mappo.py \
        --spawn --frames 60000 --csv docs/benchmarl/mappo_online.csv

(docs/benchmarl/ holds such a curve, made in a separate venv with torch 2.10: see its README.)

(--png needs matplotlib: the main venv draws it from the CSV with --plot-only). The last line
printed is a JSON summary: frames, iterations, wall time, first and last rewards.
"""

import argparse
import csv
import json
import math
import pathlib
import sys
import tempfile
import time
import warnings

# The curve's columns: BenchMARL's CSV logger's scalars (scalars/<name>.csv), by iteration.
COLUMNS = {
    "frames": "counters_total_frames",
    "episode_reward_mean": "collection_reward_episode_reward_mean",
    "reward_mean": "collection_reward_reward_mean",
    "loss_objective": "train_agents_loss_objective",
    "loss_critic": "train_agents_loss_critic",
    "loss_entropy": "train_agents_loss_entropy",
    "iteration_time_s": "timers_iteration_time",
}


def parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", choices=["online", "offline"], default="online")
    p.add_argument("--frames", type=int, default=60_000, help="total frames (world-steps: env steps x worlds)")
    p.add_argument("--frames-per-batch", type=int, default=6_000)
    p.add_argument("--envs", type=int, default=10, help="worlds per env (on_policy_n_envs_per_worker)")
    p.add_argument("--minibatch", type=int, default=400)
    p.add_argument("--minibatch-iters", type=int, default=45)
    p.add_argument("--obstacles", type=int, default=None, help="overrides the task YAML's obstacles")
    p.add_argument("--max-steps", type=int, default=None, help="online: overrides the task YAML's max_steps")
    p.add_argument("--lr", type=float, default=None, help="overrides BenchMARL's base_experiment lr")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--spawn", action="store_true", help="a private daemon per env (ENVOPT_BIN or the wheel's), else --endpoint")
    p.add_argument("--endpoint", default=None, help="overrides the task YAML's endpoint")
    p.add_argument("--out", default=None, help="BenchMARL's experiment folder (default: a temporary one)")
    p.add_argument("--csv", default=None, help="write the per-iteration curve here")
    p.add_argument("--png", default=None, help="draw the curve here (matplotlib)")
    p.add_argument("--plot-only", action="store_true", help="draw --png from an existing --csv, no run")
    return p.parse_args(argv)


def read_scalars(folder: pathlib.Path) -> dict[str, dict[int, float]]:
    """Every scalars/<name>.csv under ``folder`` (torchrl's CSVLogger: ``step,value`` lines)."""
    out = {}
    for f in folder.rglob("scalars/*.csv"):
        rows = {}
        for line in f.read_text().splitlines():
            step, value = line.split(",")[:2]
            rows[int(float(step))] = float(value)
        out[f.stem] = rows
    return out


def curve(scalars: dict[str, dict[int, float]]) -> list[dict]:
    missing = [name for name in COLUMNS.values() if name not in scalars]
    if missing:
        raise SystemExit(f"benchmarl_mappo: the CSV logger wrote no {missing} (have {sorted(scalars)})")
    steps = sorted(scalars[COLUMNS["frames"]])
    return [{"iteration": s, **{col: scalars[name].get(s, math.nan) for col, name in COLUMNS.items()}} for s in steps]


def write_csv(rows, path):
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: (int(v) if k in ("iteration", "frames") else f"{v:.6g}") for k, v in r.items()})


def plot(csv_path, png_path, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(open(csv_path)))
    frames = [int(r["frames"]) for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    axes[0].plot(frames, [float(r["episode_reward_mean"]) for r in rows], marker="o", ms=3)
    axes[0].set_title("episode reward (mean over finished episodes)")
    axes[1].plot(frames, [float(r["reward_mean"]) for r in rows], marker="o", ms=3, color="tab:orange")
    axes[1].set_title("reward per step (mean over the batch)")
    for ax in axes:
        ax.set_xlabel("frames (world-steps)")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    pathlib.Path(png_path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png_path, dpi=110)


def run(args) -> dict:
    import torch

    torch.set_num_threads(args.threads)
    warnings.filterwarnings("ignore", message=".*No episode terminated.*")
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from envopt.benchmarl import EnvOptTask

    task = getattr(EnvOptTask, args.task.upper()).get_from_yaml()
    task.config["spawn_daemon"] = bool(args.spawn)
    for key, value in (("endpoint", args.endpoint), ("obstacles", args.obstacles), ("max_steps", args.max_steps)):
        if value is not None:
            task.config[key] = value
    config = ExperimentConfig.get_from_yaml()
    config.max_n_frames = args.frames
    config.on_policy_collected_frames_per_batch = args.frames_per_batch
    config.on_policy_n_envs_per_worker = args.envs
    config.on_policy_minibatch_size = args.minibatch
    config.on_policy_n_minibatch_iters = args.minibatch_iters
    if args.lr is not None:
        config.lr = args.lr
    config.sampling_device = config.train_device = config.buffer_device = "cpu"
    config.evaluation = False
    config.render = False
    config.evaluation_episodes = 1  # BenchMARL builds its test env anyway: one world
    config.loggers = ["csv"]
    config.create_json = False
    config.checkpoint_interval = 0
    config.checkpoint_at_end = False
    out = pathlib.Path(args.out or tempfile.mkdtemp(prefix="benchmarl-mappo-"))
    out.mkdir(parents=True, exist_ok=True)
    config.save_folder = str(out)
    experiment = Experiment(
        task=task,
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=args.seed,
        config=config,
    )
    t0 = time.perf_counter()
    experiment.run()
    wall = time.perf_counter() - t0
    rows = curve(read_scalars(pathlib.Path(experiment.folder_name)))
    if args.csv:
        write_csv(rows, args.csv)
    finite = [r for r in rows if math.isfinite(r["episode_reward_mean"])]
    return {
        "task": args.task,
        "frames": int(rows[-1]["frames"]),
        "iterations": len(rows),
        "wall_s": round(wall, 1),
        "first_episode_reward_mean": finite[0]["episode_reward_mean"] if finite else None,
        "last_episode_reward_mean": finite[-1]["episode_reward_mean"] if finite else None,
        "first_reward_mean": rows[0]["reward_mean"],
        "last_reward_mean": rows[-1]["reward_mean"],
        "rows": rows,
        "folder": str(experiment.folder_name),
    }


def main(argv=None):
    args = parse(argv)
    if args.plot_only:
        if not (args.csv and args.png):
            raise SystemExit("--plot-only needs --csv and --png")
        plot(args.csv, args.png, f"BenchMARL MAPPO on envopt's {args.task} task")
        return
    summary = run(args)
    if args.png and args.csv:
        plot(args.csv, args.png, f"BenchMARL MAPPO on envopt's {args.task} task")
    rows = summary.pop("rows")
    for r in rows:
        print(" ".join(f"{k} {v:.6g}" if isinstance(v, float) else f"{k} {v}" for k, v in r.items()), flush=True)
    print(json.dumps(summary), flush=True)


if __name__ == "__main__":
    sys.exit(main())
