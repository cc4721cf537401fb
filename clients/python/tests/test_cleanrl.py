"""The CleanRL-style PPO recipe (examples/cleanrl_ppo.py): it trains through SuperSuit's
Gymnasium vector env with no envopt wrapper, and only its env line and its read of envopt's
episode summary are envopt's."""

import math
import os
import pathlib
import re
import subprocess
import sys

from conftest import BINARY
from test_torchrl_mappo import _code_lines

RECIPE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "cleanrl_ppo.py"
UPDATE = re.compile(r"^update (\d+): global_step (\d+), episodes (\d+), spl (\S+), policy_loss (\S+), value_loss (\S+), sps (\d+)$")


def test_the_recipe_trains_through_supersuits_gymnasium_vector_env():
    assert BINARY.exists(), f"{BINARY} is missing: build it first (make build)"
    args = ["--spawn", "--total-timesteps", "4096", "--max-cycles", "60", "--threads", "1"]
    out = subprocess.run([sys.executable, str(RECIPE), *args], capture_output=True, text=True, timeout=300, env={**os.environ, "ENVOPT_BIN": str(BINARY)})
    assert out.returncode == 0, out.stderr[-3000:]
    rows = [m for m in map(UPDATE.match, out.stdout.splitlines()) if m]
    assert [int(m[1]) for m in rows] == [0, 1, 2, 3] and int(rows[-1][2]) == 4096, out.stdout
    # 8 slots x 128 steps per update, 60-step episodes: every update ends episodes, whose SPL
    # comes from envopt's summary.
    assert all(int(m[3]) > 0 for m in rows), out.stdout
    assert all(0.0 <= float(m[4]) <= 1.0 for m in rows), out.stdout
    assert all(math.isfinite(float(m[5])) and math.isfinite(float(m[6])) for m in rows), out.stdout


def test_only_the_env_line_and_the_summary_are_envopt_specific():
    lines = [line.strip() for line in _code_lines(RECIPE.read_text())]
    specific = [line for line in lines if re.search(r"envopt|online_v0", line)]
    assert len(specific) == 3, specific
    assert specific[0] == "from envopt.pettingzoo import online_v0", specific
    assert specific[1].startswith("env = online_v0.parallel_env("), specific
    assert "info['envopt_episode']['spl']" in specific[2], specific
    assert "ss.concat_vec_envs_v1(envs, args.num_envs, num_cpus=0, base_class='gymnasium')" in "\n".join(lines)
