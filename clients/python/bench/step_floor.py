"""A 64-world ``EnvOptEnv.step`` against its floor, measured in the same run.

The floor is what no implementation of this step can avoid:
(a) a raw zenoh query from Python with a real step's request and reply sizes, to a Rust
    queryable (``z_floor``) that answers at once with a prepared payload, through the same client
    config and the same query style as ``envopt.client.Client`` (callback handler + Event);
(b) the simulator's own time for the 64 world-steps (``WorldEntry::parse_actions`` + ``apply``
    in ``z_floor``, observations and state hashes included, random actions as here), stepped at
    the daemon's parallelism: on rayon's pool over both cores, by the daemon's own rule
    (``PARALLEL_WORK``), as its batched step runs them;
(c) ``numpy.frombuffer`` of the reply into the observation shape.

The sizes come from the live env (its request encoded as the env encodes it, its reply's length),
never from constants: the protocol changes. Samples of the env, the query, the simulator and
frombuffer alternate (``--rounds`` of ``--steps`` each), so that the machine's noise hits them
alike. Prints one JSON line per round and a summary line; ``target_met`` says whether
env p50 ≤ 1.4 × floor, and the exit status does not depend on it (only errors fail).

ENVOPT_BIN=target/release/envopt ENVOPT_FLOOR_BIN=target/release/examples/z_floor \
    python clients/python/bench/step_floor.py [--worlds 64] [--rounds 5] [--steps 300]
"""

import argparse
import json
import os
import pathlib
import select
import signal
import subprocess
import sys
import threading
import time
import warnings

import numpy as np
import torch

warnings.filterwarnings("ignore")

import zenoh  # noqa: E402

from envopt import protocol as P  # noqa: E402
from envopt.client import zenoh_config  # noqa: E402
from envopt.daemon import SpawnedDaemon, _die_with_parent, free_endpoint  # noqa: E402
from envopt.torchrl import EnvOptEnv  # noqa: E402

TARGET = 1.4
TIMEOUT = 10.0
REPO = pathlib.Path(__file__).resolve().parents[3]


class FloorServer:
    """A ``z_floor`` child on a free port; ``info`` is its start-up JSON line."""

    def __init__(self, worlds: int, obstacles: int) -> None:
        binary = pathlib.Path(os.environ.get("ENVOPT_FLOOR_BIN") or REPO / "target" / "release" / "examples" / "z_floor")
        if not binary.exists():
            raise FileNotFoundError(f"no z_floor at {binary}: build it (cargo build --release --example z_floor) or set ENVOPT_FLOOR_BIN")
        self.endpoint = free_endpoint()
        # stdin stays open while we live: z_floor exits when it closes (and on our death).
        self.proc = subprocess.Popen(
            [str(binary), "--listen", self.endpoint, "--worlds", str(worlds), "--obstacles", str(obstacles), "--random-actions"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            preexec_fn=_die_with_parent,
        )
        try:
            self.info = json.loads(self._line(60.0))
        except BaseException:
            self.stop()
            raise

    def _line(self, timeout: float) -> bytes:
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        if not ready:
            raise TimeoutError(f"z_floor printed nothing within {timeout} s")
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"z_floor exited with status {self.proc.wait(TIMEOUT)} before it served")
        return line

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.close()
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)


def query(session: zenoh.Session, key: str, payload: bytes, timeout: float = TIMEOUT) -> bytes:
    """One query as ``Client._send`` / ``_receive`` make it; the first reply's bytes."""
    got, box = threading.Event(), []

    def on_reply(r):
        if not box:
            box.append(r)
            got.set()

    handler = zenoh.handlers.Callback(on_reply, got.set, indirect=False)
    session.get(key, payload=payload, timeout=timeout, congestion_control=zenoh.CongestionControl.BLOCK, handler=handler)
    if not got.wait(timeout + 0.5):
        raise TimeoutError(f"no reply from {key} within {timeout} s")
    if not box:
        raise RuntimeError(f"{key}: the query completed without a reply")
    if box[0].ok is None:
        raise RuntimeError(f"{key}: error reply {box[0].err.payload.to_bytes()!r}")
    return box[0].ok.payload.to_bytes()


def step_sizes(env: EnvOptEnv, td) -> tuple[int, int, object]:
    """(request bytes, reply bytes) of one real step of ``env``, all worlds live, and the
    tensordict to go on from; the client's plumbing is wrapped for this one step only."""
    c, sizes, steps = env.client, {}, set()
    send, receive = c._send, c._receive

    def _send(key, frame, timeout):
        pending = send(key, frame, timeout)
        if frame.kind == "step":
            sizes["request"] = len(P.encode(frame))
            steps.add(id(pending))
        return pending

    def _receive(key, pending, deadline, timeout):
        f = receive(key, pending, deadline, timeout)
        if id(pending) in steps:
            sizes["reply"] = len(pending[1][0].ok.payload.to_bytes())
        return f

    c._send, c._receive = _send, _receive
    try:
        _, td = env.step_and_maybe_reset(td)
    finally:
        del c._send, c._receive
    if set(sizes) != {"request", "reply"}:
        raise RuntimeError(f"no step request seen in EnvOptEnv.step (saw {sizes})")
    return sizes["request"], sizes["reply"], td


def p50(v) -> float:
    return float(np.median(v))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--worlds", type=int, default=64)
    p.add_argument("--obstacles", type=int, default=10)
    p.add_argument("--rounds", type=int, default=5, help="alternating samples of each part")
    p.add_argument("--steps", type=int, default=300, help="steps (or queries) per sample")
    # One intra-op thread: the daemon needs the other core while the env waits for its reply, and
    # torch's second thread only competes with it over the step's small tensors.
    p.add_argument("--torch-threads", type=int, default=1)
    a = p.parse_args()
    # SIGTERM unwinds like Ctrl-C, so the children are stopped.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    torch.set_num_threads(a.torch_threads)
    daemon = floor = env = session = None
    t_start = time.perf_counter()
    try:
        daemon = SpawnedDaemon("--no-state")
        floor = FloorServer(a.worlds, a.obstacles)
        env = EnvOptEnv(num_worlds=a.worlds, obstacles=a.obstacles, endpoint=daemon.endpoint, timeout=TIMEOUT)
        env.set_seed(0)
        B, M, D = a.worlds, env.num_obstacles, env.observation_width
        high = float(env.world_spec["action"]["high"])
        gen = torch.Generator().manual_seed(0)

        def with_actions(td):
            return td.set(("obstacles", "action"), (torch.rand(B, M, 2, generator=gen) * 2 - 1) * high)

        td = with_actions(env.reset())
        request_bytes, reply_bytes, td = step_sizes(env, td)
        if reply_bytes < B * M * D * 4:
            raise RuntimeError(f"a step reply of {reply_bytes} bytes cannot hold {B}×{M}×{D} f32 observations")

        deadline = time.monotonic() + TIMEOUT
        while session is None:
            try:
                session = zenoh.open(zenoh_config(floor.endpoint))
            except zenoh.ZError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        key, sim_key = floor.info["key"], floor.info["sim_key"]
        payload = reply_bytes.to_bytes(8, "little") + bytes(max(request_bytes - 8, 0))
        reply = query(session, key, payload)
        if len(reply) != reply_bytes:
            raise RuntimeError(f"z_floor replied {len(reply)} bytes, asked for {reply_bytes}")

        timing = env.timing
        env_parts: dict[str, list[float]] = {"request": [], "client": [], "reset": [], "torchrl": []}

        def env_sample(n):
            nonlocal td
            out = []
            for _ in range(n):
                td = with_actions(td)
                before = (timing["request_s"], timing["step_s"], timing["reset_s"])
                t = time.perf_counter()
                _, td = env.step_and_maybe_reset(td)
                total = time.perf_counter() - t
                out.append(total)
                request, step, reset = (timing[k] - b for k, b in zip(("request_s", "step_s", "reset_s"), before, strict=True))
                env_parts["request"].append(request)
                env_parts["client"].append(step - request)
                env_parts["reset"].append(reset)
                env_parts["torchrl"].append(total - step - reset)
            return out

        def query_sample(n):
            out = []
            for _ in range(n):
                t = time.perf_counter()
                query(session, key, payload)
                out.append(time.perf_counter() - t)
            return out

        def frombuffer_sample(n):
            out = []
            for _ in range(n):
                t = time.perf_counter()
                np.frombuffer(reply, np.float32, count=B * M * D).reshape(B, M, D)
                out.append(time.perf_counter() - t)
            return out

        def sim_sample(n):
            r = json.loads(query(session, sim_key, n.to_bytes(8, "little"), timeout=60.0))
            if "error" in r:
                raise RuntimeError(f"z_floor's simulator: {r['error']}")
            return r["sim_us_p50"] * 1e-6

        env_sample(20)  # warm-up, untimed
        query_sample(20)
        resets_before = timing["resets"]
        for v in env_parts.values():
            v.clear()
        env_t, query_t, frombuffer_t, sim_p50s, ratios = [], [], [], [], []
        for r in range(a.rounds):
            e, q, f, s = env_sample(a.steps), query_sample(a.steps), frombuffer_sample(a.steps), sim_sample(a.steps)
            env_t += e
            query_t += q
            frombuffer_t += f
            sim_p50s.append(s)
            floor_r = p50(q) + s + p50(f)
            ratios.append(p50(e) / floor_r)
            row = {"bench": "step_floor_round", "round": r, "env_step_p50_us": p50(e) * 1e6, "floor_us": floor_r * 1e6, "ratio": ratios[-1]}
            print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}), flush=True)
        parts = {"query": p50(query_t), "sim": p50(sim_p50s), "frombuffer": p50(frombuffer_t)}
        floor_s = sum(parts.values())
        env_p50 = p50(env_t)
        ratio = env_p50 / floor_s
        row = {
            "bench": "step_floor",
            "worlds": B,
            "obstacles": M,
            "request_bytes": request_bytes,
            "reply_bytes": reply_bytes,
            "rounds": a.rounds,
            "steps_per_round": a.steps,
            "torch_threads": a.torch_threads,
            "env_step_p50_us": env_p50 * 1e6,
            "env_step_p90_us": float(np.percentile(env_t, 90)) * 1e6,
            "floor_us": floor_s * 1e6,
            "floor_query_p50_us": parts["query"] * 1e6,
            "floor_sim_p50_us": parts["sim"] * 1e6,
            "floor_frombuffer_p50_us": parts["frombuffer"] * 1e6,
            "floor_sim_at_start_us": float(floor.info["sim_us_p50"]),
            # Where the env's step goes (means: they add up to the env's mean step, p50s do not).
            "env_step_mean_us": float(np.mean(env_t)) * 1e6,
            "env_request_mean_us": float(np.mean(env_parts["request"])) * 1e6,
            "env_request_p50_us": p50(env_parts["request"]) * 1e6,
            "env_client_mean_us": float(np.mean(env_parts["client"])) * 1e6,
            "env_reset_mean_us": float(np.mean(env_parts["reset"])) * 1e6,
            "env_resets_per_step": (timing["resets"] - resets_before) / len(env_t),
            "env_torchrl_mean_us": float(np.mean(env_parts["torchrl"])) * 1e6,
            "ratio": ratio,
            "ratio_per_round_median": p50(ratios),
            "target_ratio": TARGET,
            "target_met": bool(ratio <= TARGET),
            "seconds": time.perf_counter() - t_start,
        }
        print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}), flush=True)
    finally:
        for stop in (
            lambda: session.close() if session is not None else None,
            lambda: env.close() if env is not None else None,
            lambda: floor.stop() if floor is not None else None,
            lambda: daemon.stop() if daemon is not None else None,
        ):
            try:
                stop()
            except Exception as e:  # noqa: BLE001 (every child must be stopped; the first error is reported)
                print(f"step_floor: cleanup: {e}", file=sys.stderr)


if __name__ == "__main__":
    main()
