"""Steps one world with zero actions for a while, riding through an outage:
``python stepper.py ENDPOINT WORLD SEED SECONDS MAX_STEPS OUT.json``.

Every failure is recorded by its exception class; after one, the stepper asks the daemon where
the world is (``state``) and carries on from there, so that a step that was applied but whose
reply was lost is not applied twice. Writes the counts and the final state.
"""

import json
import sys
import time

import numpy as np
from envopt import Client
from envopt.errors import EnvOptError

CONFIG = "[online]\nobstacles = 3\nmax_steps = 5000\n"


def main(argv: list[str]) -> int:
    endpoint, world, seed, seconds, max_steps, out = argv[1], argv[2], int(argv[3]), float(argv[4]), int(argv[5]), argv[6]
    errors: dict[str, int] = {}
    ok_before = ok_after = 0
    with Client(endpoint, timeout=1.0, connect_timeout=20.0) as c:
        spec = c.create(world, "online_continuous", CONFIG)
        _, episode = c.reset(world, seed)
        step, done = 0, False
        actions = np.zeros((int(spec["obstacles"]), 2), np.float32)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            time.sleep(0.06)  # about 15 steps a second: the episode outlasts the outage
            if done or step >= max_steps:
                continue
            try:
                _, _, outcome = c.step(world, episode, step, actions)
                step += 1
                done = outcome["terminated"] or outcome["truncated"]
                if errors:
                    ok_after += 1
                else:
                    ok_before += 1
            except EnvOptError as e:
                errors[type(e).__name__] = errors.get(type(e).__name__, 0) + 1
                try:
                    s = c.state(world)
                    episode, step = s.episode, s.step
                except EnvOptError as e2:
                    errors[type(e2).__name__] = errors.get(type(e2).__name__, 0) + 1
        s = c.state(world)
        c.close_world(world)
    record = {
        "ok_before": ok_before,
        "ok_after": ok_after,
        "errors": errors,
        "episode": s.episode,
        "step": s.step,
        "agents": s.agents.tolist(),
        "obstacles": s.obstacles.tolist(),
    }
    with open(out, "w") as fh:
        json.dump(record, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
