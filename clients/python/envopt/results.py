"""Episode rows, their summaries and the Markdown table: what ``envopt.evaluate`` and
``envopt.rollout`` report (numpy only, so that the launcher needs no torch)."""

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

# collisions: agent–agent and agent–obstacle overlaps summed over steps; stopped_moves: obstacle
# moves that contact stopped (the local penalty's count); obstacle_travel: metres, all obstacles.
KEYS = ["spl", "pct_speed", "success_rate", "collisions", "stopped_moves", "obstacle_travel"]

# One episode's metrics (KEYS and its seed); a summary {"trials": n, key: {"mean", "std"}};
# results {obstacles: {method: summary}}.
Episode = dict[str, float]
Summary = dict[str, Any]  # "trials" an int, each key a {"mean", "std"} of floats: JSON in results.json
Results = dict[int, dict[str, Summary]]


def episode_row(summary: dict[str, Any]) -> Episode:
    """One episode's row from the daemon's episode summary."""
    out = {k: float(summary[k]) for k in ("spl", "pct_speed", "success_rate", "obstacle_travel")}
    out["collisions"] = float(summary["agent_collisions"] + summary["agent_obstacle_collisions"])
    out["stopped_moves"] = float(summary["obstacle_collisions"])
    out["seed"] = int(summary["seed"])
    return out


def summarize(episodes: Sequence[Episode]) -> Summary:
    """Trial count, and mean and std of each metric in ``KEYS``."""
    out: Summary = {"trials": len(episodes)}
    for k in KEYS:
        v = np.array([e[k] for e in episodes], float)
        out[k] = {"mean": float(v.mean()) if len(v) else float("nan"), "std": float(v.std()) if len(v) else float("nan")}
    return out


def _mean_std(summary: Summary, key: str) -> str:
    return f"{summary[key]['mean']:.3f} ± {summary[key]['std']:.3f}"


def table(results: Results) -> str:
    """A Markdown table of ``results`` ({obstacles: {method: summary}})."""
    lines = [
        "| obstacles | method | SPL | PCTSpeed | success | collisions | stopped moves | obstacle travel (m) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m, methods in results.items():
        for name, s in methods.items():
            lines.append(
                f"| {m} | {name} | {_mean_std(s, 'spl')} | {_mean_std(s, 'pct_speed')} | {s['success_rate']['mean']:.2f} "
                f"| {s['collisions']['mean']:.1f} | {s['stopped_moves']['mean']:.1f} | {s['obstacle_travel']['mean']:.1f} |"
            )
    return "\n".join(lines)


def paired_results(episodes: Mapping[int, Mapping[str, Sequence[Episode]]], reference: str = "learned") -> dict[int, dict[str, dict[str, Any]]]:
    """Paired differences of ``reference`` from every other method, per obstacle count, on the
    trials both ran (matched by seed): {count: {method: {"spl": paired, "pct_speed": paired,
    "success": (reference's rate, method's rate), "n"}}}. Counts without ``reference`` are left
    out."""
    out: dict[int, dict[str, dict[str, Any]]] = {}
    for m, methods in episodes.items():
        if reference not in methods:
            continue
        out[m] = {}
        for name, eps in methods.items():
            if name != reference and (r := paired_episodes(methods[reference], eps)) is not None:
                out[m][name] = r
    return out


def paired_episodes(a: Sequence[Episode], b: Sequence[Episode]) -> dict[str, Any] | None:
    """``a`` − ``b`` on the trials both ran, matched by seed: {"n", "spl": paired, "pct_speed":
    paired, "success": (a's rate, b's rate)}, or None when they share no trial."""
    by_seed = {e["seed"]: e for e in a}
    pairs = [(by_seed[e["seed"]], e) for e in b if e["seed"] in by_seed]
    if not pairs:
        return None
    return {
        "n": len(pairs),
        "spl": paired([x["spl"] for x, _ in pairs], [y["spl"] for _, y in pairs]),
        "pct_speed": paired([x["pct_speed"] for x, _ in pairs], [y["pct_speed"] for _, y in pairs]),
        "success": (float(np.mean([x["success_rate"] for x, _ in pairs])), float(np.mean([y["success_rate"] for _, y in pairs]))),
    }


def interval(d: dict[str, float]) -> str:
    """A :func:`paired` difference as ``+mean [low, high]``."""
    return f"{d['mean']:+.3f} [{d['low']:+.3f}, {d['high']:+.3f}]"


def paired_table(paired_by_count: dict[int, dict[str, dict[str, Any]]], reference: str = "learned") -> str:
    """Markdown of :func:`paired_results`: the mean difference with its 95 % interval, and
    whether the interval lies above 0, below it or across it."""
    lines = [
        f"| obstacles | {reference} − method | trials | Δ SPL [95 % CI] | Δ PCTSpeed [95 % CI] | success ({reference} / method) |",
        "|---|---|---|---|---|---|",
    ]
    for m, methods in paired_by_count.items():
        for name, r in methods.items():
            lines.append(f"| {m} | {name} | {r['n']} | {interval(r['spl'])} | {interval(r['pct_speed'])} | {r['success'][0]:.2f} / {r['success'][1]:.2f} |")
    return "\n".join(lines)


# Student's t, 97.5 % quantile, by degrees of freedom (1..30); the normal 1.96 beyond.
_T975 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131]
_T975 += [2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042]


def paired(a: Sequence[float], b: Sequence[float]) -> dict[str, float]:
    """The mean of a − b over paired trials (the same seeds) with its 95 % confidence interval
    (Student's t on the differences): {"mean", "low", "high", "n"}; the interval is NaN for n < 2."""
    d = np.asarray(a, float) - np.asarray(b, float)
    n = len(d)
    mean = float(d.mean()) if n else float("nan")
    if n < 2:
        return {"mean": mean, "low": float("nan"), "high": float("nan"), "n": n}
    t = _T975[n - 2] if n - 1 <= len(_T975) else 1.96
    half = t * float(d.std(ddof=1)) / float(np.sqrt(n))
    return {"mean": mean, "low": mean - half, "high": mean + half, "n": n}
