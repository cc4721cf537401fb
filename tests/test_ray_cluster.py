"""Collection on a simulated two-node Ray cluster (``ray.cluster_utils.Cluster``: a head and a
worker node of one CPU each, on this machine): TorchRL's ``RayCollector`` over envopt worlds,
each collector with a daemon it started on its node (``envopt.learn.distributed``).

Every wait has a deadline: the cluster's start, and each batch (an alarm raises in the test).
"""

import contextlib
import os
import signal

import pytest
import ray  # the ray extra: make setup installs it
import torch
from envopt.learn import config as C
from envopt.learn.checkpoint import build_networks
from envopt.learn.distributed import finished_episodes, frames_by_node, node_names, ray_collector
from envopt.learn.train import GROUP, make_actor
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
            with torch.no_grad():
                local = actor.module[0](data.select((GROUP, "observation")).clone())
            return all(torch.allclose(local.get((GROUP, k)), data.get((GROUP, k)), atol=1e-5) for k in ("loc", "scale"))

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
