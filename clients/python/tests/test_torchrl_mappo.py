"""The TorchRL multi-agent PPO recipe (examples/torchrl_mappo.py): it trains against a daemon of
its own, and it stays TorchRL's tutorial with only the environment line changed."""

import ast
import math
import os
import pathlib
import re
import subprocess
import sys

from conftest import BINARY

RECIPE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "torchrl_mappo.py"
ITERATION = re.compile(r"^iteration (\d+): frames (\d+), (.*)$")


def test_the_recipe_trains_and_reports_finite_numbers():
    if not BINARY.exists():
        raise AssertionError(f"{BINARY} is missing: build it first (make build)")
    args = ["--spawn", "--frames", "1200", "--frames-per-batch", "600", "--n-agents", "6", "--threads", "1"]
    env = {**os.environ, "ENVOPT_BIN": str(BINARY)}
    out = subprocess.run([sys.executable, str(RECIPE), *args], capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    rows = [m for m in map(ITERATION.match, out.stdout.splitlines()) if m]
    assert [int(m[1]) for m in rows] == [0, 1] and sum(int(m[2]) for m in rows) == 1200, out.stdout
    assert "6 agents" in out.stdout, out.stdout
    for m in rows:
        values = dict(part.rsplit(" ", 1) for part in m[3].split(", "))
        assert set(values) == {"episode_reward_mean", "reward_mean", "loss_objective", "loss_critic", "loss_entropy"}, m[0]
        assert all(math.isfinite(float(v)) for v in values.values()), m[0]


def _code_lines(source: str) -> list[str]:
    """The recipe's code without docstrings or comments, one statement a line."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (
            isinstance(body, list)
            and body
            and isinstance(body[0], ast.Expr)
            and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)
        ):
            node.body = body[1:] or [ast.Pass()]
    return ast.unparse(tree).splitlines()


def test_only_the_import_and_the_env_line_are_envopt_specific():
    lines = [line.strip() for line in _code_lines(RECIPE.read_text())]
    specific = [line for line in lines if re.search(r"envopt|obstacle", line, re.IGNORECASE)]
    assert len(specific) == 2, specific
    assert specific[0] == "from envopt.torchrl import EnvOptEnv", specific
    assert specific[1].startswith("env = EnvOptEnv("), specific
    # Everything else reads the env through TorchRL's names, as the tutorial does with VMAS.
    rest = "\n".join(lines)
    for name in ("env.n_agents", "env.reward_key", "env.action_key", "env.full_action_spec_unbatched", "('agents', 'observation')"):
        assert name in rest, name
