"""The training curves of the levers in docs/learning_levers.md, from the runs' metrics.csv kept
in docs/online_levers/ (written there by scripts/online_levers.sh) or docs/offline_levers/:

    .venv/bin/python scripts/plot_levers.py online     # docs/online_levers/curves.png ("Online levers")
    .venv/bin/python scripts/plot_levers.py offline    # docs/offline_levers/curves.png ("Offline")

The training numbers are the stochastic policy's, over the episodes that ended in an iteration,
on the worlds the run trained on: an online run on 10, 14 and 18 obstacles averages over harder
worlds than a run on 10, so the curves show whether and how fast each learned, not which is
better (the validation tables do that). Each curve is a 10-iteration running mean.
"""

import csv
import os
import sys
from collections.abc import Callable

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

DOCS = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "docs"))


def _entropy(name: str, values: list[float]) -> list[float]:
    """The offline policy's entropy in nats from the entropy loss (−coefficient × entropy)."""
    coef = 0.05 if name.startswith("e05") else 0.01
    return [-v / coef for v in values]


Panel = tuple[str, str, "Callable[[str, list[float]], list[float]] | None"]  # metrics column, y label, transform
FIGURES: dict[str, dict] = {
    "online": {
        "folder": "online_levers",
        "runs": [
            ("base", "defaults: 10 obstacles"),
            ("sp03", "speed penalty 0.03"),
            ("mix", "10, 14 and 18 in one batch"),
            ("mix_sp03", "mix + speed penalty 0.03"),
            ("mix_k2", "mix + K = 2"),
            ("mix_hold3", "mix + hold 3 steps"),
            ("mix_hold10", "mix + hold 10 steps"),
        ],
        "panels": [
            ("spl", "training SPL (10-iteration mean)", None),
            ("pct_speed", "training PCTSpeed (10-iteration mean)", None),
            ("obstacle_travel", "obstacle travel per episode (m) (10-iteration mean)", None),
        ],
        "xlabel": "frames (decisions, thousands)",
        "title": "Online GNN, seed 0: training curves of the levers tried (stochastic policy, on each run's own worlds)",
    },
    "offline": {
        "folder": "offline_levers",
        "runs": [
            ("base_s0", "paper's observation and reward"),
            ("sh0.3_s0", "+ shaping 0.3"),
            ("cp0_s0", "+ corridor plane"),
            ("cp0.3_s0", "+ corridor plane + shaping 0.3"),
            ("g0_s0", "corridor + shaping, γ = 0.01"),
            ("e05_s0", "corridor + shaping, entropy 0.05"),
            ("e05g0_s0_400k", "corridor + shaping, entropy 0.05, γ = 0.01 (the defaults)"),
        ],
        "panels": [
            ("spl", "training SPL (finished episodes, 10-iteration mean)", None),
            ("obstacle_travel", "obstacle travel per episode (m)", None),
            ("loss_entropy", "policy entropy (nats; uniform = 1.61)", _entropy),
        ],
        "xlabel": "frames (design turns, thousands)",
        "title": "Offline designer, seed 0, 10 obstacles, straight guidance: training curves of the levers tried",
    },
}


def smooth(values: list[float], width: int = 10) -> list[float]:
    return [sum(values[max(0, i - width + 1) : i + 1]) / len(values[max(0, i - width + 1) : i + 1]) for i in range(len(values))]


def plot(kind: str) -> str:
    spec = FIGURES[kind]
    here = os.path.join(DOCS, spec["folder"])
    panels: list[Panel] = spec["panels"]
    fig, axes = plt.subplots(1, len(panels), figsize=(15, 4.2))
    for name, label in spec["runs"]:
        path = os.path.join(here, f"{name}.csv")
        if not os.path.exists(path):  # a lever not run (yet)
            continue
        with open(path) as f:
            rows = [r for r in csv.DictReader(f) if r["spl"] not in ("", "nan")]
        x = [int(r["frames"]) / 1000 for r in rows]
        for ax, (key, _, transform) in zip(axes, panels, strict=True):
            values = smooth([float(r[key]) for r in rows])
            ax.plot(x, transform(name, values) if transform else values, label=label)
    for ax, (_, ylabel, _) in zip(axes, panels, strict=True):
        ax.set_xlabel(spec["xlabel"])
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(spec["title"])
    fig.tight_layout()
    out = os.path.join(here, "curves.png")
    fig.savefig(out, dpi=90)
    return out


def main(argv: "list[str] | None" = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1 or args[0] not in FIGURES:
        print(f"usage: plot_levers.py {{{'|'.join(FIGURES)}}}", file=sys.stderr)
        return 2
    print(f"wrote {plot(args[0])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
