"""The training curves of the online levers (docs/learning_levers.md, "Online levers") from the
runs' metrics.csv kept in docs/online_levers/ (written there by scripts/online_levers.sh):

    .venv/bin/python scripts/plot_online_levers.py

The training numbers are the stochastic policy's, over the episodes that ended in an iteration,
on the worlds the run trained on: a run on 10, 14 and 18 obstacles averages over harder worlds
than a run on 10, so the curves show whether and how fast each learned, not which is better
(the validation tables do that).
"""

import csv
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "docs", "online_levers")
RUNS = [
    ("base", "defaults: 10 obstacles"),
    ("sp03", "speed penalty 0.03"),
    ("mix", "10, 14 and 18 in one batch"),
    ("mix_sp03", "mix + speed penalty 0.03"),
    ("mix_k2", "mix + K = 2"),
    ("mix_hold3", "mix + hold 3 steps"),
    ("mix_hold10", "mix + hold 10 steps"),
]
PANELS = [
    ("spl", "training SPL"),
    ("pct_speed", "training PCTSpeed"),
    ("obstacle_travel", "obstacle travel per episode (m)"),
]


def smooth(values: list[float], width: int = 10) -> list[float]:
    return [sum(values[max(0, i - width + 1) : i + 1]) / len(values[max(0, i - width + 1) : i + 1]) for i in range(len(values))]


def main() -> None:
    fig, axes = plt.subplots(1, len(PANELS), figsize=(15, 4.2))
    for name, label in RUNS:
        path = os.path.join(HERE, f"{name}.csv")
        if not os.path.exists(path):
            continue
        with open(path) as f:
            rows = [r for r in csv.DictReader(f) if r["spl"] not in ("", "nan")]
        x = [int(r["frames"]) / 1000 for r in rows]
        for ax, (key, _) in zip(axes, PANELS, strict=True):
            ax.plot(x, smooth([float(r[key]) for r in rows]), label=label)
    for ax, (_, ylabel) in zip(axes, PANELS, strict=True):
        ax.set_xlabel("frames (decisions, thousands)")
        ax.set_ylabel(ylabel + " (10-iteration mean)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("Online GNN, seed 0: training curves of the levers tried (stochastic policy, on each run's own worlds)")
    fig.tight_layout()
    fig.savefig(os.path.join(HERE, "curves.png"), dpi=90)


if __name__ == "__main__":
    main()
