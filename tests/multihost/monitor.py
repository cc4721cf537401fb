"""Records a world's observation and action messages from a host of its own:
``python monitor.py ENDPOINT WORLD OUT.pickle``.

Subscribes (``tests/test_message_passing.py``'s ``Monitor``) to every observation the daemon
sends and every action the workers send, prints ``ready``, and on SIGTERM or SIGINT writes what
it saw (``{"obs": …, "act": …}``, by (episode, step) and obstacle, as ``Monitor`` holds them)
to ``OUT.pickle`` and ends; the test compares it with the centralized forward pass.
"""

import pathlib
import pickle
import signal
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from envopt import Client  # noqa: E402

from test_message_passing import Monitor  # noqa: E402


def main(argv: list[str]) -> int:
    endpoint, world, out = argv[1], argv[2], argv[3]
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM, signal.SIGINT})
    # Monitor's own client waits 5 s for the daemon; two hops away, wait for it longer first.
    Client(endpoint, connect_timeout=30.0).close()
    monitor = Monitor(endpoint, world)
    print("ready", flush=True)
    signal.sigwait({signal.SIGTERM, signal.SIGINT})
    monitor.close()
    with open(out, "wb") as fh:
        pickle.dump({"obs": dict(monitor.obs), "act": dict(monitor.act)}, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
