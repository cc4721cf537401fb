"""A zenoh router of its own, between hosts: ``python router.py LISTEN[,LISTEN…] [CONNECT[,CONNECT…] [CONFIG]]``.

``CONFIG`` is a zenoh configuration file (JSON5) to start from, e.g. for TLS.

It routes whatever passes (queries, replies, publications, liveliness) between the sessions that
connect to it and the routers it connects to; it knows nothing of envopt. Prints ``ready`` once
its session is open and ends on SIGTERM or SIGINT.
"""

import json
import signal
import sys

import zenoh


def main(argv: list[str]) -> int:
    listen = argv[1].split(",")
    connect = argv[2].split(",") if len(argv) > 2 and argv[2] else []
    conf = zenoh.Config.from_file(argv[3]) if len(argv) > 3 else zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM, signal.SIGINT})
    with zenoh.open(conf):
        print("ready", flush=True)
        signal.sigwait({signal.SIGTERM, signal.SIGINT})
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
