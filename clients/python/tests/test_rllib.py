"""The RLlib recipe, unchanged: PPO through RLlib's ``ParallelPettingZooEnv`` on a daemon of the
test's own, with the ``rllib`` extra's overlay on the path (``make test`` passes it as
``ENVOPT_RLLIB_OVERLAY``; without it the test is skipped, as RLlib cannot import beside the base
install's gymnasium)."""

import os
import pathlib
import subprocess
import sys

import pytest

OVERLAY = os.environ.get("ENVOPT_RLLIB_OVERLAY")
RECIPE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "rllib_ppo.py"
pytestmark = pytest.mark.skipif(not OVERLAY, reason="the rllib extra's overlay (make rllib-overlay; ENVOPT_RLLIB_OVERLAY=DIR)")


def test_rllib_ppo_through_its_pettingzoo_wrapper(daemon):
    daemon.wait_ready()
    env = {**os.environ, "PYTHONPATH": os.path.abspath(OVERLAY or "")}
    out = subprocess.run(
        [sys.executable, str(RECIPE), "--endpoint", daemon.endpoint, "--iterations", "2"], capture_output=True, text=True, timeout=300, env=env, check=False
    )
    assert out.returncode == 0, out.stderr[-4000:]
    assert "trained 400 env steps in 2 iterations" in out.stdout, (out.stdout, out.stderr[-3000:])
