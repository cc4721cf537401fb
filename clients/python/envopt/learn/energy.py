"""Energy saving (paper Fig. 4b): SPL against obstacle travel as the speed penalty's weight grows.

    python -m envopt.energy --weights 0,0.03,0.1,0.3,1 --frames 160000 --out docs/energy [--obstacles 14]

For each weight w the online policy is trained with the same seed and settings, the local reward
carrying −w · ‖u_j‖ / u_max (``--energy-saving --speed-penalty w``; w = 0 is the plain policy),
then every policy is evaluated on the same trials. A weight whose run folder already holds a
checkpoint of the requested frames is not trained again, so several processes can train
disjoint weights into one ``--out`` and a last call evaluates them all.

Reported per weight, at each evaluated count: SPL, PCTSpeed, success and obstacle travel, and,
paired on the same trials against w = 0, the SPL and PCTSpeed differences with 95 % intervals.
The weight that halves the travel is the smallest whose mean travel is at most half of w = 0's.
Writes ``energy.json`` (every episode row), ``energy.md`` and ``energy.png`` (SPL against
travel, one point per weight).
"""

import argparse
import json
import os
import sys
import warnings
from collections.abc import Sequence
from typing import Any, TextIO

warnings.filterwarnings("ignore", message=".*PettingZoo.*")

import numpy as np  # noqa: E402

from .. import connection, trials  # noqa: E402
from ..results import Episode, interval, paired, paired_episodes, summarize  # noqa: E402
from . import config as C  # noqa: E402


def folder(out: str, weight: float, seed: int = 0) -> str:
    """The run folder of ``weight`` trained with ``seed``: ``runs/s<seed>/w<weight>``; for seed 0
    a sweep's folder from before the seeds (``runs/w<weight>``) when that is the one there."""
    path = os.path.join(out, "runs", f"s{int(seed)}", f"w{weight:g}")
    old = os.path.join(out, "runs", f"w{weight:g}")
    return old if int(seed) == 0 and not os.path.exists(path) and os.path.exists(os.path.join(old, "checkpoint.pt")) else path


def settings(weight: float, frames: int, seed: int, out: str, base: dict | None = None) -> C.TrainConfig:
    values = {
        "frames": frames,
        "seed": seed,
        "out": folder(out, weight, seed),
        "energy_saving": weight > 0,
        "speed_penalty": float(weight) if weight > 0 else 1.0,
    }
    return C.TrainConfig().update(base or {}, "base settings").update(values, "energy sweep").validate()


def trained(path: str, frames: int) -> bool:
    """True when ``path`` holds a checkpoint of at least ``frames`` frames."""
    if not os.path.exists(path):
        return False
    from .checkpoint import load_checkpoint

    return load_checkpoint(path)["frames"] >= frames


def train(
    weights: Sequence[float], frames: int, seeds: Sequence[int], out: str, endpoint: str, base: dict[str, Any] | None = None, log: TextIO = sys.stderr
) -> None:
    from .train import Trainer

    for seed in seeds:
        for w in weights:
            cfg = settings(w, frames, seed, out, base)
            path = os.path.join(cfg.out, "checkpoint.pt")
            if trained(path, frames):
                print(f"energy: w = {w:g}, seed {seed} already trained ({path})", file=log)
                continue
            print(f"energy: training w = {w:g}, seed {seed} for {frames} frames into {cfg.out}", file=log)
            trainer = Trainer(cfg, endpoint)
            try:
                trainer.train(progress=False)
            finally:
                trainer.close()


Rows = dict[int, dict[int, dict[float, list[Episode]]]]  # {count: {training seed: {weight: episode rows}}}


def evaluate(weights: Sequence[float], counts: Sequence[int], trials: int, seed: int, out: str, endpoint: str, seeds: Sequence[int] = (0,)) -> Rows:
    """{count: {training seed: {weight: episode rows}}}, every policy on the same trials."""
    from .evaluate import LearnedPolicy

    trial_seeds = [seed + t for t in range(trials)]
    rows: Rows = {m: {s: {} for s in seeds} for m in counts}
    for s in seeds:
        for w in weights:
            policy = LearnedPolicy(os.path.join(folder(out, w, s), "checkpoint.pt"))
            for m in counts:
                rows[m][s][w], _ = policy.rollout(m, trial_seeds, endpoint)
    return rows


def analyse_seed(rows: dict[float, list[Episode]]) -> dict:
    """One training seed at one count: the summaries, the paired differences from the smallest
    weight (the reference, 0 when it was run) and the weight that halves the travel."""
    weights = sorted(rows)
    ref = weights[0]
    points = []
    for w in weights:
        d = paired_episodes(rows[w], rows[ref]) or {"spl": paired([], []), "pct_speed": paired([], [])}
        points.append({"weight": w, "summary": summarize(rows[w]), "spl_vs_reference": d["spl"], "pct_speed_vs_reference": d["pct_speed"]})
    half = points[0]["summary"]["obstacle_travel"]["mean"] / 2
    halving = next((p["weight"] for p in points[1:] if p["summary"]["obstacle_travel"]["mean"] <= half), None)
    return {"reference": ref, "points": points, "halving_weight": halving}


# The target: half the travel within this much of w = 0 on SPL and on PCTSpeed.
TOLERANCE = 0.02


def _spread(values: Sequence[float]) -> dict[str, Any]:
    return {"mean": float(np.mean(values)), "std": float(np.std(values)), "per_seed": [float(v) for v in values]}


def analyse(rows: Rows) -> dict:
    """Per count, over the training seeds: each weight's seed-mean travel, SPL, PCTSpeed and
    success (with their spread over the seeds), its paired differences from the reference weight
    per seed and by the seeds' mean; the weight that halves the seed-mean travel, and the
    weight that saves the most travel while both mean differences stay within
    :data:`TOLERANCE` (the best trade-off)."""
    out = {}
    for m, by_seed in rows.items():
        seeds = sorted(by_seed)
        per_seed = {s: analyse_seed(by_seed[s]) for s in seeds}
        ref = per_seed[seeds[0]]["reference"]
        points = []
        for k, w in enumerate(p["weight"] for p in per_seed[seeds[0]]["points"]):
            pts = [per_seed[s]["points"][k] for s in seeds]
            point: dict[str, Any] = {"weight": w, "trials": pts[0]["summary"]["trials"]}
            for key in ("obstacle_travel", "spl", "pct_speed", "success_rate"):
                point[key] = _spread([p["summary"][key]["mean"] for p in pts])
            for key in ("spl", "pct_speed"):
                diffs = [p[f"{key}_vs_reference"] for p in pts]
                point[f"{key}_vs_reference"] = {"mean": float(np.mean([d["mean"] for d in diffs])), "per_seed": diffs}
            points.append(point)
        base = points[0]["obstacle_travel"]["mean"]
        for point in points:
            point["travel_fraction"] = point["obstacle_travel"]["mean"] / base if base > 0 else float("nan")
        halving = next((p["weight"] for p in points[1:] if p["obstacle_travel"]["mean"] <= base / 2), None)
        within = [p for p in points[1:] if min(p["spl_vs_reference"]["mean"], p["pct_speed_vs_reference"]["mean"]) >= -TOLERANCE]
        best = min(within, key=lambda p: p["obstacle_travel"]["mean"])["weight"] if within else None
        out[m] = {"reference": ref, "seeds": seeds, "points": points, "halving_weight": halving, "best_within_tolerance": best}
    return out


def _by_seed(d: dict) -> str:
    return " / ".join(interval(x) for x in d["per_seed"]) + f" (mean {d['mean']:+.3f})"


def about(seeds: Sequence[int], frames: int, trials_per_count: int, eval_seed: int) -> str:
    """The line above the table: the training seeds and frames, and which trials (split and seeds)."""
    return (
        f"Energy sweep: training seed(s) {', '.join(map(str, seeds))}, {frames} frames per weight; "
        f"{trials_per_count} trials per count, {trials.describe(eval_seed, trials_per_count)}, every weight on the same trials.\n"
    )


def table(analysis: dict, header: str = "") -> str:
    """The sweep's markdown table and verdicts, under ``header`` (:func:`about`'s line)."""
    lines = [
        *([header] if header else []),
        "| obstacles | weight | obstacle travel (m) | of w = ref | SPL | PCTSpeed | success | Δ SPL vs w = ref, per seed [95 % CI] | Δ PCTSpeed vs w = ref, per seed [95 % CI] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for m, a in analysis.items():
        for p in a["points"]:
            lines.append(
                f"| {m} | {p['weight']:g} | {p['obstacle_travel']['mean']:.1f} ± {p['obstacle_travel']['std']:.1f} | {p['travel_fraction']:.2f} "
                f"| {p['spl']['mean']:.3f} ± {p['spl']['std']:.3f} | {p['pct_speed']['mean']:.3f} ± {p['pct_speed']['std']:.3f} "
                f"| {p['success_rate']['mean']:.2f} | {_by_seed(p['spl_vs_reference'])} | {_by_seed(p['pct_speed_vs_reference'])} |"
            )
    seeds = next(iter(analysis.values()))["seeds"] if analysis else []
    lines.append(
        f"\nMeans ± std over the {len(seeds)} training seed(s) {', '.join(map(str, seeds))}; the intervals are each seed's, paired on the same trials."
    )
    for m, a in analysis.items():
        ref = a["points"][0]["obstacle_travel"]["mean"]
        w = a["halving_weight"]
        if w is None:
            lines.append(f"\n{m} obstacles: no weight halved the travel of w = {a['reference']:g} ({ref:.1f} m) by the seeds' mean.")
        else:
            p = next(p for p in a["points"] if p["weight"] == w)
            ok = min(p["spl_vs_reference"]["mean"], p["pct_speed_vs_reference"]["mean"]) >= -TOLERANCE
            lines.append(
                f"\n{m} obstacles: w = {w:g} is the smallest weight that halves the travel "
                f"({p['obstacle_travel']['mean']:.1f} m against {ref:.1f} m) by the seeds' mean; its cost, paired, by the seeds' mean: "
                f"SPL {p['spl_vs_reference']['mean']:+.3f}, PCTSpeed {p['pct_speed_vs_reference']['mean']:+.3f}: "
                + (f"within {TOLERANCE} on both." if ok else f"not within {TOLERANCE} on both.")
            )
        b = a["best_within_tolerance"]
        if b is None:
            lines.append(f"No weight stays within {TOLERANCE} of w = {a['reference']:g} on both metrics by the seeds' mean.")
        else:
            p = next(p for p in a["points"] if p["weight"] == b)
            lines.append(
                f"Best trade-off within {TOLERANCE} on both metrics: w = {b:g}, {p['travel_fraction']:.2f} of the travel "
                f"(SPL {p['spl_vs_reference']['mean']:+.3f}, PCTSpeed {p['pct_speed_vs_reference']['mean']:+.3f})."
            )
    return "\n".join(lines)


def figure(analysis: dict, path: str) -> bool:
    """Travel against SPL and against PCTSpeed, one point per weight and one line per count;
    the bars are the std over the training seeds, both ways."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.9))
    for ax, key, label in ((axes[0], "spl", "SPL"), (axes[1], "pct_speed", "PCTSpeed")):
        for m, a in analysis.items():
            x = [p["obstacle_travel"]["mean"] for p in a["points"]]
            y = [p[key]["mean"] for p in a["points"]]
            ax.errorbar(
                x,
                y,
                xerr=[p["obstacle_travel"]["std"] for p in a["points"]],
                yerr=[p[key]["std"] for p in a["points"]],
                marker="o",
                capsize=3,
                label=f"{m} obstacles",
            )
            for p, xi, yi in zip(a["points"], x, y, strict=True):
                ax.annotate(f"w={p['weight']:g}", (xi, yi), textcoords="offset points", xytext=(4, 4), fontsize=7)
        ax.set_xlabel("obstacle travel per episode (m)")
        ax.set_ylabel(f"{label} (mean ± std over seeds)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m envopt.energy", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--weights", default="0,0.03,0.1,0.3,1", help="speed-penalty weights, comma-separated (0: the plain policy)")
    p.add_argument("--frames", type=int, default=160_000, help="training frames per weight")
    p.add_argument("--seeds", default="0", help="training seeds, comma-separated (each trains every weight; default 0)")
    p.add_argument("--obstacles", default="14", help="counts to evaluate: N, N-M or N,M,... (default: 14, the paper's Fig. 4b)")
    p.add_argument("--trials", type=int, default=20)
    trials.add_arguments(p, "--eval-seed")
    p.add_argument("--config", help="TOML file of base training settings (as envopt.train's)")
    p.add_argument("--train-only", action="store_true", help="train the weights, evaluate nothing")
    p.add_argument("--out", default="runs/energy_sweep")
    connection.add_arguments(p, namespace=False, spawn_daemon=True, spawn_help=None)
    a = p.parse_args(argv)
    from .evaluate import parse_counts

    try:
        weights = sorted({float(w) for w in a.weights.split(",") if w.strip()})
        if not weights or min(weights) < 0:
            raise ValueError(f"--weights: expected non-negative numbers, got {a.weights!r}")
        counts = parse_counts(a.obstacles)
        seeds = sorted({int(s) for s in a.seeds.split(",") if s.strip()})
        if not seeds or min(seeds) < 0:
            raise ValueError(f"--seeds: expected non-negative integers, got {a.seeds!r}")
        if a.frames < 1 or a.trials < 1:
            raise ValueError("--frames and --trials must be positive")
        base = C.read_file(a.config) if a.config else {}
        settings(weights[0], a.frames, seeds[0], a.out, base)  # refuses bad settings before any training
        a.eval_seed = trials.resolve(a.split, a.eval_seed)
    except (ValueError, OSError) as e:  # a bad --seeds entry too (int())
        print(f"envopt.energy: {e}", file=sys.stderr)
        return 2
    conn = connection.connect(a, "envopt.energy")
    if conn is None:
        return 2
    endpoint = conn.endpoint
    try:
        train(weights, a.frames, seeds, a.out, endpoint, base)
        if a.train_only:
            return 0
        rows = evaluate(weights, counts, a.trials, a.eval_seed, a.out, endpoint, seeds)
    finally:
        conn.close()
    analysis = analyse(rows)
    os.makedirs(a.out, exist_ok=True)
    md = table(analysis, about(seeds, a.frames, a.trials, a.eval_seed))
    print(md)
    meta = {
        "weights": weights,
        "frames": a.frames,
        "seeds": seeds,
        "trials": a.trials,
        "eval_seed": a.eval_seed,
        "split": trials.split_of(a.eval_seed, a.trials),
        "base_settings": base,
    }
    with open(os.path.join(a.out, "energy.json"), "w") as fh:
        episodes = {m: {s: {f"{w:g}": eps for w, eps in r.items()} for s, r in by_seed.items()} for m, by_seed in rows.items()}
        json.dump({**meta, "analysis": analysis, "episodes": episodes}, fh, indent=1)
    with open(os.path.join(a.out, "energy.md"), "w") as fh:
        fh.write(md + "\n")
    if figure(analysis, os.path.join(a.out, "energy.png")):
        print(f"wrote {os.path.join(a.out, 'energy.png')}")
    return 0


if __name__ == "__main__":
    from ..cpu import reexec_pinned

    reexec_pinned("python -m envopt.energy")
    sys.exit(main())
