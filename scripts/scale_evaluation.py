"""The paper's scale claim, measured: a policy trained on 10 obstacles, run decentrally (worker
hosts in lockstep) on worlds of k tiles of the 10-obstacle arena (``online.scale = k``: k times
the area, the agents and the obstacles, the paper's density), against the daemon's ``none``,
``heuristic`` and ``heuristic_paper`` on the same trials (same seeds), paired.

    .venv/bin/python scripts/scale_evaluation.py --policy policy.npz [--policy other.npz ...] --counts 100,1000 --trials 20 \\
        [--trials-at 1000=10] [--seed 2000000 | --split test] [--hosts 2] [--out docs/results/scale] [--endpoint EP | --spawn-daemon]

For each count m (a multiple of the policy's training count, ``--base``, default 10): the
learned policy in ``--hosts`` worker hosts (``envopt.rollout.Launcher`` with
``obstacles_per_worker = ⌈m / hosts⌉``), then each baseline by ``envopt simulate`` with the same
config; every trial's metrics, then the paired differences (learned − baseline: SPL, PCTSpeed,
success) with 95 % intervals (``envopt.results.paired_table``). Writes ``scale.json`` (every
episode) and ``scale.md`` (the tables and the command) to ``--out``.

Several ``--policy`` files (one per training seed): the baselines run once, each policy's
episodes are paired with them in ``--out``/seed<S>/ (its ``scale.json``, ``scale.md``, and a
``results.json`` that ``python -m envopt.seeds`` reads: learned is the tile frame when it ran),
and ``--out``/scale_seeds.md aggregates the seeds by :mod:`envopt.learn.seeds` (the spread over
seeds, the paired differences per seed, the online target's table).

Trial seeds: ``--seed`` + k for trial k, or ``--split test`` (7 000 000 on, ``envopt.trials``).
The default, 2 000 000, lies away from every seed that training or any choice of settings used
(training: 0.., the validation trials: 1 000 000..).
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

from envopt import trials  # noqa: E402
from envopt.daemon import SpawnedDaemon, find_binary  # noqa: E402
from envopt.learn import seeds as over_seeds  # noqa: E402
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


def label(policy: PolicyFile, path: str) -> str:
    """``seed<S>``, the policy's training seed from its metadata, or the file's stem."""
    seed = (policy.meta.get("config") or {}).get("seed")
    return f"seed{seed}" if seed is not None else pathlib.Path(path).stem


def write(out: str, command: str, path: str, policy: PolicyFile, episodes: dict, seconds: dict, seed: int, hosts: int, tile_width: float) -> None:
    """``scale.json``, ``scale.md`` and the ``results.json`` of ``envopt.seeds`` for one policy."""
    results = {m: {name: summarize(eps) for name, eps in methods.items()} for m, methods in episodes.items()}
    # learned − each baseline; learned_tile − each baseline and − learned (what the tile frame changes).
    without_tile = {m: {k: v for k, v in ms.items() if k != "learned_tile"} for m, ms in episodes.items()}
    paired = {"learned": paired_results(without_tile, "learned"), "learned_tile": paired_results(episodes, "learned_tile")}
    paired = {ref: pr for ref, pr in paired.items() if pr}
    md = "\n\n".join(
        [
            f"Command: `{command}`",
            f"Policy: `{path}` ({policy!r}); trials: seeds {seed}.. ({', '.join(f'{len(next(iter(v.values())))} at {m}' for m, v in episodes.items())}); "
            f"learned: decentralized, lockstep, {hosts} worker hosts, its own position as the world gives it; "
            f"learned_tile: the same, its own position within its {tile_width:g} m tile; baselines: `envopt simulate`.",
            table(results),
            *[f"Paired, {ref} − each other method:\n\n" + paired_table(pr) for ref, pr in paired.items()],
            "Wall time (s): " + "; ".join(f"{m}: " + ", ".join(f"{k} {v:.0f}" for k, v in s.items()) for m, s in seconds.items()),
        ]
    )
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "scale.json"), "w") as fh:
        json.dump({"command": command, "policy": path, "seed": seed, "episodes": episodes, "seconds": seconds, "paired": paired}, fh, indent=1)
    with open(os.path.join(out, "scale.md"), "w") as fh:
        fh.write(md + "\n")
    # envopt.seeds' input: one learned method (the tile frame when it ran) and the baselines.
    mine = "learned_tile" if any("learned_tile" in ms for ms in episodes.values()) else "learned"
    rows = {str(m): {("learned" if k == mine else k): v for k, v in ms.items() if k == mine or not k.startswith("learned")} for m, ms in episodes.items()}
    n = {len(next(iter(ms.values()))) for ms in episodes.values()}
    with open(os.path.join(out, "results.json"), "w") as fh:
        json.dump({"policy": path, "learned_frame": mine, "seed": seed, "trials": min(n), "split": trials.split_of(seed, min(n)), "episodes": rows}, fh)
    print(md)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--policy", required=True, action="append", help="policy file (python -m envopt.export) trained on --base obstacles; repeat for several training seeds"
    )
    p.add_argument("--counts", default="100,1000")
    p.add_argument("--base", type=int, default=10, help="obstacles per tile, the policy's training count (default 10)")
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--trials-at", default="", help="fewer trials at some counts, e.g. 1000=10")
    p.add_argument("--seed", type=int, default=None, help="the first trial's seed (default 2000000, or the --split's first)")
    p.add_argument("--split", choices=list(trials.SPLITS), default=None, help="validation or test trials (envopt.trials) instead of --seed")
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
    if a.seed is not None and a.split is not None:
        print("scale_evaluation: --seed and --split both given; give one", file=sys.stderr)
        return 2
    first = a.seed if a.seed is not None else trials.first_seed(a.split) if a.split else 2_000_000
    counts = [int(x) for x in a.counts.split(",") if x.strip()]
    fewer = {int(k): int(v) for k, v in (x.split("=") for x in a.trials_at.split(",") if x.strip())}
    bad = [m for m in counts if m % a.base]
    if bad:
        print(f"scale_evaluation: counts {bad} are not multiples of --base {a.base}", file=sys.stderr)
        return 2
    policies = [PolicyFile.load(path) for path in a.policy]
    labels = [label(pol, path) for pol, path in zip(policies, a.policy, strict=True)]
    if len(set(labels)) != len(labels):
        print(f"scale_evaluation: the policies' labels repeat ({', '.join(labels)}): one file per training seed", file=sys.stderr)
        return 2
    binary = str(find_binary())
    daemon = SpawnedDaemon("--no-state") if a.spawn_daemon or a.endpoint is None else None
    endpoint = daemon.endpoint if daemon is not None else a.endpoint
    # episodes[i][m][method], seconds likewise: policy i's own methods, then the shared baselines.
    episodes: list[dict[int, dict[str, list[dict]]]] = [{} for _ in a.policy]
    seconds: list[dict[int, dict[str, float]]] = [{} for _ in a.policy]
    try:
        for m in counts:
            scale = m // a.base
            seeds = [first + k for k in range(fewer.get(m, a.trials))]
            for i, path in enumerate(a.policy):
                episodes[i][m], seconds[i][m] = {}, {}
                for frame in frames:
                    name, width = ("learned", None) if frame == "absolute" else ("learned_tile", a.tile_width)
                    episodes[i][m][name], seconds[i][m][name] = learned(path, m, scale, seeds, endpoint, a.hosts, width)
            for c in [c for c in a.controllers.split(",") if c]:
                rows, took = baseline(c, a.base, scale, seeds, binary)
                for i in range(len(a.policy)):
                    episodes[i][m][c], seconds[i][m][c] = rows, took
                print(f"  {c} m={m}: {len(rows)} trials in {took:.0f} s", file=sys.stderr, flush=True)
    finally:
        if daemon is not None:
            daemon.stop()
    command = " ".join(["python"] + [shlex.quote(x) for x in sys.argv])
    if len(a.policy) == 1:
        write(a.out, command, a.policy[0], policies[0], episodes[0], seconds[0], first, a.hosts, a.tile_width)
        return 0
    folders = [os.path.join(a.out, name) for name in labels]
    for folder, path, pol, eps, secs in zip(folders, a.policy, policies, episodes, seconds, strict=True):
        write(folder, command, path, pol, eps, secs, first, a.hosts, a.tile_width)
    runs = over_seeds.load(folders)
    body = over_seeds.markdown(over_seeds.aggregate(runs), runs)
    frame = "learned_tile" if "tile" in frames else "learned"
    head = [
        "# At scale, over training seeds",
        "",
        f"Command: `{command}`",
        "",
        f"Learned: `{frame}` (decentralized, lockstep, {a.hosts} worker hosts); each seed's tables in its folder ({', '.join(labels)}).",
        "",
    ]
    with open(os.path.join(a.out, "scale_seeds.md"), "w") as fh:
        fh.write("\n".join(head) + body + "\n")
    print(body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
