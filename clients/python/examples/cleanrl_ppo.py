"""PPO with continuous actions in CleanRL's single-file style, on envopt's online scenario.

The only envopt line is the environment's: the PettingZoo env goes through SuperSuit's vector
envs (every obstacle is one slot of the vector env, sharing one policy), as CleanRL's PettingZoo
scripts do. The rest is a plain PPO loop on a Gymnasium vector env.

    python clients/python/examples/cleanrl_ppo.py [--endpoint EP | --spawn] [--total-timesteps 4096]

Prints one line per update: the global step, the mean SPL of the episodes that ended in it (from
envopt's summary in ``info["envopt_episode"]``), and the losses.
"""

import argparse
import time

import numpy as np
import supersuit as ss
import torch
from torch import nn
from torch.distributions.normal import Normal

from envopt.pettingzoo import online_v0


def parse_args():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447")
    p.add_argument("--spawn", action="store_true", help="start a private daemon (the built binary, or $ENVOPT_BIN)")
    p.add_argument("--obstacles", type=int, default=4)
    p.add_argument("--num-envs", type=int, default=2, help="copies of the PettingZoo env (each contributes one slot per obstacle)")
    p.add_argument("--max-cycles", type=int, default=100)
    p.add_argument("--total-timesteps", type=int, default=4096)
    p.add_argument("--num-steps", type=int, default=128, help="steps per rollout, per slot")
    p.add_argument("--learning-rate", type=float, default=3e-4)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--num-minibatches", type=int, default=4)
    p.add_argument("--update-epochs", type=int, default=4)
    p.add_argument("--clip-coef", type=float, default=0.2)
    p.add_argument("--ent-coef", type=float, default=0.0)
    p.add_argument("--vf-coef", type=float, default=0.5)
    p.add_argument("--max-grad-norm", type=float, default=0.5)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--threads", type=int, default=1, help="torch threads (1 keeps the speed steady on a busy machine)")
    return p.parse_args()


def layer(n_in, n_out, std=2**0.5, bias=0.0):
    lin = nn.Linear(n_in, n_out)
    nn.init.orthogonal_(lin.weight, std)
    nn.init.constant_(lin.bias, bias)
    return lin


class Agent(nn.Module):
    def __init__(self, obs_dim, act_dim, obs_scale, act_scale):
        super().__init__()
        self.register_buffer("obs_scale", torch.as_tensor(obs_scale, dtype=torch.float32))
        self.register_buffer("act_scale", torch.as_tensor(act_scale, dtype=torch.float32))
        self.critic = nn.Sequential(layer(obs_dim, 64), nn.Tanh(), layer(64, 64), nn.Tanh(), layer(64, 1, std=1.0))
        self.actor_mean = nn.Sequential(layer(obs_dim, 64), nn.Tanh(), layer(64, 64), nn.Tanh(), layer(64, act_dim, std=0.01))
        self.actor_logstd = nn.Parameter(torch.zeros(1, act_dim))

    def get_value(self, x):
        return self.critic(x / self.obs_scale)

    def get_action_and_value(self, x, action=None):
        x = x / self.obs_scale
        mean = self.actor_mean(x) * self.act_scale
        std = torch.exp(self.actor_logstd).expand_as(mean) * self.act_scale
        dist = Normal(mean, std)
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action).sum(1), dist.entropy().sum(1), self.critic(x)


def main():
    args = parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)

    env = online_v0.parallel_env(obstacles=args.obstacles, max_cycles=args.max_cycles, endpoint=args.endpoint, spawn_daemon=args.spawn)
    envs = ss.pettingzoo_env_to_vec_env_v1(env)
    envs = ss.concat_vec_envs_v1(envs, args.num_envs, num_cpus=0, base_class="gymnasium")
    try:
        train(args, envs)
    finally:
        envs.close()
        env.close()  # the original: SuperSuit's vector env holds copies of it


def train(args, envs):
    n, obs_space, act_space = envs.num_envs, envs.observation_space, envs.action_space
    low, high = act_space.low, act_space.high
    agent = Agent(obs_space.shape[0], act_space.shape[0], np.maximum(np.abs(obs_space.high), 1e-6), high)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)

    obs = torch.zeros((args.num_steps, n, *obs_space.shape))
    actions = torch.zeros((args.num_steps, n, *act_space.shape))
    logprobs, rewards, dones, values = (torch.zeros((args.num_steps, n)) for _ in range(4))

    batch_size = args.num_steps * n
    minibatch_size = batch_size // args.num_minibatches
    updates = max(1, args.total_timesteps // batch_size)
    global_step, start = 0, time.time()
    next_obs, _ = envs.reset(seed=args.seed)
    next_obs, next_done = torch.as_tensor(next_obs), torch.zeros(n)
    print(f"{n} slots ({args.num_envs} envs x {args.obstacles} obstacles), {updates} updates of {batch_size} steps")
    for update in range(updates):
        spls = []
        for step in range(args.num_steps):
            global_step += n
            obs[step], dones[step] = next_obs, next_done
            with torch.no_grad():
                action, logprob, _, value = agent.get_action_and_value(next_obs)
            values[step], actions[step], logprobs[step] = value.flatten(), action, logprob
            next_obs, reward, terminated, truncated, infos = envs.step(np.clip(action.numpy(), low, high))
            rewards[step] = torch.as_tensor(reward, dtype=torch.float32)
            next_obs, next_done = torch.as_tensor(next_obs), torch.as_tensor(np.logical_or(terminated, truncated), dtype=torch.float32)
            # One summary per finished episode: the first slot of each env copy carries it.
            spls += [info["envopt_episode"]["spl"] for k, info in enumerate(infos) if "envopt_episode" in info and k % args.obstacles == 0]

        with torch.no_grad():  # generalized advantage estimation
            next_value = agent.get_value(next_obs).reshape(1, -1)
            advantages = torch.zeros_like(rewards)
            lastgaelam = 0
            for t in reversed(range(args.num_steps)):
                nonterminal = 1.0 - (next_done if t == args.num_steps - 1 else dones[t + 1])
                nextvalues = next_value if t == args.num_steps - 1 else values[t + 1]
                delta = rewards[t] + args.gamma * nextvalues * nonterminal - values[t]
                advantages[t] = lastgaelam = delta + args.gamma * args.gae_lambda * nonterminal * lastgaelam
            returns = advantages + values

        b_obs, b_actions = obs.reshape((-1, *obs_space.shape)), actions.reshape((-1, *act_space.shape))
        b_logprobs, b_advantages, b_returns = logprobs.reshape(-1), advantages.reshape(-1), returns.reshape(-1)
        order = np.arange(batch_size)
        for _epoch in range(args.update_epochs):
            np.random.shuffle(order)
            for begin in range(0, batch_size, minibatch_size):
                mb = order[begin : begin + minibatch_size]
                _, newlogprob, entropy, newvalue = agent.get_action_and_value(b_obs[mb], b_actions[mb])
                ratio = (newlogprob - b_logprobs[mb]).exp()
                mb_adv = b_advantages[mb]
                mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                pg_loss = torch.max(-mb_adv * ratio, -mb_adv * torch.clamp(ratio, 1 - args.clip_coef, 1 + args.clip_coef)).mean()
                v_loss = 0.5 * ((newvalue.view(-1) - b_returns[mb]) ** 2).mean()
                loss = pg_loss - args.ent_coef * entropy.mean() + v_loss * args.vf_coef
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()

        spl = f"{np.mean(spls):.3f}" if spls else "nan"
        print(
            f"update {update}: global_step {global_step}, episodes {len(spls)}, spl {spl}, "
            f"policy_loss {pg_loss.item():.4f}, value_loss {v_loss.item():.4f}, sps {int(global_step / (time.time() - start))}"
        )


if __name__ == "__main__":
    main()
