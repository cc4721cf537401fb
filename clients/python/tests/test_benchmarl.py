"""BenchMARL: envopt's tasks (envopt.benchmarl) load their YAML, build envs whose specs BenchMARL
reads, and a short MAPPO experiment runs on each against daemons of its own. Skipped where
BenchMARL is not installed (the main venv: BenchMARL 1.5.2 wants torchrl<0.12); `make test`
runs it with target/benchmarl-overlay (scripts/benchmarl_overlay.sh) on the path."""

import json
import math
import os
import pathlib
import subprocess
import sys
import warnings

import pytest

pytest.importorskip("benchmarl")
torch = pytest.importorskip("torch")
torch.set_num_threads(1)  # 2 shared cores
warnings.filterwarnings("ignore", message=".*PettingZoo.*")

from torchrl.data import Bounded, Categorical  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from conftest import BINARY  # noqa: E402
from envopt.benchmarl import CONF, EnvOptTask, OfflineConfig, OnlineConfig  # noqa: E402

BENCH = pathlib.Path(__file__).resolve().parents[1] / "bench" / "benchmarl_mappo.py"


def test_tasks_load_their_yaml_and_check_the_keys(tmp_path):
    assert sorted(p.name for p in CONF.glob("*.yaml")) == ["offline.yaml", "online.yaml"]
    online, offline = EnvOptTask.ONLINE.get_from_yaml(), EnvOptTask.OFFLINE.get_from_yaml()
    # The shipped YAML states every key, at its dataclass's default.
    assert online.config == OnlineConfig().__dict__ and offline.config == OfflineConfig().__dict__
    assert online.config["endpoint"] == "tcp/127.0.0.1:7447" and online.config["spawn_daemon"] is False
    assert (online.supports_continuous_actions(), online.supports_discrete_actions()) == (True, False)
    assert (offline.supports_continuous_actions(), offline.supports_discrete_actions()) == (False, True)
    assert online.env_name() == "envopt" and online.name == "ONLINE"
    bad = tmp_path / "bad.yaml"
    bad.write_text("obstacles: 12\nobstacle_count: 3\n")
    with pytest.raises(TypeError, match="obstacle_count"):
        EnvOptTask.ONLINE.get_from_yaml(str(bad))
    ok = tmp_path / "ok.yaml"
    ok.write_text("obstacles: 12\nspawn_daemon: true\n")
    assert EnvOptTask.ONLINE.get_from_yaml(str(ok)).config == {**OnlineConfig().__dict__, "obstacles": 12, "spawn_daemon": True}


def test_online_env_has_benchmarl_groups_and_specs(daemon):
    task = EnvOptTask.ONLINE.get_task({"endpoint": daemon.endpoint, "obstacles": 6, "max_steps": 40})
    env = task.get_env_fun(num_envs=3, continuous_actions=True, seed=0, device="cpu")()
    try:
        check_env_specs(env)
        assert env.batch_size == (3,)  # batched: BenchMARL wraps it in no SerialEnv
        assert task.group_map(env) == {"agents": [f"obstacle_{j}" for j in range(6)]}
        obs, act = task.observation_spec(env), task.action_spec(env)
        assert obs["agents", "observation"].shape == (6, env.observation_width)
        assert isinstance(act["agents", "action"], Bounded) and act["agents", "action"].shape == (6, 2)
        assert task.max_steps(env) == 40 and task.has_render(env)
        assert task.state_spec(env) is None and task.info_spec(env) is None and task.action_mask_spec(env) is None
        td = env.rollout(45, break_when_any_done=False)
        assert td["next", "agents", "reward"].shape == (3, 45, 6, 1)
        assert td["next", "truncated"][:, 39].all()  # max_steps reached the daemon
    finally:
        env.close()


def test_offline_designer_is_one_agent_with_discrete_moves(daemon):
    task = EnvOptTask.OFFLINE.get_task({"endpoint": daemon.endpoint, "obstacles": 4})
    env = task.get_env_fun(num_envs=2, continuous_actions=False, seed=1, device="cpu")()
    try:
        check_env_specs(env)
        assert task.group_map(env) == {"agents": ["designer"]}
        act = task.action_spec(env)["agents", "action"]
        assert isinstance(act, Categorical) and act.space.n == 5 and act.shape == (1,)
        P, (H, W) = env.planes, env.grid
        assert task.observation_spec(env)["agents", "observation"].shape == (1, P * H * W)
        turns = task.max_steps(env)
        assert turns == env.world_spec["grid"]["turns"] > 0
        td = env.rollout(turns, break_when_any_done=False)
        assert td["next", "done"][:, -1].all() and not td["next", "done"][:, :-1].any()
        # The designer's reward is the offline env's: the team reward lands on the last turn.
        assert torch.isfinite(td["next", "agents", "reward"]).all()
    finally:
        env.close()


@pytest.mark.parametrize("task", ["online", "offline"])
def test_a_short_mappo_experiment_runs(task, tmp_path):
    if not BINARY.exists():
        raise AssertionError(f"{BINARY} is missing: build it first (make build)")
    args = ["--task", task, "--spawn", "--frames", "1200", "--frames-per-batch", "600", "--envs", "2", "--minibatch", "200", "--minibatch-iters", "3"]
    args += ["--obstacles", "6", "--out", str(tmp_path / "run"), "--csv", str(tmp_path / "curve.csv")]
    if task == "online":
        args += ["--max-steps", "100"]  # episodes end within a batch: an episode reward to log
    env = {**os.environ, "ENVOPT_BIN": str(BINARY)}
    # A subprocess with a deadline: a stuck daemon request cannot hang the test run.
    out = subprocess.run([sys.executable, str(BENCH), *args], capture_output=True, text=True, timeout=400, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    assert summary["frames"] == 1200 and summary["iterations"] == 2, summary
    for key in ("first_episode_reward_mean", "last_episode_reward_mean", "first_reward_mean", "last_reward_mean"):
        assert summary[key] is not None and math.isfinite(summary[key]), (key, summary)
    rows = (tmp_path / "curve.csv").read_text().splitlines()
    assert rows[0].startswith("iteration,frames,episode_reward_mean,reward_mean,loss_objective,loss_critic") and len(rows) == 3
    for row in rows[1:]:
        assert all(math.isfinite(float(v)) for v in row.split(",")), row
