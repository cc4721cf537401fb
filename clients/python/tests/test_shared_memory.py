"""Replies through zenoh's shared memory, read by a process that stopped while it held them.

zenoh hands a large reply (from 3 KB) to a client on the same host in a shared-memory buffer.
The daemon takes a buffer back once the client's watchdog has not confirmed it for ~100 ms, and
reuses it. A client stopped while it holds a reply would then read another message's bytes: the
client checks the buffer after copying it out (``envopt.client.payload_bytes``)."""

import json
import signal
import subprocess
import sys
import time

import numpy as np

from conftest import stop_process
from envopt import Client

WORLDS = 32  # a step reply of ~130 KB: 130 of them fill zenoh's 16 MB pool

# Holds one step reply without reading it, says so, waits for a line on stdin, then reads it.
HOLDER = r"""
import json, sys
import numpy as np
from envopt import Client
from envopt import protocol as P
from envopt.client import payload_bytes

endpoint, worlds, rows = sys.argv[1], sys.argv[2].split(","), int(sys.argv[3])
c = Client(endpoint, timeout=10.0)
key, frame = c.step_batch_request(worlds, [int(sys.argv[4])] * len(worlds), [0] * len(worlds), np.zeros((rows * len(worlds), 2), np.float32))
reply = c.session.get(key, payload=P.encode(frame), timeout=10.0).recv()
before = reply.ok.payload.to_bytes()
shm = reply.ok.payload.as_shm()
print(json.dumps({"bytes": len(before), "shm": shm is not None}), flush=True)
sys.stdin.readline()
after = payload_bytes(reply.ok.payload)
print(json.dumps({"checked": after is not None, "same": reply.ok.payload.to_bytes() == before}), flush=True)
"""


def test_a_reply_whose_buffer_was_taken_back_while_its_reader_stopped_is_not_read(daemon):
    with Client(daemon.endpoint, timeout=10.0) as c:
        mine = [f"held-{k}" for k in range(WORLDS)]
        churn = [f"churn-{k}" for k in range(WORLDS)]
        episode = {}
        for w in mine + churn:
            c.create(w, "online_continuous", config="[online]\nmax_steps = 100000\n")
            episode[w] = c.reset(w, 1)[1]
        assert len(set(episode.values())) == 1, episode
        rows = int(c.spec(mine[0])["obstacles"])
        holder = subprocess.Popen(
            [sys.executable, "-c", HOLDER, daemon.endpoint, ",".join(mine), str(rows), str(episode[mine[0]])],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            assert holder.stdout is not None and holder.stdin is not None
            held = json.loads(holder.stdout.readline() or "{}")
            assert held.get("shm") is True, (held, holder.stderr.read() if holder.poll() is not None else "")
            assert held["bytes"] > 100_000, held
            stop_process(holder)
            time.sleep(0.5)  # several of the watchdog's 100 ms periods without a confirmation
            zero = np.zeros((rows * WORLDS, 2), np.float32)
            for step in range(300):  # ~40 MB of replies: the pool fills, and is collected
                c.step_many([(w, episode[w], step) for w in churn], zero)
            holder.send_signal(signal.SIGCONT)
            holder.stdin.write("go\n")
            holder.stdin.flush()
            out, err = holder.communicate(timeout=30)
        finally:
            holder.kill()
            holder.wait(10)
        read = json.loads(out.strip().splitlines()[-1])
        # The buffer was taken back: its bytes are refused, not handed on as the reply.
        assert read["checked"] is False, (read, err[-2000:])
