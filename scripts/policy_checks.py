"""The check numbers of the shipped policies: each file of ``policies/`` evaluated on the first
3 test trials at 10 obstacles by ``python -m envopt.evaluate --policy`` (pinned CPU kernels,
numpy alone), episode by episode, written to ``policies/check.json``.

    .venv/bin/python scripts/policy_checks.py [--endpoint E | --spawn-daemon]

``clients/python/tests/test_shipped_policies.py`` runs the same evaluation, without torch, and
wants these numbers bit for bit. Rerun this when a file of ``policies/`` or the simulation under
it changes, and commit the result.
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
POLICIES = ROOT / "policies"
CHECK = POLICIES / "check.json"
OBSTACLES, TRIALS = 10, 3


def evaluate(policy: pathlib.Path, endpoint: str, env: "dict[str, str] | None" = None, timeout: float = 600) -> list[dict]:
    """The learned policy's episodes of ``policy`` on the check trials (``envopt.evaluate --policy``
    in a child process; ``env``: its environment)."""
    with tempfile.TemporaryDirectory() as out:
        cmd = [
            sys.executable, "-m", "envopt.evaluate", "--policy", str(policy), "--obstacles", str(OBSTACLES), "--trials", str(TRIALS),
            "--split", "test", "--controllers", "none", "--no-figures", "--out", out, "--endpoint", endpoint,
        ]  # fmt: skip
        if env is None:  # this checkout's package, whatever the venv's editable install points at
            env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "clients" / "python"), os.environ.get("PYTHONPATH", "")]))
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed ({done.returncode}): {done.stderr.strip()[-2000:]}")
        with open(os.path.join(out, "results.json")) as fh:
            data = json.load(fh)
    if data["split"] != "test" or data["cpu"].get("mode") != "pinned":
        raise RuntimeError(f"{policy}: the check ran on {data['split']} trials, CPU {data['cpu']}: not the pinned test trials")
    return data["episodes"][str(OBSTACLES)]["learned"]


def main(argv: "list[str] | None" = None) -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--endpoint", default=None)
    p.add_argument("--spawn-daemon", action="store_true")
    a = p.parse_args(argv)
    sys.path.insert(0, str(ROOT / "clients" / "python"))
    from envopt.daemon import SpawnedDaemon

    daemon = SpawnedDaemon() if a.spawn_daemon or not a.endpoint else None
    endpoint = daemon.endpoint if daemon else a.endpoint
    try:
        checks = {f.name: evaluate(f, endpoint) for f in sorted(POLICIES.glob("*.npz"))}
    finally:
        if daemon:
            daemon.stop()
    CHECK.write_text(json.dumps({"obstacles": OBSTACLES, "trials": TRIALS, "split": "test", "episodes": checks}, indent=1) + "\n")
    print(f"wrote {CHECK}: {', '.join(checks)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
