"""Step latency over mutual TLS against plain TCP, to the same daemon in the same run.

The daemon listens on a TCP and a TLS endpoint (``--zenoh-config``, certificates made by
``openssl`` in a temporary folder, as the TLS tests make them), shared memory off: across
hosts there is none. Two clients step one world each (``--obstacles``), in alternating blocks
of ``--steps``, ``--rounds`` times. Prints one JSON line per block and a summary line with
p50 and p90 of each and their ratios.

ENVOPT_BIN=target/release/envopt python clients/python/bench/tls.py [--obstacles 10] [--rounds 5] [--steps 300]
"""

import argparse
import json
import pathlib
import sys
import tempfile
import time

import numpy as np

from envopt import Client
from envopt.acl import client_config
from envopt.daemon import SpawnedDaemon, free_endpoint

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[3] / "tests" / "security"))
import certs  # noqa: E402
from _report import quantile_summary  # noqa: E402


def latencies(client: Client, world: str, steps: int) -> list[float]:
    obs, episode = client.reset(world, 0)
    zero = np.zeros((obs.shape[0], 2), np.float32)
    out, step = [], 0
    for _ in range(steps):
        t = time.perf_counter()
        _, _, outcome = client.step(world, episode, step, zero)
        out.append(time.perf_counter() - t)
        step += 1
        if outcome["terminated"] or outcome["truncated"]:
            obs, episode = client.reset(world, step)
            step = 0
    return out


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--obstacles", type=int, default=10)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--steps", type=int, default=300)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = pathlib.Path(tmp)
        pki = certs.make_pki(folder)
        learner = pki.client("learner")
        tls_ep, tcp_ep = free_endpoint().replace("tcp/", "tls/"), free_endpoint()
        daemon_file = folder / "daemon.json5"
        tls = {
            "root_ca_certificate": str(pki.ca.cert),
            "listen_certificate": str(pki.daemon.cert),
            "listen_private_key": str(pki.daemon.key),
            "enable_mtls": True,
        }
        daemon_file.write_text(json.dumps({"transport": {"link": {"tls": tls}}}))
        client_file = folder / "learner.json5"
        client_file.write_text(json.dumps(client_config(str(pki.ca.cert), str(learner.cert), str(learner.key))))
        d = SpawnedDaemon("--listen", tls_ep, "--zenoh-config", str(daemon_file), "--no-state", "--no-shared-memory", endpoint=tcp_ep)
        try:
            d.wait_ready()
            clients = {"tcp": Client(tcp_ep), "tls": Client(tls_ep, zenoh_config=client_file)}
            config = f"[online]\nobstacles = {a.obstacles}\n"
            for name, c in clients.items():
                c.create(name, "online_continuous", config)
            samples: dict[str, list[float]] = {"tcp": [], "tls": []}
            for r in range(a.rounds):
                for name, c in clients.items():
                    got = latencies(c, name, a.steps)
                    samples[name] += got
                    print(json.dumps({"round": r, "link": name, "p50_ms": round(float(np.median(got)) * 1e3, 3)}), flush=True)
            for c in clients.values():
                c.close()
        finally:
            d.stop()
    summary = {"bench": "tls_vs_tcp_step_latency", "obstacles": a.obstacles, "steps_each": len(samples["tcp"]), "shared_memory": False}
    print(json.dumps(summary | quantile_summary(samples, "tcp", "tls", scale=1e3)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
