"""Decentralized rollouts: one world in lockstep or realtime mode, one worker process per obstacle.

    python -m envopt.rollout --policy FILE --obstacles M --episodes E [--mode lockstep|realtime]
        [--deadline-ms D] [--period-ms P] [--endpoint EP | --spawn-daemon] [--seed S] [--out DIR]
        [--obstacles-per-worker N] [--scale K [--tile-width 10]]
    python -m envopt.rollout --sweep --policy FILE --obstacles M --episodes E --out DIR
        [--periods 10,20,50,100] [--drops 0.1,0.3,0.5] [--delays 10,30,100] [--base-period-ms 50]

The launcher creates the world, starts one :mod:`envopt.worker` per obstacle (``multiprocessing``
with the spawn start method: a fresh interpreter and its own zenoh session each), or with
``--obstacles-per-worker N`` ⌈M / N⌉ worker hosts of N obstacles each (one batched forward per
step each), waits until every obstacle's liveliness token is present, then drives the episodes: it resets the world with
seed ``S + k`` for episode ``k`` (the seeds ``envopt.evaluate`` gives its trials) and waits for
the episode's summary on ``…/episode``. Nothing else passes through the launcher: observations
go from the daemon to each worker and actions back, and the daemon steps the world when every
worker has answered (lockstep) or at its period (realtime).

It prints the table ``envopt.evaluate`` prints and writes the same ``results.json`` (method
``learned``), each episode's row carrying the steps at which the daemon had no action of an
obstacle's own (``defaulted`` and ``defaulted_by_obstacle``, from the episode summary: lockstep
deadline misses, realtime answers after the tick) and the actions it refused as stale
(``late``).

``--centralized`` runs the same policy file in this one process instead, stepping the world
through its control key with every obstacle's action from its own observation (the reference
the decentralized run is compared with).
"""

import argparse
import json
import os
import sys
from collections.abc import Callable, Sequence
from typing import TypeVar

from .. import connection, trials
from ..errors import DaemonUnavailable, EnvOptError
from ..policy import PolicyFile
from ..results import summarize, table
from . import sweep
from .launcher import Launcher, centralized

_Number = TypeVar("_Number", int, float)

EVALUATE_SEED = trials.VALIDATION  # envopt.evaluate's default seed of trial 0 (the validation trials)


def _numbers(flag: str, text: str, kind: Callable[[str], _Number], low: float, high: float = float("inf")) -> list[_Number]:
    try:
        values = [kind(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{flag} {text!r}: a comma-separated list of numbers") from None
    bad = [v for v in values if not low <= v <= high]
    if bad:
        raise ValueError(f"{flag}: {bad} outside [{low}, {high}]")
    return values


def _sweep_plan(a: argparse.Namespace) -> list[dict]:
    if not a.out:
        raise ValueError("--sweep needs --out DIR (it writes sweep.json, sweep.md and sweep.png there)")
    if a.centralized:
        raise ValueError("--sweep runs workers; it cannot be --centralized")
    if a.scale != 1:
        raise ValueError("--sweep runs the paper's arena; it takes no --scale")
    periods = _numbers("--periods", a.periods, int, 1, 60_000)
    drops = _numbers("--drops", a.drops, float, 0.0, 1.0)
    delays = _numbers("--delays", a.delays, float, 0.0, 60_000)
    if a.base_period_ms < 1:
        raise ValueError(f"--base-period-ms {a.base_period_ms}: must be positive")
    return sweep.points(periods, drops, delays, a.base_period_ms)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m envopt.rollout", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--policy", required=True, help="policy file from python -m envopt.export")
    p.add_argument("--obstacles", type=int, required=True)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep")
    p.add_argument("--deadline-ms", type=int, default=None, help="lockstep: wait this long for the last action (default: the daemon's, 500)")
    p.add_argument("--period-ms", type=int, default=None, help="realtime: step period (default: the daemon's, 50)")
    trials.add_arguments(p, what="episode 0")
    p.add_argument("--out", default=None, help="folder for results.json and results.md")
    connection.add_arguments(p, spawn_daemon=True)
    p.add_argument("--centralized", action="store_true", help="run the policy in this process (the reference), not in workers")
    p.add_argument("--recover-s", type=float, default=120.0, help="how long to wait for a daemon that went away (default: 120 s)")
    p.add_argument("--world", default=None, help="the world's name (default: a fresh ro-<random>)")
    p.add_argument(
        "--external-workers",
        action="store_true",
        help="start no workers: print their command lines and wait for them (on any host that reaches the router)",
    )
    p.add_argument(
        "--obstacles-per-worker",
        type=int,
        default=1,
        help="run N obstacles in each worker process (hosts; ⌈M / N⌉ of them), one batched forward per step (default 1: a process per obstacle)",
    )
    p.add_argument(
        "--scale",
        type=int,
        default=1,
        help="a world K times the arena (online.scale: K tiles side by side, K times the agents; --obstacles counts them all, K must divide it)",
    )
    p.add_argument(
        "--tile-width",
        type=float,
        default=None,
        help="with --scale: the policy reads its own position within its tile of this width, m (10 for the paper's arena; PolicyFile.in_tiles)",
    )
    p.add_argument("--start-timeout-s", type=float, default=120.0, help="how long to wait for the workers to come up (default: 120 s)")
    p.add_argument("--max-steps", type=int, default=None, help="episode length limit (default: the scenario's, 500)")
    g = p.add_argument_group("sweep", "--sweep: the same trials under each realtime period and each injected fault (see envopt.sweep)")
    g.add_argument("--sweep", action="store_true", help="run the sweep instead of one rollout; needs --out")
    g.add_argument("--periods", default="10,20,50,100", help="realtime periods to run, ms (default 10,20,50,100)")
    g.add_argument("--drops", default="0.1,0.3,0.5", help="fractions of actions dropped, at --base-period-ms (default 0.1,0.3,0.5)")
    g.add_argument("--delays", default="10,30,100", help="action delays, ms, at --base-period-ms (default 10,30,100)")
    g.add_argument("--base-period-ms", type=int, default=50, help="the realtime period of the drop and delay runs (default 50)")
    g.add_argument("--fault-seed", type=int, default=0, help="seed of the dropped actions")
    a = p.parse_args(argv)
    a.seed = trials.resolve(a.split, a.seed)
    if a.episodes < 1 or a.obstacles < 1 or a.obstacles_per_worker < 1:
        print("envopt.rollout: --episodes, --obstacles and --obstacles-per-worker must be positive", file=sys.stderr)
        return 2
    config = f"max_steps = {a.max_steps}\n" if a.max_steps is not None else ""
    if a.max_steps is not None and a.max_steps < 1:
        print(f"envopt.rollout: --max-steps {a.max_steps}: must be positive", file=sys.stderr)
        return 2
    plan: list[dict] = []
    if a.sweep:
        try:
            plan = _sweep_plan(a)
        except ValueError as e:
            print(f"envopt.rollout: {e}", file=sys.stderr)
            return 2
    conn = connection.connect(a, "envopt.rollout")
    if conn is None:
        return 2
    endpoint = conn.endpoint
    seeds = [a.seed + k for k in range(a.episodes)]
    launcher = None
    try:
        if a.sweep:
            records = sweep.run(a.policy, a.obstacles, seeds, endpoint, a.namespace, plan, a.fault_seed, config=config)
            meta = {
                "policy": a.policy,
                "obstacles": a.obstacles,
                "seed": a.seed,
                "trials": a.episodes,
                "split": trials.split_of(a.seed, a.episodes),
                "fault_seed": a.fault_seed,
            }
            written = sweep.write(records, a.out, meta)
            print(sweep.table(records))
            print(f"wrote {', '.join(os.path.join(a.out, w) for w in written)}")
            return 0
        if a.centralized:
            rows = centralized(PolicyFile.load(a.policy), a.obstacles, seeds, endpoint, a.namespace, config, a.scale, a.tile_width)
        else:
            launcher = Launcher(
                a.policy,
                a.obstacles,
                endpoint,
                a.namespace,
                a.mode,
                a.deadline_ms,
                a.period_ms,
                config=config,
                start_timeout=a.start_timeout_s,
                world=a.world,
                spawn_workers=not a.external_workers,
                log=sys.stderr,
                obstacles_per_worker=a.obstacles_per_worker,
                scale=a.scale,
                worker_options={} if a.tile_width is None else {"tile_width": a.tile_width},
            )
            rows = []
            for s in seeds:
                try:
                    rows.append(launcher.episode(s))
                except DaemonUnavailable as e:
                    # Reported at once; the episode is lost, the rollout goes on once the daemon is back.
                    print(f"envopt.rollout: DaemonUnavailable: {e}; waiting for it to come back (episode of seed {s} lost)", file=sys.stderr, flush=True)
                    launcher.recover(timeout=a.recover_s)
    except (ValueError, FileNotFoundError) as e:
        print(f"envopt.rollout: {e}", file=sys.stderr)
        return 2
    except (EnvOptError, TimeoutError, RuntimeError) as e:
        print(f"envopt.rollout: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    finally:
        if launcher is not None:
            launcher.close()
        conn.close()
    results = {a.obstacles: {"learned": summarize(rows)}}
    md = table(results)
    print(md)
    if a.out:
        os.makedirs(a.out, exist_ok=True)
        record = {
            "policy": a.policy,
            "mode": "centralized" if a.centralized else a.mode,
            "seed": a.seed,
            "trials": a.episodes,
            "split": trials.split_of(a.seed, a.episodes),
            "results": results,
            "episodes": {a.obstacles: {"learned": rows}},
        }
        with open(os.path.join(a.out, "results.json"), "w") as fh:
            json.dump(record, fh, indent=1)
        with open(os.path.join(a.out, "results.md"), "w") as fh:
            fh.write(md + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
