"""``python -m envopt.worker``: one obstacle's policy, or many obstacles' (a worker host), as a
process of its own (:class:`envopt.decentralized.worker.Worker`).

    python -m envopt.worker --policy FILE --world W --obstacle J [--endpoint EP] [--namespace NS]
    python -m envopt.worker --policy FILE --world W --obstacles 0-99 [...]

``--obstacle`` takes one index, or ``auto``: the lowest obstacle that no other worker serves or
claims (for replicas). ``--obstacles`` takes a list of indices and ranges (``0-99``,
``0,2,5-9``), or ``auto:N``, N claims of ``auto``. A host answers the observations of all its
obstacles, batching their forward, and looks on the wire like its obstacles' separate workers.

SIGTERM or SIGINT ends it within a second with exit status 0, after one JSON line per obstacle
on stdout with its counts (observations, decisions, actions sent, messages, decision time).
Exit status 2 for bad arguments or an unreadable policy file; 1 for anything else.
"""

import argparse
import json
import signal
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

import zenoh

from .. import connection
from ..client import zenoh_reason
from ..errors import EnvOptError
from ..protocol import check_id
from .claim import claim_obstacles
from .worker import GATHER_MS, ROUND_MS, Worker

if TYPE_CHECKING:
    import multiprocessing.queues

# A bound on one host's obstacles (a typo such as 0-9999999 would declare millions of keys).
MAX_HOST_OBSTACLES = 100_000


def parse_obstacles(text: str) -> list[int] | int:
    """``--obstacles``: indices and ranges → the sorted indices; ``auto:N`` → N (the claims to
    make); ValueError naming what is wrong."""
    text = text.strip()
    if text.startswith("auto"):
        count = text[4:].removeprefix(":") or "1"
        if not count.isdigit() or not 1 <= int(count) <= MAX_HOST_OBSTACLES:
            raise ValueError(f"--obstacles {text!r}: auto or auto:N with N in 1..{MAX_HOST_OBSTACLES}")
        return int(count)
    out: set[int] = set()
    for part in text.split(","):
        lo, sep, hi = part.strip().partition("-")
        if not lo.isdigit() or (sep and not hi.isdigit()):
            raise ValueError(f"--obstacles {text!r}: {part.strip()!r} is not an index ≥ 0 or a range such as 0-99")
        a, b = int(lo), int(hi) if sep else int(lo)
        if b < a:
            raise ValueError(f"--obstacles {text!r}: the range {part.strip()!r} runs backwards")
        if len(out) + b - a + 1 > MAX_HOST_OBSTACLES:
            raise ValueError(f"--obstacles {text!r}: more than {MAX_HOST_OBSTACLES} obstacles in one host")
        out.update(range(a, b + 1))
    return sorted(out)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m envopt.worker", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--policy", required=True, help="policy file from python -m envopt.export")
    p.add_argument("--world", required=True)
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--obstacle", help="the obstacle's index, or auto: the lowest one no other worker serves or claims (for replicas)")
    which.add_argument("--obstacles", help="a host of many obstacles: indices and ranges (0-99, 0,2,5-9), or auto:N (N claims)")
    connection.add_arguments(p, zenoh_config=True)
    p.add_argument("--round-ms", type=float, default=ROUND_MS, help=f"K > 1: wait this long for the neighbours' messages of a round (default {ROUND_MS})")
    p.add_argument("--gather-ms", type=float, default=GATHER_MS, help=f"a host: wait this long for its obstacles' observations of a step (default {GATHER_MS})")
    p.add_argument(
        "--tile-width",
        type=float,
        default=None,
        help="a scaled world (online.scale): read the own position within its tile of this width, m (PolicyFile.in_tiles)",
    )
    p.add_argument("--drop", type=float, default=0.0, help="fault injection: withhold each action with this probability")
    p.add_argument("--delay-ms", type=float, default=0.0, help="fault injection: send every action this much later")
    p.add_argument("--fault-seed", type=int, default=0, help="seed of the --drop draws")
    a = p.parse_args(argv)
    from ..policy import PolicyFile

    claims = []
    try:
        spec = a.obstacles if a.obstacles is not None else "auto" if a.obstacle == "auto" else None
        if spec is None:
            try:
                obstacles: list[int] | int = int(a.obstacle)
            except ValueError:
                raise ValueError(f"--obstacle {a.obstacle!r}: an index ≥ 0 or auto") from None
        else:
            obstacles = parse_obstacles(spec)
        policy = PolicyFile.load(a.policy)
        if spec is not None and spec.startswith("auto"):
            assert isinstance(obstacles, int)
            obstacles, claims = claim_obstacles(obstacles, a.endpoint, a.namespace, check_id("world", a.world), zenoh_config=a.zenoh_config)
        worker = Worker(
            policy,
            a.world,
            obstacles,
            a.endpoint,
            a.namespace,
            round_ms=a.round_ms,
            drop=a.drop,
            delay_ms=a.delay_ms,
            fault_seed=a.fault_seed,
            zenoh_config=a.zenoh_config,
            gather_ms=a.gather_ms,
            tile_width=a.tile_width,
        )
    except (ValueError, FileNotFoundError, OSError) as e:
        print(f"envopt.worker: {e}", file=sys.stderr)
        for c in claims:
            c.close()
        return 2
    except (TimeoutError, EnvOptError) as e:
        print(f"envopt.worker: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: worker.stop())
    try:
        status = worker.run()
    except zenoh.ZError as e:
        print(f"envopt.worker: {zenoh_reason(e)}", file=sys.stderr)
        status = 1
    finally:
        for c in claims:
            c.close()
    for row in worker.report():
        print(json.dumps(row), flush=True)
    return status


def run_in_process(
    policy_path: str,
    world: str,
    obstacles: int | Sequence[int],
    endpoint: str,
    namespace: str,
    reports: "multiprocessing.queues.Queue[dict] | None" = None,
    options: dict | None = None,
) -> None:
    """Entry point of a worker (or host) started by ``multiprocessing`` (the launcher's spawn
    context): the command line's behaviour, SIGTERM included, with the closing report of each
    obstacle put on ``reports`` (a multiprocessing queue) instead of stdout. ``options``: the
    :class:`Worker` keywords ``round_ms``, ``gather_ms``, ``drop``, ``delay_ms``, ``fault_seed``,
    ``tile_width``."""
    from ..policy import PolicyFile

    worker = Worker(PolicyFile.load(policy_path), world, obstacles, endpoint, namespace, **(options or {}))
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: worker.stop())
    status = worker.run()
    if reports is not None:
        for row in worker.report():
            reports.put(row)
    sys.exit(status)
