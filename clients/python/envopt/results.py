"""Episode rows, their summaries and the Markdown table: what ``envopt.evaluate`` and
``envopt.rollout`` report (numpy only, so that the launcher needs no torch)."""

from collections.abc import Sequence

import numpy as np

KEYS = ["spl", "pct_speed", "success_rate", "collisions", "obstacle_travel"]

# One episode's metrics (KEYS and its seed); a summary {"trials": n, key: {"mean", "std"}};
# results {obstacles: {method: summary}}.
Episode = dict[str, float]
Summary = dict[str, int | dict[str, float]]
Results = dict[int, dict[str, Summary]]


def episode_row(summary: dict) -> Episode:
    """One episode's row from the daemon's episode summary."""
    out = {k: float(summary[k]) for k in ("spl", "pct_speed", "success_rate", "obstacle_travel")}
    out["collisions"] = float(summary["agent_collisions"] + summary["agent_obstacle_collisions"])
    out["seed"] = int(summary["seed"])
    return out


def summarize(episodes: Sequence[Episode]) -> Summary:
    """Trial count, and mean and std of each metric in ``KEYS``."""
    out = {"trials": len(episodes)}
    for k in KEYS:
        v = np.array([e[k] for e in episodes], float)
        out[k] = {"mean": float(v.mean()) if len(v) else float("nan"), "std": float(v.std()) if len(v) else float("nan")}
    return out


def _mean_std(summary, key):
    return f"{summary[key]['mean']:.3f} ± {summary[key]['std']:.3f}"


def table(results: Results) -> str:
    """A Markdown table of ``results`` ({obstacles: {method: summary}})."""
    lines = ["| obstacles | method | SPL | PCTSpeed | success | collisions | obstacle travel (m) |", "|---|---|---|---|---|---|---|"]
    for m, methods in results.items():
        for name, s in methods.items():
            lines.append(
                f"| {m} | {name} | {_mean_std(s, 'spl')} | {_mean_std(s, 'pct_speed')} | {s['success_rate']['mean']:.2f} | {s['collisions']['mean']:.1f} | {s['obstacle_travel']['mean']:.1f} |"
            )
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
