"""PPO with a learned context: a transformer over the reset's example pairs (the paper's "PPO + Trans").

agents/ppo_continuous.py with one change: the agent is told about the episode's task by a context vector
that a transformer (fe_envs.rl.ExampleSetTransformer) computes from the reset's `info["function_data"]`,
once an episode, and the PPO loss trains the transformer with the policy. The paper's baseline for the
function encoder on tag (Ingebrand et al., ICML 2024, Section 5.2). The examples are not put into the
observation: a set of 200 pairs would be stored with every transition while it changes once an episode;
each stored step remembers its episode instead (fe_envs.rl.EpisodeContexts), and each mini-batch runs the
transformer, with gradients, on its own episodes' example sets (--episode-minibatches deals whole
episodes into the mini-batches, so that there are few of them).

    python agents/ppo_transformer.py --env-id fe/TagPO-v1 --n-example-points 200 --episode-minibatches

Its evaluation hands the policy each episode's reset examples, which tag's evaluation (every runner) does;
other ids are refused.
"""

import functools
import os
from dataclasses import dataclass
from typing import Literal

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.optim as optim
import tyro
from torch.distributions.normal import Normal

import fe_envs
from fe_envs import rl
from fe_envs.catalog import family_of

gym.register_envs(fe_envs)


@dataclass
class Args(rl.TransformerArgs, rl.RunArgs):
    """PPO with a transformer context: the arguments every agent takes (fe_envs.rl.RunArgs), the
    transformer's (fe_envs.rl.TransformerArgs), then PPO's."""

    exp_name: str = os.path.basename(__file__)[: -len(".py")]
    """the name of this experiment"""
    checkpoint_every: int = 25
    """with --save-model: write `<run_dir>/checkpoint.pt` every this many updates (0: only at the end)"""

    context: Literal["transformer"] = "transformer"
    """the context: a transformer over the reset's examples, trained with the PPO loss (the only one here;
    none, fe and oracle: agents/ppo_continuous.py)"""
    env_id: str = "fe/TagPO-v1"
    """a tag id of fe_envs.catalog (its evaluation hands the policy each episode's examples)"""
    n_example_points: int | None = None
    """example points per reset the transformer reads (default: 200, the paper's transformer's)"""
    example_inputs: Literal["uniform", "fixed"] = "uniform"
    """tag: example positions drawn anew at every reset, or the same at every reset ("fixed": the encoder's
    basis there is computed once, and 10,000 examples cost about 10 ms a reset instead of 0.2 s)"""

    total_timesteps: int = 1_000_000
    """total timesteps of the experiment"""
    learning_rate: float = 3e-4
    """the learning rate of the optimizer"""
    num_envs: int = 1
    """the number of parallel environments (SyncVectorEnv)"""
    num_steps: int = 2048
    """the number of steps to run in each environment per policy rollout"""
    # cleanrl's defaults, kept here. The paper's tag PPO (Ingebrand et al., ICML 2024, Appendix; the library
    # defaults of the PPO its code used) anneals neither: constant learning rate, unclipped value loss.
    # benchmarks/tag.py and docs/agents.md's tag command pass --no-anneal-lr --no-clip-vloss.
    anneal_lr: bool = True
    """anneal the learning rate linearly to 0 (--no-anneal-lr: constant, the paper's tag setting)"""
    gamma: float = 0.99
    """the discount factor gamma"""
    gae_lambda: float = 0.95
    """the lambda for the general advantage estimation"""
    num_minibatches: int = 32
    """the number of mini-batches"""
    episode_minibatches: bool = False
    """deal whole episodes, not single steps, into the mini-batches (fe_envs.rl.episode_minibatches): the
    transformer then runs on a mini-batch's own episodes only (4x fewer example sets on tag's benchmark)"""
    update_epochs: int = 10
    """the K epochs to update the policy"""
    norm_adv: bool = True
    """advantage normalization"""
    clip_coef: float = 0.2
    """the surrogate clipping coefficient"""
    clip_vloss: bool = True
    """use a clipped loss for the value function (--no-clip-vloss: plain MSE, the paper's tag setting)"""
    ent_coef: float = 0.0
    """coefficient of the entropy"""
    vf_coef: float = 0.5
    """coefficient of the value function"""
    max_grad_norm: float = 0.5
    """the maximum norm for the gradient clipping"""
    target_kl: float | None = None
    """the target KL divergence threshold (early stop of the update epochs)"""
    norm_obs: bool = True
    """standardise observations with running statistics (saved in the model's state_dict)"""
    norm_reward: bool = True
    """scale rewards by the running std of the discounted return"""
    hidden_size: int = 64
    """width of the hidden layers of actor and critic"""
    n_layers: int = 2
    """number of hidden layers of actor and critic"""
    activation: Literal["tanh", "relu"] = "tanh"
    """activation of the hidden layers"""
    context_skip: bool = False
    """feed the context again at the last hidden layer (the paper's tag network), not only at the input"""

    eval_every: int = 25
    """evaluate on the held-out splits every this many updates (0: only at the end)"""

    # to be filled in runtime
    batch_size: int = 0
    """the batch size (computed in runtime)"""
    minibatch_size: int = 0
    """the mini-batch size (computed in runtime)"""
    num_iterations: int = 0
    """the number of iterations (computed in runtime)"""


def rescale_actions(env: gym.Env) -> gym.Env:
    """The last wrappers of the stack (fe_envs.rl.make_env has the rest): the policy acts in
    [-1, 1] whatever the box (tag's is [0, 1], the pendulum's [-2, 2]); float32 bounds keep Box quiet."""
    if not isinstance(env.action_space, gym.spaces.Box):
        raise ValueError(
            f"ppo_continuous.py needs Box actions; {env.spec.id if env.spec else env} has "
            f"{env.action_space} (Discrete actions: agents/dqn.py)"
        )
    env = gym.wrappers.RescaleAction(env, np.float32(-1.0), np.float32(1.0))
    return gym.wrappers.ClipAction(env)


def layer_init(layer: nn.Linear, std: float = np.sqrt(2), bias_const: float = 0.0) -> nn.Linear:
    torch.nn.init.orthogonal_(layer.weight, std)
    torch.nn.init.constant_(layer.bias, bias_const)
    return layer


class MLP(nn.Module):
    """Hidden layers over the whole observation; with `skip`, the context joins again before the output."""

    def __init__(self, obs_dim, ctx_dim, out_dim, args: Args, out_std: float) -> None:
        super().__init__()
        act = {"tanh": nn.Tanh, "relu": nn.ReLU}[args.activation]
        layers, width = [], obs_dim
        for _ in range(args.n_layers):
            layers += [layer_init(nn.Linear(width, args.hidden_size)), act()]
            width = args.hidden_size
        self.body = nn.Sequential(*layers)
        self.skip_dim = ctx_dim if args.context_skip else 0
        self.head = layer_init(nn.Linear(width + self.skip_dim, out_dim), std=out_std)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.body(x)
        if self.skip_dim:  # the context is the observation's tail (the wrappers concatenate it)
            h = torch.cat([h, x[..., -self.skip_dim :]], -1)
        return self.head(h)


class Agent(nn.Module):
    """Actor and critic over the observation and the context that `context_net` computes from the
    episode's examples (`inputs` appends it)."""

    def __init__(
        self, obs_dim: int, ctx_dim: int, action_dim: int, args: Args, context_net: nn.Module
    ) -> None:
        super().__init__()
        self.norm_obs = args.norm_obs
        self.obs_rms = rl.RunningMeanStd((obs_dim,))
        self.context_net = context_net  # its weights are the agent's: the PPO loss trains it
        self.critic = MLP(obs_dim + ctx_dim, ctx_dim, 1, args, out_std=1.0)
        self.actor_mean = MLP(obs_dim + ctx_dim, ctx_dim, action_dim, args, out_std=0.01)
        self.actor_logstd = nn.Parameter(torch.zeros(1, action_dim))

    def inputs(self, obs: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """The networks' input: the (normalised) observation, then the learned context."""
        return torch.cat([obs, context], -1)

    def observe(self, raw: np.ndarray, device: torch.device, learn: bool = False) -> torch.Tensor:
        """The networks' input for the envs' observations `raw`; with `learn`, the normalisation
        statistics take them in first."""
        x = np.asarray(raw, np.float32)
        if not self.norm_obs:
            return torch.as_tensor(x, device=device)
        if learn:
            self.obs_rms.update(x)
        return torch.as_tensor(self.obs_rms.normalize(x), device=device)

    def get_value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic(x)

    def get_action_and_value(self, x: torch.Tensor, action: torch.Tensor | None = None):
        action_mean = self.actor_mean(x)
        action_std = torch.exp(self.actor_logstd.expand_as(action_mean))
        # No argument validation: the networks' outputs are finite by construction, and the checks cost
        # a tenth of an acting step.
        probs = Normal(action_mean, action_std, validate_args=False)
        if action is None:
            action = probs.sample()
        return action, probs.log_prob(action).sum(1), probs.entropy().sum(1), self.critic(x)


class RolloutCarry:
    """What the rollout carries from one vector step to the next besides the observation: the return's
    normalisation and the done flags (rl.ReturnNormalizer), and each slot's latest reset info (its
    episode's examples). The rollout and a resumed run's replay (`learn=False`) go through `after_step`."""

    def __init__(self, args: Args) -> None:
        self.returns = rl.ReturnNormalizer(args.num_envs, args.gamma, enabled=args.norm_reward)
        self.starts: list[dict | None] = [None] * args.num_envs

    def reset(self, _obs, infos: dict) -> None:
        self.starts[:] = rl.vector_reset_infos(infos, range(len(self.starts)))

    def after_step(self, reward, terminations, truncations, infos, learn: bool = True) -> np.ndarray:
        """The rewards to learn from (scaled with `learn`); the new episodes' reset infos kept."""
        reward = self.returns.step(reward, terminations, truncations, learn)
        over = np.flatnonzero(self.returns.episode_over)  # under SAME_STEP autoreset, infos hold their resets
        for i, info in zip(over, rl.vector_reset_infos(infos, over) if len(over) else [], strict=True):
            self.starts[i] = info
        return reward

    def replayed(self, _obs, _actions, _next_obs, reward, terminations, truncations, infos) -> None:
        """`after_step` as rl.ActionHistory.replay calls back."""
        self.after_step(reward, terminations, truncations, infos, learn=False)


def greedy_policy(agent: Agent, device: torch.device):
    """The deterministic policy (the mean action) on a batch of observations, for the evaluations."""

    def act(obs: np.ndarray, reset_infos: list[dict]) -> np.ndarray:
        with torch.no_grad():
            context = rl.contexts_of_infos(agent.context_net, reset_infos, device)
            return agent.actor_mean(agent.inputs(agent.observe(obs, device), context)).cpu().numpy()

    return act


def evaluate(agent: Agent, args: Args, runner_evals, device: torch.device) -> dict:
    """The deterministic policy on every evaluation split: tag's every runner."""
    seed, act = args.seed + rl.EVAL_SEED_OFFSET, greedy_policy(agent, device)
    return {name: e.run(act, seed) for name, e in runner_evals.items()}


def current_contexts(agent: Agent, episodes: rl.EpisodeContexts) -> torch.Tensor:
    """The running episodes' contexts, for acting (recomputed when the weights or the episodes change)."""
    with torch.no_grad():
        return episodes.contexts(agent.context_net, torch.as_tensor(episodes.row))


if __name__ == "__main__":
    args = tyro.cli(Args)
    setup = rl.setup_errors_in_one_line()  # a bad flag, id or budget: one line, not a traceback
    args.batch_size = int(args.num_envs * args.num_steps)
    args.minibatch_size = int(args.batch_size // args.num_minibatches)
    device, resumed, start_iteration = rl.load_resumed(args)
    unit = f"update ({args.num_envs} envs x {args.num_steps} steps)"
    args.num_iterations = rl.plan_iterations(args.total_timesteps, args.batch_size, unit, start_iteration)
    run = rl.Run.start(args, device, resumed)  # TensorBoard (a new run, or the resumed one), seeds
    rng, writer = run.rng, run.writer  # rng: the minibatch order

    # Tag: every runner of each split, equally often, on fixed episodes; other envs: one vector env per split.
    runner_evals = rl.runner_evaluations(args, run.encoder, rescale_actions)
    if runner_evals is None:
        raise ValueError(
            "ppo_transformer.py reads each evaluation episode's examples, which only tag's evaluation "
            f"(every runner) hands the policy; received --env-id {args.env_id}"
        )
    envs, _ = rl.make_run_envs(args, run.encoder, rescale_actions, with_eval=False, run_dir=run.run_dir)
    assert isinstance(envs.single_action_space, gym.spaces.Box), "only continuous action space is supported"

    obs_dim = int(np.prod(envs.single_observation_space.shape))
    action_dim = int(np.prod(envs.single_action_space.shape))
    family = family_of(args.env_id)
    context_net = rl.ExampleSetTransformer.from_args(args, family.n, family.m)
    agent = Agent(obs_dim, args.transformer_context_dim, action_dim, args, context_net).to(device)
    optimizer = optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)
    carry = RolloutCarry(args)  # --norm-reward's return scale, the done flags, the episodes' examples

    obs = torch.zeros((args.num_steps, args.num_envs, obs_dim)).to(device)
    actions = torch.zeros((args.num_steps, args.num_envs, action_dim)).to(device)
    logprobs = torch.zeros((args.num_steps, args.num_envs)).to(device)
    rewards = torch.zeros((args.num_steps, args.num_envs)).to(device)
    dones = torch.zeros((args.num_steps, args.num_envs)).to(device)
    values = torch.zeros((args.num_steps, args.num_envs)).to(device)
    episode_rows = torch.zeros((args.num_steps, args.num_envs), dtype=torch.long)  # each step's episode

    # A checkpoint holds the actions taken (rl.ActionHistory): a resumed run replays them, which puts
    # the envs back mid-episode and the discounted return and the current episodes' examples with them.
    # One written before that existed holds no actions: the run goes on with new episodes.
    stateful = {"agent": agent, "optimizer": optimizer, "return_rms": carry.returns.rms}
    exact = resumed is not None and "actions" in resumed["state_dicts"]
    if exact:
        stateful["actions"] = rl.ActionHistory(envs.action_space, args.seed)
    global_step, env_seed = run.restore(stateful)
    history = stateful.setdefault("actions", rl.ActionHistory(envs.action_space, env_seed))
    if exact:
        print(f"resuming: replaying {len(history):,} vector steps to restore the envs")
        last_raw = history.replay(envs, carry.replayed, carry.reset)
        next_obs = agent.observe(last_raw, device)  # the checkpoint's statistics
    else:
        next_obs_raw, reset_infos = envs.reset(seed=env_seed)
        envs.action_space.seed(env_seed)
        next_obs = agent.observe(next_obs_raw, device, learn=True)
        carry.reset(next_obs_raw, reset_infos)
    # Each episode's examples, and the current episodes' contexts (in the update, again with gradients).
    episodes = rl.EpisodeContexts(args.num_envs, device)
    for i, info in enumerate(carry.starts):
        episodes.start(i, info)
    next_done = torch.as_tensor(carry.returns.episode_over, dtype=torch.float32, device=device)

    final_eval = None
    setup.done()
    for iteration in range(start_iteration + 1, args.num_iterations + 1):
        if args.anneal_lr:
            frac = 1.0 - (iteration - 1.0) / args.num_iterations
            optimizer.param_groups[0]["lr"] = frac * args.learning_rate
        episodes.keep_current()
        context = current_contexts(agent, episodes)

        for step in range(0, args.num_steps):
            global_step += args.num_envs
            obs[step] = next_obs
            dones[step] = next_done
            episode_rows[step] = torch.as_tensor(episodes.row)

            with torch.no_grad():
                action, logprob, _, value = agent.get_action_and_value(agent.inputs(next_obs, context))
                values[step] = value.flatten()
            actions[step] = action
            logprobs[step] = logprob

            sent = action.cpu().numpy()
            next_obs_raw, reward, terminations, truncations, infos = envs.step(sent)
            history.append(sent)
            reward = torch.as_tensor(
                carry.after_step(reward, terminations, truncations, infos), dtype=torch.float32, device=device
            )
            run.log.record_episodes(writer, infos, global_step)
            # Truncation is not termination: a time limit cuts an episode that would have gone on, so a
            # truncated step bootstraps with gamma * V(final observation). Under SAME_STEP autoreset
            # `next_obs_raw` already holds the next episode's first observation; the final one is in
            # infos["final_obs"]. Terminated steps bootstrap with nothing.
            for i in np.flatnonzero(truncations & ~terminations):
                with torch.no_grad():
                    final_obs = agent.observe(np.asarray(infos["final_obs"][i])[None], device)
                    x = agent.inputs(final_obs, context[i : i + 1])
                    reward[i] += args.gamma * agent.get_value(x).item()
            rewards[step] = reward
            if carry.returns.episode_over.any():
                for i in np.flatnonzero(carry.returns.episode_over):
                    episodes.start(int(i), carry.starts[i])
                context = current_contexts(agent, episodes)
            next_obs = agent.observe(next_obs_raw, device, learn=True)
            next_done = torch.as_tensor(carry.returns.episode_over, dtype=torch.float32, device=device)

        # bootstrap value if not done (GAE; a done step's bootstrap is already in its reward)
        with torch.no_grad():
            next_value = agent.get_value(agent.inputs(next_obs, context)).reshape(1, -1)
            advantages = torch.zeros_like(rewards).to(device)
            lastgaelam = 0
            for t in reversed(range(args.num_steps)):
                if t == args.num_steps - 1:
                    nextnonterminal = 1.0 - next_done
                    nextvalues = next_value
                else:
                    nextnonterminal = 1.0 - dones[t + 1]
                    nextvalues = values[t + 1]
                delta = rewards[t] + args.gamma * nextvalues * nextnonterminal - values[t]
                advantages[t] = lastgaelam = (
                    delta + args.gamma * args.gae_lambda * nextnonterminal * lastgaelam
                )
            returns = advantages + values

        b_obs = obs.reshape((-1, obs_dim))
        b_logprobs = logprobs.reshape(-1)
        b_actions = actions.reshape((-1, action_dim))
        b_advantages = advantages.reshape(-1)
        b_returns = returns.reshape(-1)
        b_values = values.reshape(-1)
        b_rows = episode_rows.reshape(-1)

        b_inds = np.arange(args.batch_size)
        b_episodes = rl.step_episodes(dones.cpu().numpy()) if args.episode_minibatches else None
        clipfracs = []
        for _epoch in range(args.update_epochs):
            if args.episode_minibatches:
                minibatches = rl.episode_minibatches(b_episodes, args.num_minibatches, rng)
            else:
                rng.shuffle(b_inds)
                minibatches = [
                    b_inds[start : start + args.minibatch_size]
                    for start in range(0, args.batch_size, args.minibatch_size)
                ]
            for mb_inds in minibatches:
                # the contexts again, with gradients, so that the loss trains the transformer
                mb_context = episodes.contexts(agent.context_net, b_rows[mb_inds])
                _, newlogprob, entropy, newvalue = agent.get_action_and_value(
                    agent.inputs(b_obs[mb_inds], mb_context), b_actions[mb_inds]
                )
                logratio = newlogprob - b_logprobs[mb_inds]
                ratio = logratio.exp()

                with torch.no_grad():
                    # calculate approx_kl http://joschu.net/blog/kl-approx.html
                    old_approx_kl = (-logratio).mean()
                    approx_kl = ((ratio - 1) - logratio).mean()
                    clipfracs += [((ratio - 1.0).abs() > args.clip_coef).float().mean().item()]

                mb_advantages = b_advantages[mb_inds]
                if args.norm_adv and len(mb_inds) > 1:
                    mb_advantages = (mb_advantages - mb_advantages.mean()) / (mb_advantages.std() + 1e-8)

                # Policy loss
                pg_loss1 = -mb_advantages * ratio
                pg_loss2 = -mb_advantages * torch.clamp(ratio, 1 - args.clip_coef, 1 + args.clip_coef)
                pg_loss = torch.max(pg_loss1, pg_loss2).mean()

                # Value loss
                newvalue = newvalue.view(-1)
                if args.clip_vloss:
                    v_loss_unclipped = (newvalue - b_returns[mb_inds]) ** 2
                    v_clipped = b_values[mb_inds] + torch.clamp(
                        newvalue - b_values[mb_inds], -args.clip_coef, args.clip_coef
                    )
                    v_loss_clipped = (v_clipped - b_returns[mb_inds]) ** 2
                    v_loss = 0.5 * torch.max(v_loss_unclipped, v_loss_clipped).mean()
                else:
                    v_loss = 0.5 * ((newvalue - b_returns[mb_inds]) ** 2).mean()

                entropy_loss = entropy.mean()
                loss = pg_loss - args.ent_coef * entropy_loss + v_loss * args.vf_coef

                optimizer.zero_grad()
                loss.backward()
                # Clipping goes between backward and step: after step it would change nothing.
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()

            if args.target_kl is not None and approx_kl > args.target_kl:
                break

        y_pred, y_true = b_values.cpu().numpy(), b_returns.cpu().numpy()
        var_y = np.var(y_true)
        explained_var = np.nan if var_y == 0 else 1 - np.var(y_true - y_pred) / var_y

        writer.add_scalar("charts/learning_rate", optimizer.param_groups[0]["lr"], global_step)
        writer.add_scalar("losses/value_loss", v_loss.item(), global_step)
        writer.add_scalar("losses/policy_loss", pg_loss.item(), global_step)
        writer.add_scalar("losses/entropy", entropy_loss.item(), global_step)
        writer.add_scalar("losses/old_approx_kl", old_approx_kl.item(), global_step)
        writer.add_scalar("losses/approx_kl", approx_kl.item(), global_step)
        writer.add_scalar("losses/clipfrac", np.mean(clipfracs), global_step)
        writer.add_scalar("losses/explained_variance", explained_var, global_step)
        run.report(global_step, args.num_iterations * args.batch_size)

        if iteration == args.num_iterations or (args.eval_every and iteration % args.eval_every == 0):
            final_eval = run.evaluate(
                functools.partial(evaluate, agent, args, runner_evals, device), global_step
            )
        last = iteration == args.num_iterations
        if args.save_model and (last or (args.checkpoint_every and iteration % args.checkpoint_every == 0)):
            run.save(global_step, iteration, stateful)

    run.finish(agent, global_step, final_eval, [envs, *runner_evals.values()])
