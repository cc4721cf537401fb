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

from .. import connection, trials  # noqa: E402
from ..results import Episode, interval, paired, paired_episodes, summarize  # noqa: E402
from . import config as C  # noqa: E402


def folder(out: str, weight: float) -> str:
    return os.path.join(out, "runs", f"w{weight:g}")


def settings(weight: float, frames: int, seed: int, out: str, base: dict | None = None) -> C.TrainConfig:
    values = {"frames": frames, "seed": seed, "out": folder(out, weight), "energy_saving": weight > 0, "speed_penalty": float(weight) if weight > 0 else 1.0}
    return C.TrainConfig().update(base or {}, "base settings").update(values, "energy sweep").validate()


def trained(path: str, frames: int) -> bool:
    """True when ``path`` holds a checkpoint of at least ``frames`` frames."""
    if not os.path.exists(path):
        return False
    from .checkpoint import load_checkpoint

    return load_checkpoint(path)["frames"] >= frames


def train(weights: Sequence[float], frames: int, seed: int, out: str, endpoint: str, base: dict[str, Any] | None = None, log: TextIO = sys.stderr) -> None:
    from .train import Trainer

    for w in weights:
        cfg = settings(w, frames, seed, out, base)
        path = os.path.join(cfg.out, "checkpoint.pt")
        if trained(path, frames):
            print(f"energy: w = {w:g} already trained ({path})", file=log)
            continue
        print(f"energy: training w = {w:g} for {frames} frames into {cfg.out}", file=log)
        trainer = Trainer(cfg, endpoint)
        try:
            trainer.train(progress=False)
        finally:
            trainer.close()


def evaluate(weights: Sequence[float], counts: Sequence[int], trials: int, seed: int, out: str, endpoint: str) -> dict[int, dict[float, list[Episode]]]:
    """{count: {weight: episode rows}} on the same trials."""
    from .evaluate import LearnedPolicy

    seeds = [seed + t for t in range(trials)]
    rows: dict[int, dict[float, list[Episode]]] = {m: {} for m in counts}
    for w in weights:
        policy = LearnedPolicy(os.path.join(folder(out, w), "checkpoint.pt"))
        for m in counts:
            rows[m][w], _ = policy.rollout(m, seeds, endpoint)
    return rows


def analyse(rows: dict) -> dict:
    """Per count: the summaries, the paired differences from the smallest weight (the
    reference, 0 when it was run) and the weight that halves the travel."""
    out = {}
    for m, by_weight in rows.items():
        weights = sorted(by_weight)
        ref = weights[0]
        points = []
        for w in weights:
            d = paired_episodes(by_weight[w], by_weight[ref]) or {"spl": paired([], []), "pct_speed": paired([], [])}
            points.append({"weight": w, "summary": summarize(by_weight[w]), "spl_vs_reference": d["spl"], "pct_speed_vs_reference": d["pct_speed"]})
        half = points[0]["summary"]["obstacle_travel"]["mean"] / 2
        halving = next((p["weight"] for p in points[1:] if p["summary"]["obstacle_travel"]["mean"] <= half), None)
        out[m] = {"reference": ref, "points": points, "halving_weight": halving}
    return out


def table(analysis: dict) -> str:
    lines = [
        "| obstacles | weight | SPL | PCTSpeed | success | obstacle travel (m) | Δ SPL vs w = ref [95 % CI] | Δ PCTSpeed vs w = ref [95 % CI] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m, a in analysis.items():
        for p in a["points"]:
            s = p["summary"]
            lines.append(
                f"| {m} | {p['weight']:g} | {s['spl']['mean']:.3f} ± {s['spl']['std']:.3f} | {s['pct_speed']['mean']:.3f} ± {s['pct_speed']['std']:.3f} "
                f"| {s['success_rate']['mean']:.2f} | {s['obstacle_travel']['mean']:.1f} | {interval(p['spl_vs_reference'])} | {interval(p['pct_speed_vs_reference'])} |"
            )
    for m, a in analysis.items():
        w = a["halving_weight"]
        if w is None:
            lines.append(f"\n{m} obstacles: no weight halved the travel of w = {a['reference']:g}.")
        else:
            p = next(p for p in a["points"] if p["weight"] == w)
            ref = a["points"][0]["summary"]["obstacle_travel"]["mean"]
            lines.append(
                f"\n{m} obstacles: w = {w:g} is the smallest weight that halves the travel "
                f"({p['summary']['obstacle_travel']['mean']:.1f} m against {ref:.1f} m); its SPL cost, paired: {interval(p['spl_vs_reference'])}, "
                f"PCTSpeed {interval(p['pct_speed_vs_reference'])}."
            )
    return "\n".join(lines)


def figure(analysis: dict, path: str) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    for m, a in analysis.items():
        x = [p["summary"]["obstacle_travel"]["mean"] for p in a["points"]]
        y = [p["summary"]["spl"]["mean"] for p in a["points"]]
        e = [p["summary"]["spl"]["std"] / max(p["summary"]["trials"], 1) ** 0.5 for p in a["points"]]
        ax.errorbar(x, y, yerr=e, marker="o", capsize=3, label=f"{m} obstacles")
        for p, xi, yi in zip(a["points"], x, y, strict=True):
            ax.annotate(f"w={p['weight']:g}", (xi, yi), textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax.set_xlabel("obstacle travel per episode (m)")
    ax.set_ylabel("SPL (mean ± s.e.)")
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
    p.add_argument("--seed", type=int, default=0, help="training seed (the same for every weight)")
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
        if a.frames < 1 or a.trials < 1:
            raise ValueError("--frames and --trials must be positive")
        base = C.read_file(a.config) if a.config else {}
        settings(weights[0], a.frames, a.seed, a.out, base)  # refuses bad settings before any training
        a.eval_seed = trials.resolve(a.split, a.eval_seed)
    except (ValueError, OSError) as e:
        print(f"envopt.energy: {e}", file=sys.stderr)
        return 2
    conn = connection.connect(a, "envopt.energy")
    if conn is None:
        return 2
    endpoint = conn.endpoint
    try:
        train(weights, a.frames, a.seed, a.out, endpoint, base)
        if a.train_only:
            return 0
        rows = evaluate(weights, counts, a.trials, a.eval_seed, a.out, endpoint)
    finally:
        conn.close()
    analysis = analyse(rows)
    os.makedirs(a.out, exist_ok=True)
    md = table(analysis)
    print(md)
    meta = {
        "weights": weights,
        "frames": a.frames,
        "seed": a.seed,
        "trials": a.trials,
        "eval_seed": a.eval_seed,
        "split": trials.split_of(a.eval_seed, a.trials),
        "base_settings": base,
    }
    with open(os.path.join(a.out, "energy.json"), "w") as fh:
        json.dump({**meta, "analysis": analysis, "episodes": {m: {f"{w:g}": eps for w, eps in r.items()} for m, r in rows.items()}}, fh, indent=1)
    with open(os.path.join(a.out, "energy.md"), "w") as fh:
        fh.write(md + "\n")
    if figure(analysis, os.path.join(a.out, "energy.png")):
        print(f"wrote {os.path.join(a.out, 'energy.png')}")
    return 0


if __name__ == "__main__":
    from ..cpu import reexec_pinned

    reexec_pinned("python -m envopt.energy")
    sys.exit(main())
