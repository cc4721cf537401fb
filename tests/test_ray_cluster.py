"""Collection on a simulated two-node Ray cluster (``ray.cluster_utils.Cluster``: a head and a
worker node of one CPU each, on this machine): TorchRL's ``RayCollector`` over envopt worlds,
each collector with a daemon it started on its node (``envopt.learn.distributed``).

Every wait has a deadline: the cluster's start, and each batch (an alarm raises in the test).
"""

import contextlib
import csv
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest
import ray  # the ray extra: make setup installs it
import torch
from envopt.learn import config as C
from envopt.learn.checkpoint import build_networks
from envopt.learn.distributed import RaySettings, finished_episodes, frames_by_node, node_names, ray_collector
from envopt.learn.train import GROUP, Trainer, make_actor
from envopt.torchrl import EnvOptEnv

from conftest import BIN

WORLDS, STEPS = 4, 40


@contextlib.contextmanager
def deadline(seconds: float, what: str):
    def expired(signum, frame):
        raise TimeoutError(f"{what}: no result within {seconds} s")

    old = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def acted_with(actor, data) -> bool:
    """Whether the batch's recorded action distributions (loc, scale) are those of ``actor``."""
    with torch.no_grad():
        local = actor.module[0](data.select((GROUP, "observation")).clone())
    return all(torch.allclose(local.get((GROUP, k)), data.get((GROUP, k)), atol=1e-5) for k in ("loc", "scale"))


@pytest.fixture(scope="module")
def cluster():
    from ray.cluster_utils import Cluster

    os.environ["ENVOPT_BIN"] = str(BIN)  # what the collectors are told to start
    with deadline(120, "the Ray cluster's start"):
        c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
        c.add_node(num_cpus=1)
        ray.init(address=c.address, log_to_driver=False)
        c.wait_for_nodes(timeout=60)
    yield c
    ray.shutdown()
    c.shutdown()


def test_collectors_run_on_both_nodes_and_act_with_the_learners_weights(cluster):
    config = C.TrainConfig(worlds=WORLDS, steps_per_batch=STEPS, seed=3, action_repeat=5).validate()
    probe = EnvOptEnv(num_worlds=1, obstacles=config.obstacles, spawn_daemon=True)
    try:
        spec = probe.world_spec
    finally:
        probe.close()
    policy, _ = build_networks(config, spec)
    actor = make_actor(config, spec, policy)
    collector = ray_collector(config, actor, collectors=2)
    try:
        with deadline(180, "the first batch"):
            collector.update_policy_weights_(actor)
            it = iter(collector)
            first = next(it)
        # One rollout of each collector, stacked: both nodes of the cluster ran one.
        assert first.numel() == 2 * WORLDS * STEPS
        by_node = frames_by_node(first)
        assert len(node_names()) == 2
        assert set(by_node) == set(node_names()), (by_node, node_names())
        assert sorted(by_node.values()) == [WORLDS * STEPS] * 2

        # New weights on the learner reach the collectors: the action distributions the remote
        # actors recorded (loc, scale) are those of the learner's actor, before and after.
        def recorded_match_local(data) -> bool:
            return acted_with(actor, data)

        assert recorded_match_local(first)
        with torch.no_grad():
            for p in policy.parameters():
                p.mul_(0.5).add_(0.1)
        assert not recorded_match_local(first)
        with deadline(120, "the batch after the weight update"):
            collector.update_policy_weights_(actor)
            second = next(it)
        assert recorded_match_local(second)
        # Episodes' summaries come back with the data, when episodes end (500 steps each: the
        # batches here are shorter, so none may have).
        for e in finished_episodes(first) + finished_episodes(second):
            assert 0.0 <= e["success_rate"] <= 1.0
    finally:
        collector.shutdown()


def test_a_training_on_the_cluster_writes_a_checkpoint_and_says_where_it_collected(cluster, tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "envopt.train", "--ray", cluster.address, "--collectors", "2", "--spawn-daemon", "--worlds", str(WORLDS)]
    cmd += ["--steps-per-batch", str(STEPS), "--frames", "3200", "--epochs", "2", "--out", str(out), "--no-progress"]
    run = subprocess.run(cmd, env={**os.environ, "ENVOPT_BIN": str(BIN)}, capture_output=True, text=True, timeout=420, check=False)
    assert run.returncode == 0, run.stderr[-4000:]
    assert "collectors: 2 on 2 nodes" in run.stdout, run.stdout
    with open(out / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    # 2 collectors × 4 worlds × 40 steps a batch: 10 iterations to 3 200 frames.
    assert [int(r["frames"]) for r in rows] == [320 * (k + 1) for k in range(10)]
    assert {(r["collectors"], r["nodes"]) for r in rows} == {("2", "2")}
    counts = [int(part.split("=")[1]) for part in rows[-1]["frames_by_node"].split()]
    assert counts == [1600, 1600]
    state = torch.load(out / "checkpoint.pt", weights_only=False)
    assert state["frames"] == 3200 and state["episode_seeds"] is None


def test_the_trainer_sends_its_updated_weights_to_the_collectors(cluster, tmp_path):
    config = C.TrainConfig(worlds=WORLDS, steps_per_batch=STEPS, epochs=2, frames=640, out=str(tmp_path)).validate()
    trainer = Trainer(config, ray=RaySettings(cluster.address, collectors=2))
    try:
        before = [p.detach().clone() for p in trainer.policy.parameters()]
        with deadline(180, "two iterations on the cluster"):
            rows = trainer.train(progress=False)
        assert len(rows) == 2 and rows[-1]["nodes"] == 2
        assert any(not torch.equal(a, b) for a, b in zip(before, trainer.policy.parameters(), strict=True))
        # The batch after training was collected with the weights of the last update.
        with deadline(120, "a batch after training"):
            data = next(iter(trainer.collectors[0]))
        assert acted_with(trainer.actor, data)
    finally:
        trainer.close()


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--collectors", "2"], "need --ray ADDRESS"),
        (["--ray", "auto", "--collectors", "0"], "at least 1"),
        (["--ray", "auto", "--collectors", "2", "--collector-endpoints", "tcp/127.0.0.1:1"], "one per collector"),
    ],
)
def test_bad_ray_arguments_are_refused_before_anything_starts(args, says, capsys):
    from envopt.learn.train import main

    assert main(args) == 2
    assert says in capsys.readouterr().err


@pytest.fixture
def own_cluster():
    """A two-node cluster of the test's own, for the tests that break it."""
    from ray.cluster_utils import Cluster

    with deadline(120, "the Ray cluster's start"):
        c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
        worker = c.add_node(num_cpus=1)
        c.wait_for_nodes(timeout=60)
    yield c, worker
    c.shutdown()


def start_training(address: str, out: pathlib.Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "envopt.train", "--ray", address, "--collectors", "2", "--spawn-daemon", "--worlds", str(WORLDS)]
    cmd += ["--steps-per-batch", str(STEPS), "--frames", "1000000", "--epochs", "1", "--checkpoint-every", "1", "--out", str(out), "--no-progress"]
    return subprocess.Popen(cmd, env={**os.environ, "ENVOPT_BIN": str(BIN)}, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_rows(proc: subprocess.Popen, out: pathlib.Path, rows: int, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise AssertionError(f"the training ended early: {proc.communicate()[1][-3000:]}")
        try:
            with open(out / "metrics.csv", newline="") as fh:
                if len(list(csv.DictReader(fh))) >= rows:
                    return
        except FileNotFoundError:
            pass
        time.sleep(0.5)
    raise AssertionError(f"no {rows} rows of metrics within {seconds} s")


def stopped_with(proc: subprocess.Popen, seconds: float) -> tuple[int, str]:
    try:
        _, err = proc.communicate(timeout=seconds)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        raise AssertionError(f"the training did not stop within {seconds} s of the fault: {err[-3000:]}") from None
    return proc.returncode, err


def test_a_lost_node_stops_the_training_naming_it_and_keeps_the_checkpoint(own_cluster, tmp_path):
    cluster, worker = own_cluster
    proc = start_training(cluster.address, tmp_path)
    try:
        wait_for_rows(proc, tmp_path, 2, 180)
        cluster.remove_node(worker)
        code, err = stopped_with(proc, 120)
    finally:
        proc.kill()
    assert code == 1, err[-3000:]
    assert "a collector was lost" in err and f"/{worker.node_id[:6]} left the cluster" in err, err[-3000:]
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    assert state["iteration"] >= 2 and state["frames"] == 320 * state["iteration"]


def test_a_collectors_daemon_killed_stops_the_training_with_the_daemons_error(own_cluster, tmp_path):
    cluster, worker = own_cluster
    proc = start_training(cluster.address, tmp_path)
    try:
        wait_for_rows(proc, tmp_path, 1, 180)
        # The collectors' daemons: envopt serve processes started by the cluster's workers.
        daemons = subprocess.run(["pgrep", "-f", f"^{BIN} serve"], capture_output=True, text=True, check=False).stdout.split()
        assert len(daemons) == 2, daemons
        os.kill(int(daemons[0]), signal.SIGKILL)
        code, err = stopped_with(proc, 120)
    finally:
        proc.kill()
    assert code == 1, err[-3000:]
    assert "a collector's rollout failed: " in err, err[-3000:]
    assert any(f"/{n.node_id[:6]})" in err for n in (cluster.head_node, worker)), err[-3000:]
    assert any(kind in err for kind in ("DaemonUnavailable", "Timeout")), err[-3000:]


def test_the_offline_designer_trains_on_the_cluster_too(cluster, tmp_path):
    out = tmp_path / "offline"
    cmd = [
        sys.executable,
        "-m",
        "envopt.train",
        "--scenario",
        "offline",
        "--ray",
        cluster.address,
        "--collectors",
        "2",
        "--spawn-daemon",
        "--worlds",
        str(WORLDS),
    ]
    cmd += ["--steps-per-batch", "10", "--frames", "240", "--epochs", "1", "--out", str(out), "--no-progress"]
    run = subprocess.run(cmd, env={**os.environ, "ENVOPT_BIN": str(BIN)}, capture_output=True, text=True, timeout=420, check=False)
    assert run.returncode == 0, run.stderr[-4000:]
    assert "collectors: 2 on 2 nodes" in run.stdout, run.stdout
    with open(out / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    # 2 collectors × 4 worlds × 10 design turns a batch.
    assert [int(r["frames"]) for r in rows] == [80, 160, 240]
    assert rows[-1]["nodes"] == "2"
    state = torch.load(out / "checkpoint.pt", weights_only=False)
    assert state["frames"] == 240 and state["config"]["scenario"] == "offline"


def test_without_spawn_daemon_the_collectors_use_the_endpoint_from_their_nodes(cluster, daemon, tmp_path):
    # Both "nodes" are this machine: the test's daemon, at --endpoint, serves both collectors. No
    # binary to start one from (ENVOPT_BIN names none): a collector that tried would fail.
    out = tmp_path / "endpoint"
    cmd = [sys.executable, "-m", "envopt.train", "--ray", cluster.address, "--collectors", "2", "--endpoint", daemon.endpoint, "--worlds", str(WORLDS)]
    cmd += ["--steps-per-batch", "20", "--frames", "320", "--epochs", "1", "--out", str(out), "--no-progress"]
    env = {**os.environ, "ENVOPT_BIN": str(tmp_path / "no-such-envopt")}
    run = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=420, check=False)
    assert run.returncode == 0, run.stderr[-4000:]
    assert "collectors: 2 on 2 nodes" in run.stdout, run.stdout
