"""End-to-end tests across processes: the daemon binary, worker processes, the launcher.

Every test that waits on a process or the network has a deadline. The daemon binary is
``$ENVOPT_BIN`` (default: the repository's release build).
"""

import os
import pathlib
import sys
import time

import numpy as np
import pytest
from envopt.daemon import SpawnedDaemon

REPO = pathlib.Path(__file__).resolve().parents[1]
BIN = pathlib.Path(os.environ.get("ENVOPT_BIN") or REPO / "target" / "release" / "envopt")
# One BLAS thread per process: several workers on 2 cores must not each start a pool.
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")


class Daemon(SpawnedDaemon):
    """An ``envopt serve --no-state`` child of the tested binary on ``endpoint``, serving when the
    constructor returns (stderr appended to ``log`` for the failure message)."""

    def __init__(self, endpoint: str, *args: str, log: pathlib.Path | None = None) -> None:
        if not BIN.exists():
            raise FileNotFoundError(f"no envopt binary at {BIN}: make build")
        super().__init__("--no-state", *args, binary=BIN, endpoint=endpoint, log=log)
        try:
            self.wait_ready()
        except BaseException:
            self.stop()
            raise


@pytest.fixture
def endpoint():
    from envopt.daemon import free_endpoint

    return free_endpoint()


@pytest.fixture
def daemon(endpoint, tmp_path):
    d = Daemon(endpoint, log=tmp_path / "daemon.log")
    yield d
    d.stop()


def random_policy_file(
    path: pathlib.Path,
    spec: dict,
    seed: int = 0,
    layers: int = 1,
    hidden: int = 16,
    action_repeat: int = 3,
) -> pathlib.Path:
    """A torch-free policy with random weights for the daemon's online layout (a trained policy
    is not needed to check that the decentralized path runs the same policy)."""
    from envopt.policy import FORMAT, PolicyFile, weight_shapes

    rng = np.random.default_rng(seed)
    weights = {k: (rng.standard_normal(s) * 0.5).astype(np.float32) for k, s in weight_shapes(hidden, layers).items()}
    x0, y0, x1, y1 = spec["bounds"]
    meta = {
        "format": FORMAT,
        "scenario": "online",
        "layers": layers,
        "hidden": hidden,
        "action_repeat": action_repeat,
        "high": float(spec["action"]["high"]),
        "layout": {
            "max_agents": int(spec["max_observed_agents"]),
            "max_obstacles": int(spec["max_observed_obstacles"]),
            "width": int(spec["observation"]["width"]),
        },
        "scales": {
            "radius": float(spec["communication_radius"]),
            "speed": float(spec["action"]["high"]),
            "center": [(x0 + x1) / 2, (y0 + y1) / 2],
            "extent": max(x1 - x0, y1 - y0) / 2,
        },
        "world_spec": spec,
        "frames": 0,
    }
    PolicyFile(weights, meta).save(path)
    return path


def random_checkpoint(path: pathlib.Path, spec: dict, seed: int = 0, layers: int = 1, hidden: int = 16) -> pathlib.Path:
    """A training checkpoint as ``envopt.train`` writes it (needs torch), with random weights,
    the actor's head included (it starts at zero), decisions held for 3 steps."""
    import torch
    from envopt.learn import config as C
    from envopt.learn.checkpoint import CHECKPOINT_FORMAT, build_networks

    config = C.defaults("online").update({"layers": layers, "hidden": hidden, "action_repeat": 3}, "test").validate()
    torch.manual_seed(seed)
    actor, critic = build_networks(config, spec)
    with torch.no_grad():
        actor.head.weight.normal_(0.0, 0.5)
        actor.head.bias[:2].normal_(0.0, 0.2)
    state = {"format": CHECKPOINT_FORMAT, "config": config.as_dict(), "world_spec": spec, "policy": actor.state_dict(), "critic": critic.state_dict()}
    torch.save(state | {"frames": 0, "iteration": 0}, path)
    return path


def online_spec(endpoint: str, obstacles: int) -> dict:
    from envopt import Client

    with Client(endpoint) as c:
        spec = c.create("spec-probe", "online_continuous", f"[online]\nobstacles = {obstacles}\n")
        c.close_world("spec-probe")
    return spec


def rollout_argv(policy, obstacles: int, *options: str) -> list[str]:
    """The command line ``python -m envopt.rollout --policy P --obstacles M <options…>``."""
    return [PY, "-m", "envopt.rollout", "--policy", str(policy), "--obstacles", str(obstacles), *options]


def printed_worker_commands(launcher, count: int, timeout: float) -> list[list[str]]:
    """The first ``count`` worker command lines that an ``--external-workers`` launcher (a
    ``Popen`` with ``stderr=PIPE``, text) prints, split as a shell would; its stderr keeps being
    drained afterwards. Raises ``queue.Empty`` when they do not come within ``timeout`` s."""
    import queue
    import shlex
    import threading

    lines: queue.SimpleQueue = queue.SimpleQueue()
    threading.Thread(target=lambda: [lines.put(x) for x in launcher.stderr], daemon=True).start()
    commands: list[list[str]] = []
    deadline = time.monotonic() + timeout
    while len(commands) < count:
        line = lines.get(timeout=max(deadline - time.monotonic(), 0.1))
        if "envopt.worker" in line:
            commands.append(shlex.split(line.strip()))
    return commands


def wait_for(predicate, timeout: float, what: str, every: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = predicate()
        if v:
            return v
        time.sleep(every)
    raise TimeoutError(f"{what}: not within {timeout} s")


PY = sys.executable
