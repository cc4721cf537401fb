"""What a worker host pays to receive a step's observations, by how zenoh hands them over.

A publisher process puts N samples of 700 bytes (an observation's size) on N keys, as the daemon
puts a step's observations, and waits for one answer; a receiver process subscribes to the N
keys and answers once it holds all N. The round trip is timed at the publisher (p50, p90 over
``--rounds`` rounds), through the daemon's router over TCP, for each way of receiving:

- ``callback``: a callback per key, run in zenoh's thread (``indirect=False``), storing the bytes
  under a lock and waking the receiver's thread at the N-th (what a host did before);
- ``channel``: a ring channel per key that zenoh's thread fills without Python, and one callback
  (the last key's) that wakes the receiver, which then empties the channels with ``try_recv``
  (what ``decentralized.worker.Inbox`` does).

The two alternate ``--repeats`` times; one JSON line per run, then one with the medians and the
ratio of each repeat's pair.

ENVOPT_BIN=target/release/envopt python clients/python/bench/receive.py [--samples 18] [--rounds 3000] [--repeats 3]
"""

import argparse
import json
import subprocess
import sys
import threading
import time

import numpy as np
import zenoh

PAYLOAD = b"x" * 700


def publisher(endpoint: str, n: int, rounds: int) -> dict:
    from envopt.client import open_session, zenoh_config

    s = open_session(zenoh_config(endpoint))
    try:
        pubs = [s.declare_publisher(f"bench/receive/{j}", congestion_control=zenoh.CongestionControl.BLOCK) for j in range(n)]
        answered = threading.Event()
        ready = threading.Event()

        def on_answer(sample: zenoh.Sample) -> None:
            (ready if sample.payload.to_bytes() == b"ready" else answered).set()

        _sub = s.declare_subscriber("bench/receive/answer", zenoh.handlers.Callback(on_answer, indirect=False))
        if not ready.wait(30):
            raise TimeoutError("the receiver did not come up within 30 s")
        time.sleep(0.5)
        rts = []
        for _ in range(rounds):
            answered.clear()
            t = time.perf_counter()
            for p in pubs:
                p.put(PAYLOAD)
            if not answered.wait(5):
                raise TimeoutError("no answer within 5 s")
            rts.append(time.perf_counter() - t)
        return {"round_trip_p50_us": float(np.median(rts)) * 1e6, "round_trip_p90_us": float(np.percentile(rts, 90)) * 1e6}
    finally:
        s.close()


def receiver(endpoint: str, n: int, way: str, seconds: float) -> None:
    from envopt.client import open_session, zenoh_config

    s = open_session(zenoh_config(endpoint))
    answer = s.declare_publisher("bench/receive/answer", congestion_control=zenoh.CongestionControl.BLOCK)
    cv = threading.Condition()
    got: dict[int, bytes] = {}

    def store(j: int, payload: bytes) -> None:
        with cv:
            got[j] = payload
            if j == n - 1 if way == "channel" else len(got) == n:
                cv.notify()

    keep = []
    channels = []
    for j in range(n):
        key = f"bench/receive/{j}"
        if way == "callback" or j == n - 1:
            keep.append(s.declare_subscriber(key, zenoh.handlers.Callback(lambda x, j=j: store(j, x.payload.to_bytes()), indirect=False)))
        else:
            sub = s.declare_subscriber(key, zenoh.handlers.RingChannel(8))
            keep.append(sub)
            channels.append((j, sub.handler))
    answer.put(b"ready")
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        with cv:
            if n - 1 not in got:
                cv.wait(0.2)
            for j, ch in channels:
                sample = ch.try_recv()
                while sample is not None:
                    got[j] = sample.payload.to_bytes()
                    sample = ch.try_recv()
            done = len(got) == n
            if done:
                got.clear()
        if done:
            answer.put(b"ok")
    s.close()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--samples", type=int, default=18)
    p.add_argument("--rounds", type=int, default=3000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--role", choices=["receiver"], help=argparse.SUPPRESS)
    p.add_argument("--way", choices=["callback", "channel"], help=argparse.SUPPRESS)
    p.add_argument("--endpoint", help=argparse.SUPPRESS)
    p.add_argument("--seconds", type=float, default=120.0, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.role == "receiver":
        receiver(a.endpoint, a.samples, a.way, a.seconds)
        return
    from envopt.daemon import SpawnedDaemon

    daemon = SpawnedDaemon("--no-state")
    daemon.wait_ready()
    rows: dict[str, list[float]] = {"callback": [], "channel": []}
    try:
        for k in range(a.repeats):
            for way in ("callback", "channel"):
                argv = [sys.executable, __file__, "--role", "receiver", "--way", way, "--endpoint", daemon.endpoint, "--samples", str(a.samples)]
                r = subprocess.Popen(argv)
                try:
                    row = {
                        "bench": "receive",
                        "way": way,
                        "repeat": k,
                        "samples": a.samples,
                        "rounds": a.rounds,
                        **publisher(daemon.endpoint, a.samples, a.rounds),
                    }
                finally:
                    r.kill()
                    r.wait(10)
                rows[way].append(row["round_trip_p50_us"])
                print(json.dumps({k: round(v, 1) if isinstance(v, float) else v for k, v in row.items()}), flush=True)
    finally:
        daemon.stop()
    ratios = [c / b for b, c in zip(rows["callback"], rows["channel"], strict=True)]
    summary = {
        "bench": "receive_summary",
        "samples": a.samples,
        "callback_p50_us_median": round(float(np.median(rows["callback"])), 1),
        "channel_p50_us_median": round(float(np.median(rows["channel"])), 1),
        "channel_over_callback_median": round(float(np.median(ratios)), 3),
        "channel_over_callback_range": [round(min(ratios), 3), round(max(ratios), 3)],
    }
    print(json.dumps(summary), flush=True)


if __name__ == "__main__":
    main()
