"""Times a lockstep world's steps from a learner's host: ``python lockstep_probe.py ENDPOINT WORLD OBSTACLES MAX_STEPS``.

Creates the lockstep world (5 s deadline, so that a step never waits for it while every
worker answers), waits for every obstacle's worker token, prints ``ready``, then for each line
``run SEED EPISODES`` on stdin runs that many episodes and prints one JSON line: the intervals
between obstacle 0's consecutive observation messages (one lockstep step each: all actions in,
the world stepped, the observations out) and the steps defaulted. Ends at end of input.
"""

import json
import sys
import threading
import time

from envopt import Client
from envopt import protocol as P


def main(argv: list[str]) -> int:
    endpoint, world, obstacles, max_steps = argv[1], argv[2], int(argv[3]), int(argv[4])
    client = Client(endpoint, connect_timeout=30.0)
    client.create(world, "online_continuous", f"[online]\nobstacles = {obstacles}\nmax_steps = {max_steps}\n", mode="lockstep", deadline_ms=5000)
    ns = client.namespace
    deadline = time.monotonic() + 120
    while len(list(client.session.liveliness().get(f"envopt/{ns}/{world}/worker/*", timeout=2.0))) < obstacles:
        if time.monotonic() > deadline:
            raise TimeoutError("the workers' tokens did not all appear")
        time.sleep(0.2)
    arrivals: list[tuple[int, int, float]] = []
    summaries: dict[int, dict] = {}
    done = threading.Event()

    def on_obs(s) -> None:
        f = P.decode(s.payload.to_bytes())
        arrivals.append((f.episode, f.step, time.perf_counter()))

    def on_episode(s) -> None:
        f = P.decode(s.payload.to_bytes())
        summaries[f.episode] = f.body["summary"]
        done.set()

    subs = [
        client.session.declare_subscriber(P.observation_key(ns, world, 0), on_obs),
        client.session.declare_subscriber(f"envopt/{ns}/{world}/episode", on_episode),
    ]
    print("ready", flush=True)
    for line in sys.stdin:
        _, seed, episodes = line.split()
        arrivals.clear()
        ids = []
        for e in range(int(episodes)):
            done.clear()
            _, episode = client.reset(world, int(seed) + e)
            ids.append(episode)
            while episode not in summaries:
                if not done.wait(120):
                    raise TimeoutError(f"episode {episode} did not end")
                done.clear()
        by_episode: dict[int, list[float]] = {}
        for ep, _, t in sorted(arrivals):
            by_episode.setdefault(ep, []).append(t)
        intervals = [(b - a) * 1e3 for ts in by_episode.values() for a, b in zip(ts, ts[1:], strict=False)]
        print(json.dumps({"intervals_ms": intervals, "defaulted": sum(sum(summaries[i]["defaulted"]) for i in ids)}), flush=True)
    for s in subs:
        s.undeclare()
    client.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
