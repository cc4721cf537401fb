"""Multi-agent PPO (MAPPO, or IPPO with --ippo) in TorchRL, laid out as TorchRL's multi-agent
PPO tutorial for VMAS's "navigation": only the line that builds the environment names envopt.
Everything after it reads the env's ``n_agents``, ``reward_key``, ``action_key`` and specs, and
the keys of the ``"agents"`` group, as the tutorial does with ``VmasEnv``. Here the agents are
envopt's obstacles, each of them a policy acting on its own observation; the critic sees the
observations of all of them (MAPPO).

python clients/python/examples/torchrl_mappo.py [--spawn | --endpoint tcp/127.0.0.1:7447] [--frames 1200] [--threads 1]

Each iteration prints its frames, the mean reward of the episodes that ended in it and the
three PPO losses.
"""

import argparse

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torchrl.collectors import Collector
from torchrl.data.replay_buffers import ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.data.replay_buffers.storages import LazyTensorStorage
from torchrl.envs import RewardSum, TransformedEnv
from torchrl.envs.utils import MarlGroupMapType, check_env_specs
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from envopt.torchrl import EnvOptEnv


def main(a):
    torch.manual_seed(a.seed)
    torch.set_num_threads(a.threads)
    device = torch.device("cpu")

    # Sampling: each batch is num_envs environments stepped max_steps times.
    frames_per_batch = a.frames_per_batch
    total_frames = a.frames
    max_steps = a.max_steps
    num_envs = max(frames_per_batch // max_steps, 1)
    n_agents = a.n_agents
    # Training: epochs of minibatches over each batch.
    num_epochs, minibatch_size = a.epochs, a.minibatch
    lr, max_grad_norm = a.lr, 1.0
    clip_epsilon, gamma, lmbda, entropy_eps = 0.2, 0.99, 0.9, 1e-4

    # The environment: the one line that differs from the tutorial's.
    env = EnvOptEnv(num_envs, obstacles=n_agents, max_steps=max_steps, group_map=MarlGroupMapType.ALL_IN_ONE_GROUP, endpoint=a.endpoint, spawn_daemon=a.spawn)

    env = TransformedEnv(env, RewardSum(in_keys=[env.reward_key], out_keys=[("agents", "episode_reward")]))
    env.set_seed(a.seed)
    check_env_specs(env)
    print(f"{env.n_agents} agents in {env.batch_size[0]} environments, keys {env.reward_key} {env.action_key}")

    # Policy: one MLP per agent (shared parameters), each on its own observation, giving the
    # loc and scale of a tanh-normal within the action bounds.
    obs_width = env.observation_spec["agents", "observation"].shape[-1]
    action_spec = env.full_action_spec_unbatched[env.action_key]
    policy_net = torch.nn.Sequential(
        MultiAgentMLP(
            n_agent_inputs=obs_width,
            n_agent_outputs=2 * action_spec.shape[-1],
            n_agents=env.n_agents,
            centralized=False,
            share_params=True,
            device=device,
            depth=2,
            num_cells=a.cells,
            activation_class=torch.nn.Tanh,
        ),
        NormalParamExtractor(),
    )
    policy_module = TensorDictModule(policy_net, in_keys=[("agents", "observation")], out_keys=[("agents", "loc"), ("agents", "scale")])
    policy = ProbabilisticActor(
        module=policy_module,
        spec=action_spec,
        in_keys=[("agents", "loc"), ("agents", "scale")],
        out_keys=[env.action_key],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=True,
    )

    # Critic: a value per agent; centralized (MAPPO) it reads every agent's observation.
    critic_net = MultiAgentMLP(
        n_agent_inputs=obs_width,
        n_agent_outputs=1,
        n_agents=env.n_agents,
        centralized=not a.ippo,
        share_params=True,
        device=device,
        depth=2,
        num_cells=a.cells,
        activation_class=torch.nn.Tanh,
    )
    critic = ValueOperator(module=critic_net, in_keys=[("agents", "observation")], out_keys=[("agents", "state_value")])

    collector = Collector(env, policy, device=device, storing_device=device, frames_per_batch=frames_per_batch, total_frames=total_frames)
    replay_buffer = ReplayBuffer(storage=LazyTensorStorage(frames_per_batch, device=device), sampler=SamplerWithoutReplacement(), batch_size=minibatch_size)

    loss_module = ClipPPOLoss(actor_network=policy, critic_network=critic, clip_epsilon=clip_epsilon, entropy_coeff=entropy_eps, normalize_advantage=False)
    loss_module.set_keys(
        reward=env.reward_key, action=env.action_key, value=("agents", "state_value"), done=("agents", "done"), terminated=("agents", "terminated")
    )
    loss_module.make_value_estimator(ValueEstimators.GAE, gamma=gamma, lmbda=lmbda)
    GAE = loss_module.value_estimator
    optim = torch.optim.Adam(loss_module.parameters(), lr)

    try:
        for i, data in enumerate(collector):
            # The episode ends for every agent at once: the env's done (one per environment) is
            # expanded to each agent, where the value estimator reads it.
            agent_shape = data.get_item_shape(("next", env.reward_key))
            for flag in ("done", "terminated"):
                data.set(("next", "agents", flag), data.get(("next", flag)).unsqueeze(-1).expand(agent_shape))
            with torch.no_grad():
                GAE(data, params=loss_module.critic_network_params, target_params=loss_module.target_critic_network_params)
            replay_buffer.extend(data.reshape(-1))

            for _ in range(num_epochs):
                for _ in range(frames_per_batch // minibatch_size):
                    losses = loss_module(replay_buffer.sample())
                    loss = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_(loss_module.parameters(), max_grad_norm)
                    optim.step()
                    optim.zero_grad()
            collector.update_policy_weights_()

            done = data.get(("next", "agents", "done"))
            episode_reward = data.get(("next", "agents", "episode_reward"))[done].mean().item()
            step_reward = data.get(("next", env.reward_key)).mean().item()
            print(
                f"iteration {i}: frames {data.numel()}, episode_reward_mean {episode_reward:.4f}, reward_mean {step_reward:.4f}, "
                + ", ".join(f"{k} {losses[k].item():.4f}" for k in ("loss_objective", "loss_critic", "loss_entropy"))
            )
    finally:
        collector.shutdown()
        env.close()


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447")
    p.add_argument("--spawn", action="store_true", help="start a private daemon")
    p.add_argument("--frames", type=int, default=1200, help="total frames (environment steps over all environments)")
    p.add_argument("--frames-per-batch", type=int, default=600)
    p.add_argument("--max-steps", type=int, default=100, help="episode length, after which an episode is truncated")
    p.add_argument("--n-agents", type=int, default=10)
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--minibatch", type=int, default=200)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--cells", type=int, default=64, help="hidden units per layer")
    p.add_argument("--ippo", action="store_true", help="decentralized critic (IPPO) instead of MAPPO's centralized one")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    main(p.parse_args())
