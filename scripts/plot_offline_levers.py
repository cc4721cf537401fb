"""The training curves of the offline levers (docs/learning_levers.md, "Offline") from the runs'
metrics.csv kept in docs/offline_levers/:

    .venv/bin/python scripts/plot_offline_levers.py
"""

import csv
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "docs", "offline_levers")
runs = [
    ("base_s0", "paper's observation and reward"),
    ("sh0.3_s0", "+ shaping 0.3"),
    ("cp0_s0", "+ corridor plane"),
    ("cp0.3_s0", "+ corridor plane + shaping 0.3"),
    ("g0_s0", "corridor + shaping, γ = 0.01"),
    ("e05_s0", "corridor + shaping, entropy 0.05"),
    ("e05g0_s0_400k", "corridor + shaping, entropy 0.05, γ = 0.01 (the defaults)"),
]
fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
for name, label in runs:
    rows = list(csv.DictReader(open(os.path.join(HERE, f"{name}.csv"))))
    x = [int(r["frames"]) / 1000 for r in rows]

    def smooth(k, rows=rows):
        v = [float(r[k]) for r in rows]
        return [sum(v[max(0, i - 9) : i + 1]) / len(v[max(0, i - 9) : i + 1]) for i in range(len(v))]

    ax[0].plot(x, smooth("spl"), label=label)
    ax[1].plot(x, smooth("obstacle_travel"), label=label)
    coef = 0.05 if name.startswith("e05") else 0.01
    ax[2].plot(x, [-v / coef for v in smooth("loss_entropy")], label=label)
ax[0].set_ylabel("training SPL (finished episodes, 10-iteration mean)")
ax[1].set_ylabel("obstacle travel per episode (m)")
ax[2].set_ylabel("policy entropy (nats; uniform = 1.61)")
for a in ax:
    a.set_xlabel("frames (design turns, thousands)")
    a.grid(alpha=0.3)
ax[0].legend(fontsize=7)
fig.suptitle("Offline designer, seed 0, 10 obstacles, straight guidance: training curves of the levers tried")
fig.tight_layout()
fig.savefig(os.path.join(HERE, "curves.png"), dpi=90)
