"""Run by `make wheel-check` with a clean venv's Python, isolated (`python -I`, from a temporary
folder): the envopt-zenoh wheel alone must give a working install. The package imports from the
venv, not from a checkout; the daemon binary is the wheel's, found with no ENVOPT_BIN; a world is
created, reset and stepped on a daemon spawned from it; torch is not installed; the live view's
page (view/static/, not Python) is in the wheel."""

import importlib.util
import os
import pathlib
import subprocess
import sys

import envopt
from envopt.daemon import find_binary
from envopt.pettingzoo import EPISODE_INFO, online_v0
from envopt.view.server import STATIC, static_file

assert "ENVOPT_BIN" not in os.environ, "the check must run without ENVOPT_BIN"

prefix = pathlib.Path(sys.prefix).resolve()
package = pathlib.Path(envopt.__file__).resolve()
binary = find_binary().resolve()
assert prefix in package.parents, f"envopt imported from {package}, not from the venv {prefix}"
assert prefix in binary.parents and binary.exists(), f"daemon binary {binary} is not the wheel's (venv {prefix})"
assert importlib.util.find_spec("torch") is None, "torch must not be a dependency of the base install"

env = online_v0.parallel_env(obstacles=4, max_cycles=40, spawn_daemon=True)
try:
    observations, _ = env.reset(seed=3)
    steps = 0
    while env.agents:
        _, _, _, _, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
        steps += 1
    summary = next(iter(infos.values()))[EPISODE_INFO]
finally:
    env.close()
assert steps == 40, steps
help_text = subprocess.run([sys.executable, "-I", "-m", "envopt.worker", "--help"], capture_output=True, text=True, timeout=60, check=True).stdout
assert "--obstacle" in help_text, help_text
page = {name: static_file(name) for name, _ in STATIC.values()}
assert all(page.values()) and b"view.js" in page["index.html"], f"the view's page is not whole in the wheel: {sorted(page)}"
version = subprocess.run([str(binary), "--version"], capture_output=True, text=True, timeout=30, check=True).stdout.strip()
print(
    f"wheel ok: {package.parent} with {binary} ({version}); {steps} steps, SPL {summary['spl']:.3f}; worker without torch; the view's page ({len(page)} files)"
)
