"""Decentralized lockstep step latency across hosts (network namespaces, through a second
zenoh router) against the same on loopback, in the same run.

Across: the daemon, a zenoh router, the learner's probe and the workers each in a network
namespace of their own, as in ``tests/multihost/test_netns.py``. The learner and the workers
reach the daemon only through the router, so every observation and action takes two router
hops. Loopback: the same processes on 127.0.0.1, with the daemon as the only router. One
worker process per obstacle (``python -m envopt.worker``, a random torch-free policy). The
step time is the interval between obstacle 0's consecutive observations
(``tests/multihost/lockstep_probe.py``). Rounds of ``--episodes`` episodes alternate between
the two set-ups. Needs root and ``ip netns``; prints a ``skipped`` line otherwise. One JSON line
per round and a summary line.

ENVOPT_BIN=target/release/envopt python clients/python/bench/netns_lockstep.py [--obstacles 10] [--rounds 3] [--episodes 2] [--max-steps 100]
"""

import argparse
import json
import pathlib
import subprocess
import sys
import tempfile

import numpy as np

TESTS = pathlib.Path(__file__).resolve().parents[3] / "tests"
sys.path[:0] = [str(TESTS), str(TESTS / "multihost")]

import test_netns as mh  # noqa: E402
from _report import quantile_summary  # noqa: E402

from conftest import BIN, PY, online_spec, random_policy_file  # noqa: E402
from envopt.daemon import free_endpoint  # noqa: E402

PROBE = TESTS / "multihost" / "lockstep_probe.py"


def probe(argv: list[str]) -> subprocess.Popen:
    p = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    line = p.stdout.readline().strip()
    if line != "ready":
        raise RuntimeError(f"the probe did not start: {line!r}")
    return p


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--obstacles", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--max-steps", type=int, default=100)
    a = ap.parse_args()
    if mh.REASON is not None:
        print(json.dumps({"bench": "netns_lockstep", "skipped": mh.REASON}))
        return 0
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="envopt-netns-bench-"))
    net = mh.Net(tmp)
    procs: list[subprocess.Popen] = []
    try:
        local_ep = free_endpoint()
        procs.append(subprocess.Popen([str(BIN), "serve", "--listen", local_ep, "--no-state"], stderr=subprocess.DEVNULL))
        policy = random_policy_file(tmp / "p.npz", online_spec(local_ep, a.obstacles), seed=3)
        net.start("daemon", [str(BIN), "serve", "--listen", mh.DAEMON_EP, "--no-state"], "daemon.log")
        net.start("router", [PY, str(mh.HERE / "router.py"), f"{mh.LEARNER_EP},{mh.WORKER_EP}", mh.DAEMON_EP], "router.log", ready="ready")

        def worker(ep: str, j: int) -> list[str]:
            return [PY, "-m", "envopt.worker", "--policy", str(policy), "--world", "bench", "--obstacle", str(j), "--endpoint", ep]

        probes = {}
        for j in range(a.obstacles):
            procs.append(subprocess.Popen(worker(local_ep, j), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            net.start("workers", worker(mh.WORKER_EP, j), f"worker{j}.log")
        probe_args = ["bench", str(a.obstacles), str(a.max_steps)]
        probes["loopback"] = probe([PY, str(PROBE), local_ep, *probe_args])
        probes["across"] = probe(mh.in_ns("learner", [PY, str(PROBE), mh.LEARNER_EP, *probe_args]))
        procs += probes.values()
        got: dict[str, list[float]] = {"loopback": [], "across": []}
        for r in range(a.rounds):
            for name, p in probes.items():
                p.stdin.write(f"run {1000 + 10 * r} {a.episodes}\n")
                p.stdin.flush()
                row = json.loads(p.stdout.readline())
                got[name] += row["intervals_ms"]
                print(
                    json.dumps({"round": r, "setup": name, "step_p50_ms": round(float(np.median(row["intervals_ms"])), 3), "defaulted": row["defaulted"]}),
                    flush=True,
                )
        for p in probes.values():
            p.stdin.close()
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
        net.close()
    summary = {"bench": "netns_lockstep", "obstacles": a.obstacles, "steps_each": len(got["loopback"])}
    print(json.dumps(summary | quantile_summary(got, "loopback", "across")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
