"""The paper's scale claim, measured: a policy trained on 10 obstacles, run decentrally (worker
hosts in lockstep) on worlds of k tiles of the 10-obstacle arena (``online.scale = k``: k times
the area, the agents and the obstacles, the paper's density), against the daemon's ``none``,
``heuristic`` and ``heuristic_paper`` on the same trials (same seeds), paired.

    .venv/bin/python scripts/scale_evaluation.py --policy policy.npz --counts 100,1000 --trials 20 \\
        [--trials-at 1000=10] [--seed 2000000] [--hosts 2] [--out docs/results/scale] [--endpoint EP | --spawn-daemon]

For each count m (a multiple of the policy's training count, ``--base``, default 10): the
learned policy in ``--hosts`` worker hosts (``envopt.rollout.Launcher`` with
``obstacles_per_worker = ⌈m / hosts⌉``), then each baseline by ``envopt simulate`` with the same
config; every trial's metrics, then the paired differences (learned − baseline: SPL, PCTSpeed,
success) with 95 % intervals (``envopt.results.paired_table``). Writes ``scale.json`` (every
episode) and ``scale.md`` (the tables and the command) to ``--out``.

Trial seeds: ``--seed`` + k for trial k. The default, 2 000 000, lies away from every seed that
training or any choice of settings used (training: 0.., the demo's evaluation: 1 000 000..).
"""

import argparse
import json
import math
import os
import pathlib
import shlex
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "clients" / "python"))

from envopt.daemon import SpawnedDaemon, find_binary  # noqa: E402
from envopt.learn.evaluate import run_controller  # noqa: E402
from envopt.policy import PolicyFile  # noqa: E402
from envopt.results import paired_results, paired_table, summarize, table  # noqa: E402
from envopt.rollout import Launcher  # noqa: E402

BASELINES = ("none", "heuristic", "heuristic_paper")


def learned(policy: str, m: int, scale: int, seeds: list[int], endpoint: str, hosts: int, tile_width: float | None = None) -> tuple[list[dict], float]:
    """The decentralized episodes (lockstep, worker hosts) and their wall time; ``tile_width``:
    the workers read their own position within its tile (``PolicyFile.in_tiles``)."""
    t = time.perf_counter()
    options = {} if tile_width is None else {"tile_width": tile_width}
    launcher = Launcher(
        policy,
        m,
        endpoint,
        deadline_ms=max(5_000, 10 * m),
        obstacles_per_worker=math.ceil(m / hosts),
        scale=scale,
        start_timeout=600.0,
        worker_options=options,
    )
    try:
        rows = []
        for s in seeds:
            rows.append(launcher.episode(s, timeout=3_600.0))
            print(
                f"  learned{'' if tile_width is None else ' (tile frame)'} m={m} seed={s}: SPL {rows[-1]['spl']:.3f} PCTSpeed {rows[-1]['pct_speed']:.3f} steps {rows[-1]['steps']}",
                file=sys.stderr,
                flush=True,
            )
    finally:
        launcher.close()
    return rows, time.perf_counter() - t


def baseline(controller: str, base: int, scale: int, seeds: list[int], binary: str) -> tuple[list[dict], float]:
    """The daemon controller's episodes on the same trials, one ``envopt simulate`` per trial
    (each within its timeout)."""
    t = time.perf_counter()
    rows = []
    for s in seeds:
        rows += run_controller(controller, "online", base, 1, s, binary, config=f"[online]\nscale = {scale}\n")
    return rows, time.perf_counter() - t


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", required=True, help="policy file (python -m envopt.export) trained on --base obstacles")
    p.add_argument("--counts", default="100,1000")
    p.add_argument("--base", type=int, default=10, help="obstacles per tile, the policy's training count (default 10)")
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--trials-at", default="", help="fewer trials at some counts, e.g. 1000=10")
    p.add_argument("--seed", type=int, default=2_000_000)
    p.add_argument("--hosts", type=int, default=2)
    p.add_argument("--controllers", default=",".join(BASELINES))
    p.add_argument("--out", default="scale-eval")
    p.add_argument("--endpoint", default=None)
    p.add_argument("--spawn-daemon", action="store_true")
    p.add_argument(
        "--frames",
        default="absolute,tile",
        help="the learned policy's own-position input: absolute (as the world gives it: x up to 10·k, beyond what it was trained on), "
        "tile (within its tile: PolicyFile.in_tiles(--tile-width)); each is its own method, learned and learned_tile",
    )
    p.add_argument("--tile-width", type=float, default=10.0, help="metres, the arena the policy was trained on (default 10)")
    a = p.parse_args()
    frames = [f for f in a.frames.split(",") if f]
    if not frames or set(frames) - {"absolute", "tile"}:
        print(f"scale_evaluation: --frames {a.frames!r}: absolute, tile or both", file=sys.stderr)
        return 2
    counts = [int(x) for x in a.counts.split(",") if x.strip()]
    fewer = {int(k): int(v) for k, v in (x.split("=") for x in a.trials_at.split(",") if x.strip())}
    bad = [m for m in counts if m % a.base]
    if bad:
        print(f"scale_evaluation: counts {bad} are not multiples of --base {a.base}", file=sys.stderr)
        return 2
    policy = PolicyFile.load(a.policy)
    binary = str(find_binary())
    daemon = SpawnedDaemon("--no-state") if a.spawn_daemon or a.endpoint is None else None
    endpoint = daemon.endpoint if daemon is not None else a.endpoint
    episodes: dict[int, dict[str, list[dict]]] = {}
    seconds: dict[int, dict[str, float]] = {}
    try:
        for m in counts:
            scale = m // a.base
            seeds = [a.seed + k for k in range(fewer.get(m, a.trials))]
            episodes[m], seconds[m] = {}, {}
            for frame in frames:
                name, width = ("learned", None) if frame == "absolute" else ("learned_tile", a.tile_width)
                episodes[m][name], seconds[m][name] = learned(a.policy, m, scale, seeds, endpoint, a.hosts, width)
            for c in [c for c in a.controllers.split(",") if c]:
                episodes[m][c], seconds[m][c] = baseline(c, a.base, scale, seeds, binary)
                print(f"  {c} m={m}: {len(episodes[m][c])} trials in {seconds[m][c]:.0f} s", file=sys.stderr, flush=True)
    finally:
        if daemon is not None:
            daemon.stop()
    results = {m: {name: summarize(eps) for name, eps in methods.items()} for m, methods in episodes.items()}
    # learned − each baseline; learned_tile − each baseline and − learned (what the tile frame changes).
    without_tile = {m: {k: v for k, v in ms.items() if k != "learned_tile"} for m, ms in episodes.items()}
    paired = {"learned": paired_results(without_tile, "learned"), "learned_tile": paired_results(episodes, "learned_tile")}
    paired = {ref: pr for ref, pr in paired.items() if pr}
    command = "  ".join(["python"] + [shlex.quote(x) for x in sys.argv])
    md = "\n\n".join(
        [
            f"Command: `{command}`",
            f"Policy: `{a.policy}` ({policy!r}); trials: seeds {a.seed}.. ({', '.join(f'{len(next(iter(v.values())))} at {m}' for m, v in episodes.items())}); "
            f"learned: decentralized, lockstep, {a.hosts} worker hosts, its own position as the world gives it; "
            f"learned_tile: the same, its own position within its {a.tile_width:g} m tile; baselines: `envopt simulate`.",
            table(results),
            *[f"Paired, {ref} − each other method:\n\n" + paired_table(pr) for ref, pr in paired.items()],
            "Wall time (s): " + "; ".join(f"{m}: " + ", ".join(f"{k} {v:.0f}" for k, v in s.items()) for m, s in seconds.items()),
        ]
    )
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "scale.json"), "w") as fh:
        json.dump({"command": command, "policy": a.policy, "seed": a.seed, "episodes": episodes, "seconds": seconds, "paired": paired}, fh, indent=1)
    with open(os.path.join(a.out, "scale.md"), "w") as fh:
        fh.write(md + "\n")
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
