"""The cost of decentralization: one policy run by worker processes under realtime periods and
injected faults, SPL and PCTSpeed against each knob (``python -m envopt.rollout --sweep``).

Every point runs the same trials (seeds ``S … S + E − 1``) as the lockstep reference, so each is
reported as a paired difference from it (mean and 95 % confidence interval over the trials):

- ``lockstep``: every decision waits for every worker (the run that equals the centralized one);
- ``period_ms``: realtime, the world steps every P ms whether or not a worker has answered (its
  latest action holds);
- ``drop``: realtime at ``--base-period-ms``, each worker withholds each action with probability P;
- ``delay_ms``: realtime at ``--base-period-ms``, each worker sends every action D ms late.

Beside SPL, PCTSpeed and success each point reports, per episode, the obstacle-steps the world
took without a fresh action of that obstacle (realtime: its answer to the step came after the
tick, or never, and its latest action held; lockstep: the deadline passed and the zero default
applied) and the actions the daemon refused as stale (answers to a step already past).

It writes ``sweep.json`` (every episode row), ``sweep.md`` (the table) and, when matplotlib is
installed (the ``torch`` extra), ``sweep.png``.
"""

import json
import os
import sys
from collections.abc import Sequence
from typing import TextIO

from ..results import KEYS, paired, summarize
from .launcher import Launcher

METRICS = ("spl", "pct_speed", "success_rate")


def points(periods: Sequence[int], drops: Sequence[float], delays: Sequence[float], base_period: int) -> list[dict]:
    """The sweep's runs: the lockstep reference first, then one knob at a time (the base period
    always among the periods: it is the fault runs' zero)."""
    if (drops or delays) and base_period not in periods:
        periods = sorted([*periods, base_period])
    out = [{"knob": "lockstep", "value": 0, "mode": "lockstep", "period_ms": None, "drop": 0.0, "delay_ms": 0.0}]
    out += [{"knob": "period_ms", "value": p, "mode": "realtime", "period_ms": int(p), "drop": 0.0, "delay_ms": 0.0} for p in periods]
    out += [{"knob": "drop", "value": d, "mode": "realtime", "period_ms": base_period, "drop": float(d), "delay_ms": 0.0} for d in drops]
    out += [{"knob": "delay_ms", "value": d, "mode": "realtime", "period_ms": base_period, "drop": 0.0, "delay_ms": float(d)} for d in delays]
    return out


def run(
    policy_path: str,
    obstacles: int,
    seeds: Sequence[int],
    endpoint: str,
    namespace: str,
    plan: Sequence[dict],
    fault_seed: int = 0,
    log: TextIO = sys.stderr,
    config: str = "",
) -> list[dict]:
    """Runs every point of ``plan`` on the same seeds; one record per point (rows and summary)."""
    records = []
    for point in plan:
        options = {"drop": point["drop"], "delay_ms": point["delay_ms"], "fault_seed": fault_seed}
        launcher = Launcher(policy_path, obstacles, endpoint, namespace, point["mode"], period_ms=point["period_ms"], config=config, worker_options=options)
        try:
            rows = [launcher.episode(s) for s in seeds]
        finally:
            launcher.close()
        rec = {**point, "rows": rows, "summary": summarize(rows)}
        rec["defaulted_per_episode"] = sum(r["defaulted"] for r in rows) / len(rows)
        rec["late_per_episode"] = sum(r["late"] for r in rows) / len(rows)
        records.append(rec)
        s = rec["summary"]
        print(
            f"envopt.rollout --sweep: {point['knob']} = {point['value']}: SPL {s['spl']['mean']:.3f}, PCTSpeed {s['pct_speed']['mean']:.3f}, "
            f"success {s['success_rate']['mean']:.2f}, defaulted {rec['defaulted_per_episode']:.1f}/episode",
            file=log,
            flush=True,
        )
    reference = records[0]["rows"]
    for rec in records:
        rec["vs_lockstep"] = {k: paired([r[k] for r in rec["rows"]], [r[k] for r in reference]) for k in METRICS}
    return records


def table(records: Sequence[dict]) -> str:
    def diff(d: dict[str, float]) -> str:
        return f"{d['mean']:+.3f} [{d['low']:+.3f}, {d['high']:+.3f}]" if d["n"] > 1 else f"{d['mean']:+.3f}"

    lines = [
        "| knob | value | SPL | PCTSpeed | success | Δ SPL vs lockstep (95 % CI) | Δ PCTSpeed vs lockstep (95 % CI) | steps without a fresh action / episode | stale actions / episode |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in records:
        s, v = r["summary"], r["vs_lockstep"]
        lines.append(
            f"| {r['knob']} | {r['value']:g} | {s['spl']['mean']:.3f} | {s['pct_speed']['mean']:.3f} | {s['success_rate']['mean']:.2f} | "
            f"{diff(v['spl'])} | {diff(v['pct_speed'])} | {r['defaulted_per_episode']:.1f} | {r['late_per_episode']:.1f} |"
        )
    return "\n".join(lines)


def figure(records: Sequence[dict], path: str, title: str) -> bool:
    """SPL and PCTSpeed against each knob (one panel per knob, the lockstep reference dashed);
    False if matplotlib is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    ref = records[0]["summary"]
    knobs = [k for k in ("period_ms", "drop", "delay_ms") if any(r["knob"] == k for r in records)]
    labels = {
        "period_ms": "realtime period (ms)",
        "drop": f"actions dropped (fraction), period {_base(records)} ms",
        "delay_ms": f"action delay (ms), period {_base(records)} ms",
    }
    fig, axes = plt.subplots(1, max(len(knobs), 1), figsize=(4.2 * max(len(knobs), 1), 3.4), squeeze=False)
    for ax, knob in zip(axes[0], knobs, strict=False):
        rs = [r for r in records if r["knob"] == knob]
        if knob != "period_ms":  # the fault-free run at the base period is the zero of the fault axes
            rs = [r for r in records if r["knob"] == "period_ms" and r["period_ms"] == _base(records)] + rs
        x = [r[knob] for r in rs]
        for key, name, colour in (("spl", "SPL", "tab:blue"), ("pct_speed", "PCTSpeed", "tab:orange")):
            y = [r["summary"][key]["mean"] for r in rs]
            e = [r["summary"][key]["std"] / max(r["summary"]["trials"], 1) ** 0.5 for r in rs]
            ax.errorbar(x, y, yerr=e, marker="o", capsize=3, color=colour, label=name)
            ax.axhline(ref[key]["mean"], color=colour, linestyle="--", linewidth=0.8)
        ax.set_xlabel(labels[knob])
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("mean over the trials (± s.e.)")
    axes[0][0].legend(loc="lower left", fontsize=8)
    fig.suptitle(title + "  (dashed: lockstep)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _base(records: Sequence[dict]) -> int | str:
    return next((r["period_ms"] for r in records if r["knob"] in ("drop", "delay_ms")), "?")


def write(records: Sequence[dict], out: str, meta: dict) -> list[str]:
    os.makedirs(out, exist_ok=True)
    md = table(records)
    with open(os.path.join(out, "sweep.json"), "w") as fh:
        json.dump({**meta, "keys": KEYS, "points": list(records)}, fh, indent=1)
    with open(os.path.join(out, "sweep.md"), "w") as fh:
        fh.write(md + "\n")
    written = ["sweep.json", "sweep.md"]
    title = f"{meta['obstacles']} obstacles, {meta['trials']} trials from seed {meta['seed']}: {os.path.basename(meta['policy'])}"
    if figure(records, os.path.join(out, "sweep.png"), title):
        written.append("sweep.png")
    return written
