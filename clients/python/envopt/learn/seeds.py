"""Headline numbers over several training seeds, from one ``envopt.evaluate`` folder per seed.

    python -m envopt.seeds runs/eval_s0 runs/eval_s1 runs/eval_s2 --out docs/results_online.md [--copy-to docs/results_online]

Every evaluation must have run the same trials (seed and count); the baselines are then the same
episodes in each, and the learned policy differs by training seed only. Written:

- per count, each baseline's means and the learned policy's mean ± std *across the training
  seeds* (of each seed's mean over the trials), for SPL, PCTSpeed, success, collisions, stopped
  obstacle moves and obstacle travel;
- per count and baseline, the paired differences learned − baseline on the same trials, for each
  seed (mean and 95 % t interval) and their mean ± std across the seeds;
- per count, issue 25's target (:func:`target`): online, above ``heuristic_paper`` and not
  below ``heuristic``; offline, at least ``heuristic_corridor``; met or not;
- with ``--copy-to``, each seed's own table (its ``results.md``) beside it.
"""

import argparse
import json
import os
import shutil
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import trials
from ..results import KEYS, paired_results

LABELS = {
    "spl": "SPL",
    "pct_speed": "PCTSpeed",
    "success_rate": "success",
    "collisions": "collisions",
    "stopped_moves": "stopped moves",
    "obstacle_travel": "obstacle travel (m)",
}


def load(folders: Sequence[str]) -> list[dict[str, Any]]:
    runs = []
    for f in folders:
        path = os.path.join(f, "results.json")
        with open(path) as fh:
            data = json.load(fh)
        if "episodes" not in data:
            raise ValueError(f"{path} holds no episode rows (written by an older envopt.evaluate)")
        data["folder"] = f
        runs.append(data)
    if not runs:
        raise ValueError("no evaluations given")
    first = runs[0]
    for r in runs[1:]:
        if (r["seed"], r["trials"], sorted(r["episodes"])) != (first["seed"], first["trials"], sorted(first["episodes"])):
            raise ValueError(f"{r['folder']} ran other trials than {first['folder']} (seed, trials or counts differ)")
    return runs


def training_seed(run: dict) -> str:
    """The training seed of the evaluated checkpoint (from the run folder's config.json) or policy
    file (from its metadata), or the folder's name when neither can be read."""
    ckpt = run.get("checkpoint") or ""
    try:
        with open(os.path.join(os.path.dirname(ckpt), "config.json")) as fh:
            return str(json.load(fh)["seed"])
    except (OSError, KeyError, ValueError):
        pass
    if run.get("policy"):
        from ..policy import load_policy

        try:
            return str(load_policy(run["policy"]).meta["config"]["seed"])
        except (OSError, KeyError, TypeError, ValueError):
            pass
    return os.path.basename(os.path.normpath(run["folder"]))


def _means(rows: Sequence[dict[str, float]]) -> dict[str, float]:
    return {k: float(np.mean([e[k] for e in rows])) for k in KEYS}


def aggregate(runs: list[dict]) -> dict:
    """{count: {"baselines": {name: means}, "learned": {key: (mean, std, per-seed means)},
    "paired": {name: {"spl"|"pct_speed": {"per_seed": [...], "mean", "std"}}}}}."""
    out = {}
    for m in sorted(runs[0]["episodes"], key=int):
        first = runs[0]["episodes"][m]
        baselines = {name: _means(rows) for name, rows in first.items() if name != "learned"}
        per_seed = [_means(r["episodes"][m]["learned"]) for r in runs]
        learned = {k: (float(np.mean([s[k] for s in per_seed])), float(np.std([s[k] for s in per_seed])), [s[k] for s in per_seed]) for k in KEYS}
        diffs = [paired_results({m: r["episodes"][m]})[m] for r in runs]
        pairs = {}
        for name in baselines:
            pairs[name] = {}
            for key in ("spl", "pct_speed"):
                ds = [d[name][key] for d in diffs]
                pairs[name][key] = {"per_seed": ds, "mean": float(np.mean([d["mean"] for d in ds])), "std": float(np.std([d["mean"] for d in ds]))}
            pairs[name]["success"] = [d[name]["success"] for d in diffs]
        out[int(m)] = {"baselines": baselines, "learned": learned, "paired": pairs}
    return out


def markdown(agg: dict, runs: list[dict]) -> str:
    seeds = [training_seed(r) for r in runs]
    n = len(runs)
    lines = [
        f"Trained with {n} seeds ({', '.join(seeds)}); evaluated on the same {runs[0]['trials']} trials per count "
        f"({trials.describe(runs[0]['seed'], runs[0]['trials'])}). The learned row is the mean ± std across the training seeds "
        "of each seed's mean over the trials; the baselines do not depend on the training seed.",
        "",
        "| obstacles | method | " + " | ".join(LABELS[k] for k in KEYS) + " |",
        "|---|---|" + "---|" * len(KEYS),
    ]
    for m, a in agg.items():
        for name, means in a["baselines"].items():
            lines.append(f"| {m} | {name} | " + " | ".join(_fmt(k, means[k]) for k in KEYS) + " |")
        lines.append(f"| {m} | **learned** | " + " | ".join(_fmt(k, a["learned"][k][0]) + f" ± {_fmt(k, a['learned'][k][1])}" for k in KEYS) + " |")
    lines += [
        "",
        "Paired on the same trials, learned − method: per training seed the mean difference with its 95 % t interval over the trials; "
        "then the mean ± std of the seeds' differences.",
        "",
        "| obstacles | method | "
        + " | ".join(f"Δ SPL, seed {s}" for s in seeds)
        + " | Δ SPL over seeds | "
        + " | ".join(f"Δ PCTSpeed, seed {s}" for s in seeds)
        + " | Δ PCTSpeed over seeds | success, learned per seed / method |",
        "|---|---|" + "---|" * (2 * n + 3),
    ]
    for m, a in agg.items():
        for name, p in a["paired"].items():
            cells = []
            for key in ("spl", "pct_speed"):
                cells += [f"{d['mean']:+.3f} [{d['low']:+.3f}, {d['high']:+.3f}]" for d in p[key]["per_seed"]]
                cells.append(f"{p[key]['mean']:+.3f} ± {p[key]['std']:.3f}")
            success = " ".join(f"{s[0]:.2f}" for s in p["success"]) + f" / {p['success'][0][1]:.2f}"
            lines.append(f"| {m} | {name} | " + " | ".join(cells) + f" | {success} |")
    lines += ["", *verdict(agg)]
    goal = target(agg)
    if goal:
        lines += ["", *goal]
    return "\n".join(lines)


# The baselines the targets name: online heuristic and heuristic_paper, offline heuristic_corridor.
VERDICT_AGAINST = ("heuristic", "heuristic_paper", "heuristic_corridor")


def verdict(agg: dict, against: Sequence[str] = VERDICT_AGAINST) -> list[str]:
    """One line per count and baseline of ``against`` in the table: is the learned policy at
    least as good on SPL and PCTSpeed, by the mean over the seeds, and in how many seeds the
    interval lies above 0 and below 0."""
    out = []
    for m, a in agg.items():
        for name in against:
            p = a["paired"].get(name)
            if p is None:
                continue
            parts = []
            for key, label in (("spl", "SPL"), ("pct_speed", "PCTSpeed")):
                above = sum(d["low"] > 0 for d in p[key]["per_seed"])
                below = sum(d["high"] < 0 for d in p[key]["per_seed"])
                sign = "≥" if p[key]["mean"] >= 0 else "<"
                parts.append(
                    f"{label} {sign} {name} by the seeds' mean ({p[key]['mean']:+.3f}); interval above 0 in {above}, below 0 in {below} of {len(p[key]['per_seed'])} seeds"
                )
            out.append(f"- {m} obstacles: " + "; ".join(parts) + ".")
    return out


# Issue 25's targets. Online: above heuristic_paper on SPL and PCTSpeed (the seeds' mean Δ > 0 and
# no seed's 95 % interval below 0) and not below heuristic (the seeds' mean Δ >= -SLACK on each).
# Offline: at least heuristic_corridor by the seeds' mean on both.
SLACK = 0.005
METRICS = (("spl", "SPL"), ("pct_speed", "PCTSpeed"))


def _above(p: dict) -> bool:
    return p["mean"] > 0 and not any(d["high"] < 0 for d in p["per_seed"])


def target(agg: dict) -> list[str]:
    """The target's table, one row per count, and which counts meet it; empty when the
    evaluations hold neither pair of baselines the targets name."""
    counts = list(agg.items())
    if not counts:
        return []
    names = set(counts[0][1]["paired"])
    if "heuristic_corridor" in names:
        rule = "at least `heuristic_corridor` on SPL and on PCTSpeed by the seeds' mean"
        columns = [("heuristic_corridor", key, label, lambda p: p["mean"] >= 0) for key, label in METRICS]
    elif {"heuristic", "heuristic_paper"} <= names:
        rule = (
            "above `heuristic_paper` on SPL and on PCTSpeed (the seeds' mean Δ > 0 and no seed's interval below 0) "
            f"and not below `heuristic` (the seeds' mean Δ ≥ −{SLACK} on each)"
        )
        columns = [("heuristic_paper", key, label, _above) for key, label in METRICS]
        columns += [("heuristic", key, label, lambda p: p["mean"] >= -SLACK) for key, label in METRICS]
    else:
        return []
    lines = [
        f"Target (issue 25): learned {rule}.",
        "",
        "| obstacles | " + " | ".join(f"Δ {label} vs {name}" for name, _, label, _ in columns) + " | met |",
        "|---|" + "---|" * (len(columns) + 1),
    ]
    met = []
    for m, a in counts:
        cells, ok = [], True
        for name, key, _, rule_holds in columns:
            p = a["paired"][name][key]
            holds = rule_holds(p)
            ok = ok and holds
            below = sum(d["high"] < 0 for d in p["per_seed"])
            cells.append(f"{p['mean']:+.3f} ({below} of {len(p['per_seed'])} below 0)" + ("" if holds else " ✗"))
        met.append((m, ok))
        lines.append(f"| {m} | " + " | ".join(cells) + f" | {'yes' if ok else 'no'} |")
    missed = [str(m) for m, ok in met if not ok]
    lines += ["", f"Met at {len(met) - len(missed)} of {len(met)} counts" + (f"; not met at {', '.join(missed)}." if missed else ".")]
    return lines


def _fmt(key: str, value: float) -> str:
    return f"{value:.1f}" if key in ("collisions", "stopped_moves", "obstacle_travel") else f"{value:.3f}"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m envopt.seeds", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("evaluations", nargs="+", help="envopt.evaluate output folders, one per training seed")
    p.add_argument("--out", required=True, help="Markdown file to write")
    p.add_argument("--title", default="Results over training seeds")
    p.add_argument("--command", default="", help="the command that produced the evaluations, written under the title")
    p.add_argument("--copy-to", help="folder for each seed's own results.md (seed<S>.md)")
    a = p.parse_args(argv)
    try:
        runs = load(a.evaluations)
    except (OSError, ValueError) as e:
        print(f"envopt.seeds: {e}", file=sys.stderr)
        return 2
    agg = aggregate(runs)
    body = markdown(agg, runs)
    head = [f"# {a.title}", ""]
    if a.command:
        head += ["Reproduce with:", "", "```", a.command, "```", ""]
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    with open(a.out, "w") as fh:
        fh.write("\n".join(head) + body + "\n")
    if a.copy_to:
        os.makedirs(a.copy_to, exist_ok=True)
        for r in runs:
            shutil.copyfile(os.path.join(r["folder"], "results.md"), os.path.join(a.copy_to, f"seed{training_seed(r)}.md"))
    print(body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
