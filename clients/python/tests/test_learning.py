"""Training and evaluation against a real daemon: a short PPO run with finite losses, the
checkpoint round trip, resuming, refused settings, and deterministic evaluation."""

import math
import os
import warnings

import pytest

torch = pytest.importorskip("torch")
warnings.filterwarnings("ignore", message=".*PettingZoo.*")

from torchrl.envs.utils import check_env_specs  # noqa: E402

from envopt.learn import config as C  # noqa: E402
from envopt.learn import evaluate as E  # noqa: E402
from envopt.train import Trainer, load_checkpoint, main, save_atomic  # noqa: E402


def trained_checkpoint(cfg, endpoint):
    """Trains ``cfg`` against the daemon at ``endpoint``; returns the checkpoint's path."""
    trainer = Trainer(cfg, endpoint)
    try:
        trainer.train(progress=False)
    finally:
        trainer.close()
    return os.path.join(cfg.out, "checkpoint.pt")


def small(tmp_path, scenario="online", **kw):
    values = dict(worlds=2, steps_per_batch=8, frames=32, minibatch=8, hidden=8, epochs=2, checkpoint_every=1, out=str(tmp_path / "run"), threads=1)
    values.update(kw)
    return C.defaults(scenario).update(values, "test").validate()


def test_training_smoke_checkpoint_and_resume(daemon, tmp_path):
    cfg = small(tmp_path)
    trainer = Trainer(cfg, daemon.endpoint)
    try:
        rows = trainer.train(progress=False)
        policy = {k: v.clone() for k, v in trainer.policy.state_dict().items()}
        adam_steps = [s["step"].item() for s in trainer.optim.state_dict()["state"].values()]
    finally:
        trainer.close()
    assert adam_steps and min(adam_steps) > 0
    assert [r["iteration"] for r in rows] == [1, 2] and rows[-1]["frames"] == 32
    assert rows[-1]["sim_steps"] == trainer.base_env.timing["world_steps"] > rows[0]["sim_steps"] > 0
    for r in rows:
        for k in ("loss_objective", "loss_critic", "reward", "fps"):
            assert math.isfinite(r[k]), (k, r)
    path = os.path.join(cfg.out, "checkpoint.pt")
    state = load_checkpoint(path)
    assert state["iteration"] == 2 and state["frames"] == 32
    for k, v in state["policy"].items():
        assert torch.equal(v, policy[k])
    assert not [f for f in os.listdir(cfg.out) if f.endswith(".tmp")]
    # Resume: the counts continue and the weights start from the checkpoint.
    resumed = Trainer(C.TrainConfig().update(state["config"], "checkpoint"), daemon.endpoint, state=state)
    try:
        for k, v in resumed.policy.state_dict().items():
            assert torch.equal(v, policy[k])
        assert [s["step"].item() for s in resumed.optim.state_dict()["state"].values()] == adam_steps
        rows = resumed.train(frames=64, progress=False)
    finally:
        resumed.close()
    assert [r["iteration"] for r in rows] == [3, 4] and rows[-1]["frames"] == 64
    with open(os.path.join(cfg.out, "metrics.csv")) as fh:
        assert len(fh.read().strip().splitlines()) == 1 + 4  # header and four iterations
    assert load_checkpoint(path)["frames"] == 64


def test_worlds_of_several_obstacle_counts_train_in_one_batch(daemon, tmp_path):
    """``obstacle_mix``: one env per count, the worlds split among them, each batch from all of
    them and one update over all (minibatches from each count in proportion, in turn); the run
    is deterministic and its checkpoint resumes every count's episode seeds."""
    cfg = small(tmp_path, worlds=3, obstacle_mix="4,6")
    assert cfg.world_split() == [(4, 2), (6, 1)] and small(tmp_path).world_split() == [(10, 2)]
    weights = []
    for run in ("a", "b"):
        cfg.out = str(tmp_path / run)
        trainer = Trainer(cfg, daemon.endpoint)
        try:
            rows = trainer.train(progress=False)
            adam_steps = {int(s["step"].item()) for s in trainer.optim.state_dict()["state"].values()}
            weights.append({k: v.clone() for k, v in trainer.policy.state_dict().items()})
            assert [b.world_spec["obstacles"] for b in trainer.base_envs] == [4, 6]
            assert [len(b.worlds) for b in trainer.base_envs] == [2, 1]
            assert all(b.timing["world_steps"] > 0 for b in trainer.base_envs)
            streams = [b._seeds.integers(2**62) for b in trainer.base_envs]
            assert streams[0] != streams[1], "the counts' envs draw the same episode seeds"
        finally:
            trainer.close()
        # 2 iterations of 3 worlds × 8 steps; each epoch 16 samples of count 4 in minibatches of
        # 8 · 16 // 24 = 5 (3 of them) and 8 of count 6 in minibatches of 2 (4): 7 steps, 2 epochs.
        assert [r["frames"] for r in rows] == [24, 48]
        assert adam_steps == {2 * 2 * 7}
        state = load_checkpoint(os.path.join(cfg.out, "checkpoint.pt"))
        assert state["config"]["obstacle_mix"] == "4,6" and len(state["episode_seeds_mix"]) == 1
    for k in weights[0]:
        assert torch.equal(weights[0][k], weights[1][k]), k
    # Resumed, each count's env draws its episodes from the checkpoint's seed stream (a fresh
    # trainer's second env from its own).
    config = C.TrainConfig().update(state["config"], "checkpoint")
    trainers = [Trainer(config, daemon.endpoint, state=state), Trainer(config, daemon.endpoint, state=state), Trainer(config, daemon.endpoint)]
    try:
        a, b, fresh = (tr.base_envs[1]._seeds.bit_generator.state for tr in trainers)
        assert a == b != fresh
    finally:
        for tr in trainers:
            tr.close()
    other = C.TrainConfig().update({**state["config"], "obstacle_mix": "6,8"}, "test")
    with pytest.raises(ValueError, match=r"trained on obstacle counts \[4, 6\], the settings ask for \[6, 8\]"):
        Trainer(other, daemon.endpoint, state=state)
    single = {k: v for k, v in state.items() if k != "episode_seeds_mix"}
    with pytest.raises(ValueError, match="holds 1 obstacle counts' episode seeds, the settings 2"):
        Trainer(C.TrainConfig().update(state["config"], "checkpoint"), daemon.endpoint, state=single)
    for mix, message in (("4,x", "comma-separated obstacle counts"), ("4,4", "distinct positive"), ("1,2,3,4", "4 counts for 3 worlds")):
        with pytest.raises(ValueError, match=message):
            small(tmp_path, worlds=3, obstacle_mix=mix)
    with pytest.raises(ValueError, match="obstacle_mix is an online setting"):
        small(tmp_path, "offline", obstacle_mix="4,6")


def test_resume_from_the_command_line(daemon, tmp_path):
    out = tmp_path / "cli"
    args = [
        "--worlds",
        "2",
        "--steps-per-batch",
        "4",
        "--frames",
        "8",
        "--minibatch",
        "4",
        "--hidden",
        "8",
        "--epochs",
        "1",
        "--threads",
        "1",
        "--out",
        str(out),
        "--endpoint",
        daemon.endpoint,
        "--no-progress",
    ]
    assert main(args) == 0
    assert load_checkpoint(out / "checkpoint.pt")["frames"] == 8
    assert main(["--resume", str(out / "checkpoint.pt"), "--frames", "16", "--endpoint", daemon.endpoint, "--no-progress"]) == 0
    state = load_checkpoint(out / "checkpoint.pt")
    assert state["frames"] == 16 and state["iteration"] == 2


def test_offline_designer_trains(daemon, tmp_path):
    from envopt.torchrl import OfflineEnvOptEnv

    env = OfflineEnvOptEnv(num_worlds=2, endpoint=daemon.endpoint)
    try:
        check_env_specs(env)
    finally:
        env.close()
    cfg = small(tmp_path, scenario="offline", steps_per_batch=10, frames=40)
    # The offline defaults: one decision per turn, the corridor plane, the shaping reward.
    assert cfg.action_repeat == 1 and cfg.beta == 0.1 and cfg.corridor_plane and cfg.shaping == 0.3
    trainer = Trainer(cfg, daemon.endpoint)
    try:
        rows = trainer.train(progress=False)
    finally:
        trainer.close()
    assert rows[-1]["frames"] == 40
    assert all(math.isfinite(r["loss_objective"]) and math.isfinite(r["loss_critic"]) for r in rows)
    assert sum(r["episodes"] for r in rows) >= 2  # 20-step design episodes finished, with metrics


def test_offline_rounds_and_guidance_reach_the_daemon_and_the_baselines(daemon, tmp_path):
    """The designer sees 4 + 2n planes; its rounds and guidance set its worlds' and, in the
    evaluation, the baselines' (so that both run the same scenario)."""
    from envopt.torchrl import OfflineEnvOptEnv

    cfg = small(tmp_path, scenario="offline", steps_per_batch=10, frames=30, rounds=3, guidance="straight", corridor_plane=False)
    env = OfflineEnvOptEnv(num_worlds=1, endpoint=daemon.endpoint, offline=cfg.offline_toml())
    try:
        assert env.world_spec["grid"]["rounds"] == 3 and env.world_spec["grid"]["turns"] == 30
        assert env.planes == 4 + 2 * env.world_spec["agents"] == 12
        assert tuple(env.observation_spec["observation"].shape) == (1, 12, 8, 8)
    finally:
        env.close()
    trainer = Trainer(cfg, daemon.endpoint)
    try:
        trainer.train(progress=False)
        assert trainer.base_env.world_spec["grid"]["rounds"] == 3
    finally:
        trainer.close()
    checkpoint = os.path.join(cfg.out, "checkpoint.pt")
    _, episodes = E.evaluate(checkpoint, [10], 8, 1_000_000, daemon.endpoint, controllers=["none"], scenario="offline")
    straight = [e["success_rate"] for e in episodes[10]["none"]]
    astar = [e["success_rate"] for e in E.run_controller("none", "offline", 10, 8, 1_000_000)]
    assert straight != astar, "the baselines ran with the policy's straight guidance"


def test_offline_corridor_plane_and_shaping_reach_the_daemon(daemon, tmp_path):
    """With ``corridor_plane`` the spec says 5 + 2n planes and the last holds the corridor
    contacts; ``shaping`` pays moves (rewards other than 0 and the stop penalty); the trained
    designer is evaluated on the same planes."""
    import torch

    from envopt.torchrl import OfflineEnvOptEnv

    cfg = small(tmp_path, scenario="offline", steps_per_batch=10, frames=30, guidance="straight", corridor_plane=True, shaping=0.25)
    env = OfflineEnvOptEnv(num_worlds=4, endpoint=daemon.endpoint, offline=cfg.offline_toml(), config=cfg.rewards_toml())
    try:
        assert env.world_spec["grid"]["corridor_plane"] is True
        assert env.planes == 5 + 2 * env.world_spec["agents"] == 13
        td = env.reset()
        corridor = td["observation"][:, -1]
        assert corridor.sum() > 0 and corridor.max() <= env.world_spec["agents"]
        rewards = set()
        for _ in range(19):
            td["action"] = torch.randint(1, 5, (4,))
            out = env.step(td)["next"]
            rewards |= {round(float(r), 6) for r in out["reward"].flatten()}
            td = out.exclude("reward")
        assert rewards & {0.25, -0.25, 0.5, -0.5}, f"no move was paid its corridor contacts: {sorted(rewards)}"
    finally:
        env.close()
    checkpoint = trained_checkpoint(cfg, daemon.endpoint)
    _, episodes = E.evaluate(checkpoint, [10], 4, 1_000_000, daemon.endpoint, controllers=["none"], scenario="offline")
    assert len(episodes[10]["learned"]) == 4


@pytest.mark.parametrize(
    "args, message",
    [
        (["--hidden", "0"], "hidden must be positive"),
        (["--beta", "1.5"], "beta must lie in"),
        (["--scenario", "sideways"], None),  # argparse refuses the choice (exit 2)
        (["--scenario", "offline", "--action-repeat", "3"], "action_repeat must be 1 for the offline scenario"),
    ],
)
def test_bad_settings_are_refused(args, message, capsys):
    try:
        code = main(args + ["--no-progress"])
    except SystemExit as e:
        code = e.code
    assert code == 2
    if message:
        assert message in capsys.readouterr().err


def test_config_file(tmp_path, capsys):
    good = tmp_path / "good.toml"
    good.write_text("hidden = 16\nlr = 1\nenergy_saving = true\n")
    parser = __import__("argparse").ArgumentParser()
    C.add_arguments(parser)
    cfg = C.from_arguments(parser.parse_args(["--config", str(good), "--hidden", "24"]))
    assert cfg.hidden == 24 and cfg.lr == 1.0 and cfg.energy_saving  # the flag wins over the file
    bad = tmp_path / "bad.toml"
    bad.write_text("hiden = 16\n")
    with pytest.raises(ValueError, match="unknown setting 'hiden'"):
        C.from_arguments(parser.parse_args(["--config", str(bad)]))
    wrong = tmp_path / "wrong.toml"
    wrong.write_text('hidden = "big"\n')
    with pytest.raises(ValueError, match="hidden must be int"):
        C.from_arguments(parser.parse_args(["--config", str(wrong)]))


def test_corrupt_checkpoint_is_refused(tmp_path):
    path = tmp_path / "c.pt"
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable envopt checkpoint"):
        load_checkpoint(path)
    save_atomic({"format": "something-else"}, str(path))
    with pytest.raises(ValueError, match="not an envopt checkpoint"):
        load_checkpoint(path)
    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / "missing.pt")


def test_evaluation_is_deterministic(daemon, tmp_path):
    cfg = small(tmp_path, action_repeat=2)
    checkpoint = trained_checkpoint(cfg, daemon.endpoint)
    runs = [E.evaluate(checkpoint, [10, 12], 2, 77, daemon.endpoint, controllers=["none"]) for _ in range(2)]
    (r1, e1), (r2, e2) = runs
    assert e1 == e2
    assert [e["seed"] for e in e1[10]["learned"]] == [77, 78] == [e["seed"] for e in e1[10]["none"]]
    assert set(r1[12]) == {"none", "learned"}
    md = E.table(r1)
    assert "| 12 | learned |" in md
    # The figures and the report from these results and the small run.
    import json

    from envopt.learn import report

    out = tmp_path / "eval"
    out.mkdir()
    with open(out / "results.json", "w") as fh:
        json.dump({"checkpoint": checkpoint, "seed": 77, "trials": 2, "results": r1}, fh)
    traj = E.trajectory_pair(E.LearnedPolicy(checkpoint), 10, 77, daemon.endpoint)
    assert len(traj["before"]) > 1 and len(traj["after"]) > 1
    assert traj["before"][0][0].shape == traj["after"][0][0].shape == (4, 2)
    written = E.figures(r1, str(out), "online", traj)
    assert [os.path.basename(p) for p in written] == ["fig_metrics_online.png", "fig_trajectories.png"]
    assert all(open(p, "rb").read(8) == b"\x89PNG\r\n\x1a\n" for p in written)
    path = report.write(cfg.out, str(out), str(tmp_path / "REPORT.md"), "cmd", str(tmp_path / "figs"))
    text = open(path).read()
    assert "| 10 | learned |" in text and "figs/fig_trajectories.png" in text and "Where the time goes" in text


def test_counts_parse():
    assert E.parse_counts("10-13") == [10, 11, 12, 13]
    assert E.parse_counts("10,14,18") == [10, 14, 18]
    with pytest.raises(ValueError, match="--obstacles"):
        E.parse_counts("ten")


@pytest.mark.parametrize("scenario", ["online", "offline"])
def test_trial_seeds_pair_with_the_controllers(daemon, scenario):
    """Zero (online) or stay (offline) actions through the batched env reproduce the `none`
    controller's episodes for the same seeds: every method is evaluated on the same trials."""
    from envopt.torchrl import EnvOptEnv, OfflineEnvOptEnv

    seeds = [3, 4, 5]
    env = (EnvOptEnv if scenario == "online" else OfflineEnvOptEnv)(num_worlds=3, endpoint=daemon.endpoint)
    try:
        td = env.reset_worlds(seeds)
        while len(env.finished) < 3:
            key = ("obstacles", "action") if scenario == "online" else "action"
            td.set(key, torch.zeros(env.full_action_spec[key].shape, dtype=env.full_action_spec[key].dtype))
            td = env.step(td)["next"]
        ours = E.finished_episodes(env)
    finally:
        env.close()
    theirs = E.run_controller("none", scenario, 10, 3, 3)
    assert [e["seed"] for e in theirs] == seeds
    for a, b in zip(ours, theirs, strict=True):
        assert a == pytest.approx(b, rel=1e-9), (a, b)


def test_a_truncation_within_held_steps_stays_a_truncation(daemon):
    """max_steps 7 with decisions held for 5 steps: the episode is cut in the middle of the
    second decision, and TorchRL must see a truncation (bootstrapped), not a termination."""
    from torchrl.envs import FrameSkipTransform, TransformedEnv

    from envopt.torchrl import EnvOptEnv

    env = TransformedEnv(EnvOptEnv(num_worlds=2, endpoint=daemon.endpoint, config="max_steps = 7\n"), FrameSkipTransform(5))
    try:
        td = env.reset()
        td.set(("obstacles", "action"), torch.zeros(2, 10, 2))
        first = env.step(td)["next"]
        assert not first["done"].any()
        second = env.step(first.set(("obstacles", "action"), torch.zeros(2, 10, 2)))["next"]
        assert second["truncated"].all() and not second["terminated"].any()
        # 2 decisions of 5 steps each asked, 7 simulated: the trainer's sim_steps count these.
        assert env.base_env.timing["world_steps"] == 2 * 7
        # One reset call (both worlds), timed; the steps' own time is apart from it.
        assert env.base_env.timing["resets"] == 1 and env.base_env.timing["reset_s"] > 0
        assert env.base_env.timing["step_s"] >= env.base_env.timing["request_s"] > 0
    finally:
        env.close()


def test_a_checkpoint_from_before_the_time_penalty_resumes_with_its_own_reward():
    """Settings a checkpoint predates take the behaviour it was trained with, not today's
    defaults: resuming a run of the paper's reward must not switch on the time penalty."""
    old = {k: v for k, v in C.TrainConfig(epochs=20, minibatch=200).as_dict().items() if k not in ("time_penalty", "speed_penalty", "rounds", "guidance")}
    cfg = C.TrainConfig.saved(old, "old checkpoint")
    assert cfg.time_penalty == 0.0 and "time_penalty = 0.0" in cfg.rewards_toml()
    assert (cfg.epochs, cfg.minibatch) == (20, 200)  # saved settings are kept
    assert C.TrainConfig.saved({**old, "time_penalty": 1.0}, "new checkpoint").time_penalty == 1.0
    assert C.TrainConfig().time_penalty == 1.0  # a new run gets the default
