"""Writes the demo's ``REPORT.md`` from a training run (``metrics.csv``, the checkpoint) and an
evaluation (``results.json`` and the figures).

    python -m envopt.report --run demo/out/online --eval demo/out/eval --out demo/REPORT.md [--command "..."]
"""

import argparse
import csv
import json
import math
import os
import platform
import shutil
import sys
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from .. import trials
from ..results import paired_table, table


def training_summary(run: str) -> dict[str, Any]:
    rows = list(csv.DictReader(open(os.path.join(run, "metrics.csv"))))
    if not rows:
        raise ValueError(f"{run}/metrics.csv has no rows: did training run?")
    f = lambda r, k: float(r[k]) if r[k] not in ("", "nan") else math.nan  # noqa: E731
    n = len(rows)
    head, tail = rows[: max(n // 5, 1)], rows[-max(n // 5, 1) :]

    def mean(chunk: list[dict[str, str]], k: str) -> float:
        v = [f(r, k) for r in chunk]
        v = [x for x in v if x == x]
        return float(np.mean(v)) if v else math.nan

    collect = sum(f(r, "collect_s") for r in rows)
    train = sum(f(r, "train_s") for r in rows)
    request = sum(f(r, "request_s") for r in rows if "request_s" in r)
    env = sum(f(r, "env_s") for r in rows if "env_s" in r)
    frames = int(float(rows[-1]["frames"]))
    return {
        "request_s": request,
        "env_s": env,
        "sim_steps": int(float(rows[-1].get("sim_steps") or frames)),
        "iterations": n,
        "frames": frames,
        "seconds": collect + train,
        "fps": frames / max(collect + train, 1e-9),
        "collect_s": collect,
        "train_s": train,
        "first": {k: mean(head, k) for k in ("reward", "spl", "pct_speed", "obstacle_travel")},
        "last": {k: mean(tail, k) for k in ("reward", "spl", "pct_speed", "obstacle_travel")},
        "episodes": int(sum(f(r, "episodes") for r in rows)),
    }


def simulation_speed(binary: "str | os.PathLike[str] | None" = None, episodes: int = 20) -> float:
    """Seconds per world-step of the online scenario in the simulator alone (``envopt simulate``,
    no transport, one thread), measured now on this machine."""
    import subprocess
    import time

    from ..daemon import find_binary

    cmd = [str(binary or find_binary()), "simulate", "--scenario", "online_continuous", "--controller", "random", "--episodes", str(episodes), "--json"]
    t = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=600)
    seconds = time.perf_counter() - t
    rows = [json.loads(x) for x in done.stdout.splitlines() if x.strip()]
    steps = sum(r.get("steps", 0) for r in rows if not r.get("summary"))
    return seconds / max(steps, 1)


BASELINES = ("none", "random", "heuristic", "heuristic_paper", "heuristic_corridor", "constructive")


def verdict(results: dict[Any, Any], counts: Iterable[int]) -> list[str]:
    """One line per count: the learned policy's mean SPL and PCTSpeed against each baseline's,
    and which baselines it is above on both, and which not (naming the metric it is not above on)."""
    lines = []
    for m in counts:
        r = results.get(str(m)) or results.get(m)
        if not r or "learned" not in r:
            continue
        mean = {k: (v["spl"]["mean"], v["pct_speed"]["mean"]) for k, v in r.items()}
        spl, pct = mean["learned"]
        present = [b for b in BASELINES if b in mean]
        above = [b for b in present if spl > mean[b][0] and pct > mean[b][1]]
        below = []
        for b in present:
            if b not in above:
                worse = [name for name, ours, theirs in (("SPL", spl, mean[b][0]), ("PCTSpeed", pct, mean[b][1])) if ours <= theirs]
                below.append(f"{b} ({', '.join(worse)})")
        text = f"- {m} obstacles: learned SPL {spl:.3f}, PCTSpeed {pct:.3f}"
        text += "".join(f"; {b} {mean[b][0]:.3f}, {mean[b][1]:.3f}" for b in present)
        text += f" → above on both: {', '.join(above) or 'none of them'}" + (f"; not above: {', '.join(below)}" if below else "")
        lines.append(text)
    return lines


def write(run: str, evaluation: str, out: str, command: str = "", figures: str | None = None) -> str:
    tr = training_summary(run)
    cfg = _config(run)
    data = json.load(open(os.path.join(evaluation, "results.json")))
    results = data["results"]
    counts = sorted(int(m) for m in results)
    figs = [
        p
        for p in ("fig_metrics_online.png", "fig_trajectories.png", "fig_metrics_offline.png", "fig_energy.png")
        if os.path.exists(os.path.join(evaluation, p))
    ]
    where = evaluation
    if figures:  # copies beside the report, so that it can be kept while the run folder is not
        os.makedirs(figures, exist_ok=True)
        for p in figs:
            shutil.copyfile(os.path.join(evaluation, p), os.path.join(figures, p))
        where = figures
    rel = lambda p: os.path.relpath(os.path.join(where, p), os.path.dirname(os.path.abspath(out)))  # noqa: E731
    lines = [
        "# envopt demo report",
        "",
        "Generated by `make demo` (`python -m envopt.report`); every number below comes from this run.",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}.",
    ]
    evaluated, trained = data.get("cpu", {}).get("mode"), _trained_kernels(run)
    if evaluated == trained == "pinned":
        lines += [
            "",
            "CPU kernels: pinned (`envopt.cpu`) in training and evaluation: the same seed and settings give these numbers, bit for bit, on any x86-64 CPU with the same software.",
        ]
    elif evaluated or trained:
        lines += [
            "",
            f"CPU kernels: {trained or 'not recorded'} in training, {evaluated or 'not recorded'} in evaluation (`envopt.cpu`): these numbers reproduce bit for bit on a CPU of the same kind only.",
        ]
    if command:
        lines += ["", "Reproduce with:", "", "```", command, "```"]
    lines += [
        "",
        f"## Training ({cfg['scenario']}, PPO)",
        "",
        "Settings: " + ", ".join(f"`{k}={v}`" for k, v in cfg.items() if k not in ("out",)) + ".",
        "",
        f"- {tr['frames']} frames (TorchRL's unit: one decision of one world, held for {cfg['action_repeat']} simulation steps, {cfg['obstacles']} obstacle transitions) = {tr['sim_steps']} simulated world-steps, in {tr['iterations']} iterations; {tr['episodes']} episodes finished.",
        f"- {tr['seconds']:.0f} s of collection and updates: {tr['fps']:.0f} frames/s overall ({tr['sim_steps'] / max(tr['seconds'], 1e-9):.0f} simulated world-steps/s; each decision is held for {cfg['action_repeat']} steps).",
        *_where(tr, cfg),
        f"- First fifth of training: mean reward per decision (as the learner saw it: × {cfg['reward_scale']}, summed over the held steps) {tr['first']['reward']:.3f}, SPL {tr['first']['spl']:.3f} (stochastic policy, over the episodes that finished in that fifth, which favours short, successful ones). Last fifth: reward {tr['last']['reward']:.3f}, SPL {tr['last']['spl']:.3f}.",
        "",
        f"## Evaluation ({data['trials']} trials per count, {trials.describe(data['seed'], data['trials'])}, deterministic policy)",
        "",
        table(results),
        "",
        *verdict(results, counts),
        "",
    ]
    if data.get("paired"):
        lines += [
            "Paired on the same trials (the same seeds), learned − method: the mean difference with its 95 % t interval; an interval above 0 is a win the trials support.",
            "",
            paired_table(data["paired"]),
            "",
        ]
    for p in figs:
        lines += [f"![{p}]({rel(p)})", ""]
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(out, "w") as fh:
        fh.write("\n".join(lines))
    return out


def _trained_kernels(run: str) -> str | None:
    """The CPU kernels the run's checkpoint was trained with (``pinned``, ``native``), or None
    when it does not say (older checkpoints) or cannot be read."""
    from .checkpoint import load_checkpoint

    try:
        cpu = load_checkpoint(os.path.join(run, "checkpoint.pt")).get("cpu")
    except (OSError, ValueError):
        return None
    return cpu.get("mode") if isinstance(cpu, dict) else None


def _where(tr: dict[str, Any], cfg: dict[str, Any]) -> list[str]:
    total = max(tr["seconds"], 1e-9)
    pct = lambda x: f"{x:.0f} s ({100 * x / total:.0f} %)"  # noqa: E731
    per_step = simulation_speed()
    sim = per_step * tr["sim_steps"]
    lines = [
        "- Where the time goes:",
        f"  - PPO updates (torch forward/backward, Adam): {pct(tr['train_s'])};",
        f"  - collection: {pct(tr['collect_s'])}, of which",
        f"    - daemon requests (simulation + zenoh transport + encoding): {pct(tr['request_s'])}; the simulation alone accounts for about {pct(min(sim, tr['request_s']))} (measured now with `envopt simulate`: {1e6 * per_step:.1f} µs per world-step on one thread); the rest is transport, encoding and the daemon's loop;",
        f"    - the env's Python side (arrays ↔ tensordicts): {pct(max(tr['env_s'] - tr['request_s'], 0.0))};",
        f"    - policy inference and the collector: {pct(max(tr['collect_s'] - tr['env_s'], 0.0))}.",
    ]
    return lines


def _config(run: str) -> dict[str, Any]:
    with open(os.path.join(run, "config.json")) as fh:
        return json.load(fh)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m envopt.report", description="Write the demo's REPORT.md")
    p.add_argument("--run", required=True, help="training folder (metrics.csv)")
    p.add_argument("--eval", required=True, help="evaluation folder (results.json, figures)")
    p.add_argument("--out", required=True, help="report path")
    p.add_argument("--command", default="", help="the command that reproduces the run")
    p.add_argument("--figures", help="copy the figures to this folder and link them from there")
    a = p.parse_args(argv)
    try:
        print(f"wrote {write(a.run, a.eval, a.out, a.command, a.figures)}")
    except (OSError, ValueError, KeyError) as e:
        print(f"envopt.report: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
