"""Recordings that are never lost silently (``envopt serve --record``): streamed in chunks, so a
long episode of a large world replays however long it is; kept within ``--record-max-bytes`` by
removing the oldest; and on a full disk the folder holds complete recordings only, every one of
which replays, while the daemon goes on."""

import json
import subprocess
from pathlib import Path

import numpy as np
from envopt import Client
from envopt import protocol as P

from conftest import BIN, Daemon


def episode(c: Client, world: str, seed: int) -> int:
    """Runs one whole episode of ``world`` with small random actions; its length."""
    obs, ep = c.reset(world, seed)
    rows = c.spec(world)["obstacles"]
    rng = np.random.default_rng(seed)
    step = 0
    while True:
        _, _, out = c.step(world, ep, step, rng.uniform(-0.05, 0.05, (rows, 2)).astype(np.float32))
        step += 1
        if out["terminated"] or out["truncated"]:
            return step


def replays(path: Path) -> dict:
    r = subprocess.run([str(BIN), "replay", str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, (path.name, r.stderr)
    return json.loads(r.stdout)


def test_a_long_episode_of_a_large_world_is_recorded_in_chunks_and_replays(endpoint, tmp_path):
    """1 000 obstacles (100 arenas side by side) for 160 steps: 1.28 MB of actions, two chunks of
    the 1 MiB a world gathers (the frame limit no longer bounds a recording)."""
    record = tmp_path / "rec"
    d = Daemon(endpoint, "--record", str(record), log=tmp_path / "d.log")
    try:
        with Client(endpoint, owner=False, timeout=30.0) as c:
            c.create("big", "online_continuous", config="[online]\nscale = 100\nmax_steps = 160\n")
            steps = episode(c, "big", 3)
    finally:
        d.stop()
    (path,) = record.glob("*.eorec")
    chunks = P.read_recording(path)
    assert len(chunks) >= 2 and [f.step for f in chunks][0] == 0, [f.step for f in chunks]
    assert sum(f.arrays["actions"].shape[0] for f in chunks) == steps
    assert replays(path)["steps"] == steps
    assert not list(record.glob("*.partial"))


def test_recordings_stay_within_record_max_bytes_by_removing_the_oldest(endpoint, tmp_path):
    record = tmp_path / "rec"
    limit = 150_000
    d = Daemon(endpoint, "--record", str(record), "--record-max-bytes", str(limit), log=tmp_path / "d.log")
    try:
        with Client(endpoint, owner=False) as c:
            c.create("w", "online_continuous", config="[online]\nscale = 4\nmax_steps = 300\n")
            for seed in range(6):
                episode(c, "w", seed)
    finally:
        d.stop()
    files = sorted(record.glob("*.eorec"))
    sizes = [f.stat().st_size for f in files]
    assert 1 <= len(files) < 6 and sum(sizes) <= limit, (files, sizes)
    assert files[-1].name.endswith(".000006.eorec"), "the newest is kept"
    for f in files:
        replays(f)
    log = (tmp_path / "d.log").read_text()
    assert "rotated out (--record-max-bytes)" in log, log[-2000:]


def test_a_full_disk_leaves_only_recordings_that_replay_and_the_daemon_goes_on(endpoint, tmp_path):
    """The record folder is a 384 KiB tmpfs; each episode's recording is ~100 KB, so the disk fills
    during the fourth and later ones."""
    record = tmp_path / "rec"
    record.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=384k", "tmpfs", str(record)], check=True)
    try:
        d = Daemon(endpoint, "--record", str(record), log=tmp_path / "d.log")
        try:
            with Client(endpoint, owner=False) as c:
                c.create("w", "online_continuous", config="[online]\nscale = 4\nmax_steps = 300\n")
                for seed in range(6):
                    episode(c, "w", seed)
                # Answered after the last step's recording was handled (one loop, in order).
                assert c.worlds() == ["w"], "the daemon goes on"
                # Every episode ended: nothing is left half written, even before the daemon stops.
                names = sorted(p.name for p in record.iterdir())
        finally:
            d.stop()
        assert names and all(n.endswith(".eorec") for n in names), names
        assert len(names) < 6, names
        for n in names:
            replays(record / n)
        assert "recording dropped" in (tmp_path / "d.log").read_text()
    finally:
        subprocess.run(["umount", str(record)], check=False)
