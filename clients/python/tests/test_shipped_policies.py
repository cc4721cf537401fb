"""The policies of ``policies/``: each evaluates without torch on the first 3 test trials to the
numbers committed in ``policies/check.json``, bit for bit; each is named in
``policies/README.md``; and the offline designer's numpy forward is the torch designer's."""

import importlib.util
import json
import os
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest

from conftest import BINARY, ROOT

POLICIES = ROOT / "policies"
FILES = sorted(p.name for p in POLICIES.glob("*.npz"))


def _checks_module():
    spec = importlib.util.spec_from_file_location("policy_checks", ROOT / "scripts" / "policy_checks.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _without_torch(tmp_path: pathlib.Path) -> dict[str, str]:
    """An environment in which ``import torch`` fails (a package of that name that raises)."""
    blocker = tmp_path / "no-torch" / "torch"
    blocker.mkdir(parents=True)
    (blocker / "__init__.py").write_text('raise ImportError("torch is not available to this test")\n')
    env = dict(os.environ, ENVOPT_BIN=str(BINARY))
    env["PYTHONPATH"] = os.pathsep.join([str(blocker.parent), str(ROOT / "clients" / "python"), env.get("PYTHONPATH", "")])
    return env


def test_the_folder_ships_policies_of_both_scenarios_and_names_each():
    from envopt.designer import DesignerFile
    from envopt.policy import PolicyFile, load_policy

    assert FILES, "policies/ holds no policy file"
    kinds = {type(load_policy(POLICIES / f)) for f in FILES}
    assert PolicyFile in kinds, "no online policy ships"
    readme = (POLICIES / "README.md").read_text()
    check = json.loads((POLICIES / "check.json").read_text())
    for f in FILES:
        assert f"`{f}`" in readme, f"policies/README.md does not describe {f}"
        assert f in check["episodes"], f"policies/check.json has no numbers for {f}: run scripts/policy_checks.py"
    assert sorted(check["episodes"]) == FILES, "policies/check.json names files that are not shipped"
    assert DesignerFile in kinds or "designer" in readme.lower()


@pytest.mark.parametrize("name", FILES)
def test_a_shipped_policy_gives_its_committed_numbers_without_torch(name, daemon, tmp_path):
    checks = _checks_module()
    env = _without_torch(tmp_path)
    blocked = subprocess.run([sys.executable, "-c", "import torch"], env=env, capture_output=True, text=True, timeout=60)
    assert blocked.returncode != 0 and "not available to this test" in blocked.stderr
    got = checks.evaluate(POLICIES / name, daemon.endpoint, env=env, timeout=600)
    want = json.loads((POLICIES / "check.json").read_text())["episodes"][name]
    assert [e["seed"] for e in got] == [7_000_000, 7_000_001, 7_000_002]
    assert got == want, f"{name}: the evaluation differs from policies/check.json"


def test_the_designer_file_computes_the_torch_designers_moves(tmp_path):
    torch = pytest.importorskip("torch")
    from envopt import export
    from envopt.designer import DesignerFile
    from envopt.learn import config as C
    from envopt.learn.checkpoint import build_networks
    from envopt.policy import load_policy

    spec = {"observation": {"width": 9 * 8 * 8}, "grid": {"planes": 9, "width": 8, "height": 8}}
    config = C.defaults("offline").validate()
    torch.manual_seed(3)
    designer, critic = build_networks(config, spec)
    state = {"format": "envopt-checkpoint-1", "config": config.as_dict(), "world_spec": spec, "policy": designer.state_dict(), "critic": critic.state_dict()}
    torch.save(state | {"frames": 99, "iteration": 1}, tmp_path / "offline.pt")
    assert export.main([str(tmp_path / "offline.pt"), str(tmp_path / "d.npz")]) == 0
    d = load_policy(tmp_path / "d.npz")
    assert isinstance(d, DesignerFile) and (d.planes, d.size, d.meta["frames"]) == (9, 8, 99)
    assert d.config["guidance"] == config.guidance and d.config["corridor_plane"] is True
    assert not any(k.startswith("value_head") for k in d.weights), "the value head is not the policy's"
    rng = np.random.default_rng(0)
    x = (rng.random((300, d.width)) < 0.3).astype(np.float32)
    with torch.no_grad():
        logits, _ = designer(torch.as_tensor(x).reshape(300, 9, 8, 8))
    assert np.abs(d.logits(x) - logits.numpy()).max() < 1e-5
    assert (d.act(x) == logits.argmax(-1).numpy()).all()
    assert d.logits(x.reshape(300, 9, 8, 8)).shape == (300, 5)
    # Bad files are refused by name.
    with pytest.raises(ValueError, match="observations of shape"):
        d.logits(x[:, :10])
    bad = dict(d.weights)
    bad["policy.bias"] = np.zeros(4, np.float32)
    with pytest.raises(ValueError, match=r"wrong weight shapes.*policy\.bias"):
        DesignerFile(bad, d.meta, "bad.npz")
    with pytest.raises(ValueError, match="metadata incomplete"):
        DesignerFile(d.weights, {k: v for k, v in d.meta.items() if k != "config"}, "noconfig.npz")


def test_a_designer_file_is_refused_where_an_online_policy_is_needed(tmp_path, daemon, client):
    """``envopt.rollout`` runs online workers: given a designer it exits 2 naming the format."""
    from envopt.designer import FORMAT, DesignerFile, weight_shapes

    weights = {k: np.zeros(s, np.float32) for k, s in weight_shapes(9, 8).items()}
    DesignerFile(weights, {"format": FORMAT, "planes": 9, "size": 8, "config": {"scenario": "offline"}}).save(tmp_path / "d.npz")
    cmd = [sys.executable, "-m", "envopt.rollout", "--policy", str(tmp_path / "d.npz"), "--obstacles", "10", "--episodes", "1", "--endpoint", daemon.endpoint]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=dict(os.environ, ENVOPT_BIN=str(BINARY)))
    assert done.returncode == 2, done.stderr
    assert re.search(r"envopt-designer-1.*expected 'envopt-policy-1'", done.stderr), done.stderr


def test_a_designer_file_is_evaluated_under_the_guidance_asked_for(daemon, client, tmp_path, capsys):
    """``--guidance`` reaches a policy file's episodes, not only the baselines': a designer that
    never moves (all logits equal: "stay") fares as ``none`` does under each guidance. A file
    whose settings name the other scenario is refused."""
    from envopt.designer import FORMAT, DesignerFile, weight_shapes
    from envopt.learn import config as C
    from envopt.learn import evaluate as E

    weights = {k: np.zeros(s, np.float32) for k, s in weight_shapes(13, 8).items()}
    config = C.defaults("offline").update({"guidance": "straight"}, "test").as_dict()
    DesignerFile(weights, {"format": FORMAT, "planes": 13, "size": 8, "config": config}).save(tmp_path / "stay.npz")
    argv = ["--policy", str(tmp_path / "stay.npz"), "--obstacles", "16", "--trials", "8", "--controllers", "none", "--no-figures"]
    argv += ["--endpoint", daemon.endpoint]
    for guidance in ("astar", "straight"):
        out = tmp_path / guidance
        assert E.main([*argv, "--guidance", guidance, "--out", str(out)]) == 0
        results = json.loads((out / "results.json").read_text())
        assert results["guidance"] == guidance
        assert results["episodes"]["16"]["learned"] == results["episodes"]["16"]["none"], guidance
    straight, astar = (json.loads((tmp_path / g / "results.json").read_text())["episodes"]["16"]["learned"] for g in ("straight", "astar"))
    assert straight != astar, "the designer's episodes do not depend on the guidance"
    config["scenario"] = "online"
    DesignerFile(weights, {"format": FORMAT, "planes": 13, "size": 8, "config": config}).save(tmp_path / "odd.npz")
    assert E.main(["--policy", str(tmp_path / "odd.npz"), "--endpoint", daemon.endpoint]) == 2
    assert "a designer file whose settings say scenario 'online'" in capsys.readouterr().err
