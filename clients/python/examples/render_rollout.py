"""Renders a rollout of the online scenario to PNG frames (numpy + zlib only).

python clients/python/examples/render_rollout.py --spawn --out /tmp/frames --every 10
"""

import argparse
import pathlib
import struct
import zlib

import numpy as np

from envopt.pettingzoo import online_v0


def write_png(path, rgb):
    """A minimal PNG writer: 8-bit RGB, no filtering."""
    h, w, _ = rgb.shape
    raw = b"".join(b"\0" + rgb[y].tobytes() for y in range(h))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)) + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")
    pathlib.Path(path).write_bytes(png)


def main(endpoint, spawn, out, every, max_steps):
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = online_v0.parallel_env(obstacles=14, endpoint=endpoint, spawn_daemon=spawn, render_mode="rgb_array")
    try:
        env.reset(seed=1)
        written = 0
        for t in range(max_steps):
            if not env.agents:
                break
            # Obstacles drift away from the middle of the world: a crude hand-made policy.
            env.step({a: np.array([0.05 if j % 2 else -0.05, 0.0], np.float32) for j, a in enumerate(env.agents)})
            if t % every == 0:
                write_png(out / f"frame_{t:04d}.png", env.render())
                written += 1
        print(f"wrote {written} frames to {out}")
    finally:
        env.close()


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447")
    p.add_argument("--spawn", action="store_true")
    p.add_argument("--out", default="target/frames")
    p.add_argument("--every", type=int, default=20)
    p.add_argument("--max-steps", type=int, default=200)
    a = p.parse_args()
    main(a.endpoint, a.spawn, a.out, a.every, a.max_steps)
