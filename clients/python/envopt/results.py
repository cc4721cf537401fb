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
