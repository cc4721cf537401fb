"""A learner that creates worlds and then waits to be killed: ``python holder.py ENDPOINT OWNER N PREFIX [--commands]``.

``OWNER`` is the lease holder (``-``: the session's own id). Prints ``ready`` once its ``N``
worlds (``PREFIX0`` …) exist. With ``--commands`` it then reads lines from stdin: ``step``
resets and steps ``PREFIX0`` and prints ``ok`` or the exception's class and message.
"""

import sys
import time

import numpy as np
from envopt import Client, DaemonUnavailable


def step(client: Client, world: str) -> str:
    """``ok`` or the error of a reset and a step of ``world``. Right after a pause the session may
    still be reconnecting (zenoh does it by itself, within about a second): DaemonUnavailable is
    retried for up to 5 s, as a learner's next step would be."""
    deadline = time.monotonic() + 5.0
    while True:
        try:
            obs, episode = client.reset(world, 0)
            client.step(world, episode, 0, np.zeros((obs.shape[0], 2), np.float32))
            return "ok"
        except DaemonUnavailable:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)
        except Exception as e:
            return f"{type(e).__name__}: {e}"


def main(argv: list[str]) -> int:
    endpoint, owner, n, prefix = argv[1], argv[2], int(argv[3]), argv[4]
    client = Client(endpoint, owner=None if owner == "-" else owner)
    for k in range(n):
        client.create(f"{prefix}{k}", "online_continuous")
    print("ready", flush=True)
    if argv[5:] != ["--commands"]:
        time.sleep(3600)
        return 0
    for line in sys.stdin:
        if line.strip() == "step":
            print(step(client, f"{prefix}0"), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
