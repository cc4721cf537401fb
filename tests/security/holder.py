"""A learner that creates worlds and then waits to be killed: ``python holder.py ENDPOINT OWNER N PREFIX``.

``OWNER`` is the lease holder (``-``: the session's own id). Prints ``ready`` once its ``N``
worlds (``PREFIX0`` …) exist.
"""

import sys
import time

from envopt import Client


def main(argv: list[str]) -> int:
    endpoint, owner, n, prefix = argv[1], argv[2], int(argv[3]), argv[4]
    client = Client(endpoint, owner=None if owner == "-" else owner)
    for k in range(n):
        client.create(f"{prefix}{k}", "online_continuous")
    print("ready", flush=True)
    time.sleep(3600)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
