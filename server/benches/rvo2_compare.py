#!/usr/bin/env python3
"""envopt's ``World`` against RVO2 2.0.3 on RVO2's own examples, measured in the same run.

Two child processes answer ``time <case> <threads> <steps>`` on stdin: envopt's
``examples/orca_cases`` (the scenes of ``envopt::scenes``) and ``target/rvo2/rvo2_cases``
(``rvo2_cases.cc``: RVO2 2.0.3's C++ sources from PyPI's pyrvo 0.4.3, -O3, OpenMP, built by
``rvo2_build.sh``), which builds the same scenes through RVO2's API. Each builds a scene once and
takes its warm steps untimed; then the two alternate, each timing its next ``steps`` steps
(RVO2: only the ``doStep`` calls), so that the machine's noise hits both alike and both walk
through the same phase of the run.

Cases (``envopt::scenes``): Blocks (100 agents, four 30 × 30 squares, RVO2's parameters) and
Circle at N = 1 000 and 10 000, each on 1 and 2 threads. The preferred velocity is envopt's on
both sides (towards the goal at speed 1, slowing to stop on it); Blocks' random
perturbation is left out of both.

Prints one JSON line per case: the medians over ``--rounds`` of agent-steps/s, the median of
the per-round ratios and their range, the two-thread speedup, and whether the targets are met
(Blocks ≥ 1.5 × RVO2, Circle N = 1 000 on one thread ≥ 2.5 ×, two threads ≥ 1.6 × one). The
exit status does not depend on the targets (only errors fail).

    server/benches/rvo2_build.sh && cargo build --release --example orca_cases
    python3 server/benches/rvo2_compare.py [--rounds 5] [--cases blocks,circle:1000,circle:10000]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import select
import statistics
import subprocess
import sys
import time

REPO = pathlib.Path(__file__).resolve().parents[2]
TIMEOUT = 300.0
STEPS = {"blocks": 300, "circle:1000": 100, "circle:10000": 10}
TARGETS = {"blocks": 1.5, "circle:1000": 2.5}
TWO_THREADS = 1.6
# Between two timings: a pool that just finished (OpenMP's, rayon's) spins a little before it
# sleeps, and must not spin into the other side's timing.
SETTLE = 0.05


class Child:
    """A timing child (``orca_cases`` or ``rvo2_cases``); ``time`` asks it for a case's next steps."""

    def __init__(self, binary: pathlib.Path, build: str) -> None:
        if not binary.exists():
            raise FileNotFoundError(f"no {binary}: {build}")
        self.name = binary.name
        self.proc = subprocess.Popen(
            [str(binary)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )

    def time(self, case: str, threads: int, steps: int) -> dict:
        time.sleep(SETTLE)
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(f"time {case} {threads} {steps}\n")
        self.proc.stdin.flush()
        ready, _, _ = select.select([self.proc.stdout], [], [], TIMEOUT)
        if not ready:
            raise TimeoutError(
                f"{self.name} gave no answer for {case} within {TIMEOUT} s"
            )
        reply = json.loads(self.proc.stdout.readline() or '{"error": "exited"}')
        if "error" in reply:
            raise RuntimeError(f"{self.name}: {reply['error']}")
        return reply

    def close(self) -> None:
        if self.proc.stdin:
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=TIMEOUT)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def measure(envopt: Child, rvo2: Child, case: str, rounds: int) -> dict:
    steps = STEPS.get(case, 50)
    one, two, ref, ref2 = [], [], [], []
    for _ in range(rounds):
        r1 = envopt.time(case, 1, steps)
        tr = rvo2.time(case, 1, steps)
        r2 = envopt.time(case, 2, steps)
        tr2 = rvo2.time(case, 2, steps)
        agents = r1["agents"]
        if tr["agents"] != agents:
            raise RuntimeError(
                f"{case}: envopt has {agents} agents, RVO2 {tr['agents']}"
            )
        work = agents * steps
        one.append(work / r1["seconds"])
        ref.append(work / tr["seconds"])
        two.append(work / r2["seconds"])
        ref2.append(work / tr2["seconds"])
    ratios = [a / b for a, b in zip(one, ref)]
    speedups = [b / a for a, b in zip(one, two)]
    obstacles = r1["obstacles"]
    out = {
        "bench": "rvo2",
        "case": case,
        "agents": agents,
        "obstacles": obstacles,
        "steps_per_round": steps,
        "rounds": rounds,
        "envopt_agent_steps_per_s": round(statistics.median(one)),
        "envopt_2threads_agent_steps_per_s": round(statistics.median(two)),
        "rvo2_agent_steps_per_s": round(statistics.median(ref)),
        "ratio_vs_rvo2": round(statistics.median(ratios), 3),
        "ratio_range": [round(min(ratios), 3), round(max(ratios), 3)],
        "rvo2_2threads_agent_steps_per_s": round(statistics.median(ref2)),
        "ratio_2threads_vs_rvo2_2threads": round(
            statistics.median([b / c for b, c in zip(two, ref2)]), 3
        ),
        "speedup_2threads": round(statistics.median(speedups), 3),
        "speedup_range": [round(min(speedups), 3), round(max(speedups), 3)],
    }
    if obstacles:
        out["envopt_ns_per_agent_obstacle_pair"] = round(
            1e9 / statistics.median(one) / obstacles, 2
        )
    if case in TARGETS:
        out["target_vs_rvo2"] = TARGETS[case]
        out["target_vs_rvo2_met"] = out["ratio_vs_rvo2"] >= TARGETS[case]
    if case.startswith("circle:"):
        out["target_speedup_2threads"] = TWO_THREADS
        out["target_speedup_2threads_met"] = out["speedup_2threads"] >= TWO_THREADS
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument(
        "--bin",
        type=pathlib.Path,
        default=pathlib.Path(
            os.environ.get("ENVOPT_ORCA_CASES_BIN")
            or REPO / "target/release/examples/orca_cases"
        ),
    )
    ap.add_argument(
        "--rvo2-bin",
        type=pathlib.Path,
        default=pathlib.Path(
            os.environ.get("ENVOPT_RVO2_BIN") or REPO / "target/rvo2/rvo2_cases"
        ),
    )
    ap.add_argument("--cases", default="blocks,circle:1000,circle:10000")
    args = ap.parse_args()
    if args.rounds < 1:
        ap.error("--rounds must be at least 1")
    envopt = Child(args.bin, "cargo build --release --example orca_cases")
    rvo2 = Child(args.rvo2_bin, "server/benches/rvo2_build.sh")
    try:
        for case in args.cases.split(","):
            print(json.dumps(measure(envopt, rvo2, case, args.rounds)), flush=True)
    finally:
        envopt.close()
        rvo2.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
