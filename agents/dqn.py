"""DQN for Discrete actions, zero-shot across tasks with one flag (after cleanrl's dqn.py / dqn_atari.py).

`--context none|fe|oracle` chooses what the agent is told about the episode's task (for
fe/MsPacmanGoal, the goal): nothing, the function-encoder coefficients of the reward function, or
the true scaled goal. `--head psi` is the paper's value head, Q(s, a, c) = Σ_k ψ_{a,k}(s, c)·c_k,
linear in the context as successor features are. An MLP reads the RAM (`--obs-type ram`), the Nature
CNN the 4×84×84 frames (`--obs-type pixels`).

The paper's training loop: each cycle of `--train-frequency` steps is followed by `--gradient-steps`
gradient steps and one soft target update; each sampled transition is relabelled with
`--relabel-goals` K goals drawn from the training goals (one draw per gradient step, shared by the
batch), its reward, termination and context recomputed for every (transition, goal) pair; the TD
target is the Boltzmann expectation of the target network's values. The state is embedded once per
transition and the context enters at the last hidden layer, so K pairs cost little more than one.
`--relabel future` is HER instead (with `--context oracle`): each transition's own goal and K - 1
positions reached later in its episode. Every training and held-out goal is evaluated every
`--eval-every` steps and at the end, greedily once (`train`, `test`) and with the Boltzmann policy
`--eval-boltzmann-episodes` times (`train_boltzmann`, `test_boltzmann`, the paper's); a JSON summary,
naming where the run departs from the paper's DQN (`paper_deviations`), is written beside the logs.

    python agents/dqn.py --env-id fe/MsPacmanGoal-v2 --obs-type ram --context fe --head psi
"""

import os
from dataclasses import dataclass
from typing import Literal

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import torch.optim as optim
import tyro

import fe_envs
from fe_envs import rl
from fe_envs.catalog import family_of
from fe_envs.rl import goals
from fe_envs.rl.goals import ReplayBuffer
from fe_envs.rl.goals import q_policy as greedy  # greedy unless given a temperature (scripts/ read it)

gym.register_envs(fe_envs)


@dataclass
class Args(rl.TransformerArgs, rl.RunArgs):
    """DQN for Discrete actions: the arguments every agent takes (fe_envs.rl.RunArgs), the
    transformer context's (fe_envs.rl.TransformerArgs), then DQN's."""

    exp_name: str = os.path.basename(__file__)[: -len(".py")]
    """the name of this experiment"""
    checkpoint_every: int = 10_000
    """with --save-model: write `<run_dir>/checkpoint.pt` every this many timesteps (0: only at the end);
    it holds the actions taken, not the replay buffer: `--resume` replays them (the envs' time alone),
    which restores the envs mid-episode and the buffer, so the run goes on as if never stopped"""

    env_id: str = "fe/MsPacmanGoal-v1"
    """a catalog id with Discrete actions"""
    obs_type: Literal["ram", "pixels"] = "ram"
    """fe/MsPacmanGoal only: the 128-byte RAM (MLP) or 4 stacked 84x84 frames (Nature CNN)"""
    n_example_points: int | None = None
    """fe with examples, transformer: example points per reset (a square for Ms. Pac-Man's grid; default:
    the env's for fe (200 on tag), 196 for transformer)"""
    head: Literal["plain", "psi"] = "plain"
    """plain: Q(s, c) from the concatenation; psi: Q(s, a, c) = sum_k psi_{a,k}(s, c) c~_k, c~ = (1, c)"""

    total_timesteps: int = 250_000
    """total timesteps of the experiment"""
    learning_rate: float = 5e-4
    """the learning rate of the optimizer"""
    num_envs: int = 1
    """the number of parallel environments (SyncVectorEnv)"""
    buffer_size: int = 100_000
    """the replay memory buffer size (pixels: two 28 KB frames stacks per entry, ~5.6 GB at 100k)"""
    gamma: float = 0.9
    """the discount factor gamma"""
    tau: float = 0.05
    """the target network update rate: target <- tau * online + (1 - tau) * target (Polyak 0.95)"""
    target_update: Literal["cycle", "gradient-step"] = "cycle"
    """one soft target update per training cycle (the paper's), or one after every gradient step"""
    target: Literal["boltzmann", "max"] = "boltzmann"
    """TD target: sum_a softmax(Q_w(s', a) / temperature) Q_target(s', a) (the paper's), or max_a Q_target"""
    target_weights: Literal["online", "target"] | None = None
    """the Boltzmann target's weights Q_w: the online network's, or the target network's own (the paper's);
    unset: the paper's on fe/MsPacmanGoal-v2, else online (as before the flag)"""
    relabel_goals: int = 40
    """goal envs: relabel every sampled transition with this many training goals (0 or 1: off)"""
    relabel: Literal["goals", "future"] = "goals"
    """goals: K training goals per batch (the paper's); future: HER with --context oracle, each transition
    with its own goal and K - 1 positions she reached on or after its step in its episode"""
    relabel_replacement: bool | None = None
    """draw the K goals with replacement, or without (the paper's); unset: without on
    fe/MsPacmanGoal-v2, else with (as before the flag)"""
    end_on_success: bool | None = None
    """whether a training episode ends on reaching its goal (the paper's do not: a capture or the time limit
    ends them); unset: not on fe/MsPacmanGoal-v2, else it does (as before the flag). Evaluation always does"""
    batch_size: int = 128
    """the batch size of sample from the replay memory"""
    max_grad_norm: float = 10.0
    """the maximum norm for the gradient clipping"""
    loss: Literal["mse", "huber"] = "mse"
    """the TD loss: squared error (the paper's), or Huber (squared below 1, linear above: Nature DQN's,
    Stable-Baselines3's), which bounds the pull of large TD errors"""
    exploration: Literal["epsilon", "boltzmann"] = "epsilon"
    """epsilon-greedy with a linear schedule, or Boltzmann (softmax of Q / temperature, the paper's)"""
    start_e: float = 1.0
    """epsilon-greedy: the starting epsilon for exploration"""
    end_e: float = 0.05
    """epsilon-greedy: the ending epsilon for exploration"""
    exploration_fraction: float = 0.2
    """epsilon-greedy: the fraction of `total-timesteps` it takes from start-e to go end-e"""
    temperature: float = 0.1
    """Boltzmann exploration and the Boltzmann TD target: the temperature"""
    learning_starts: int = 5_000
    """timestep to start learning (actions are uniform until then)"""
    train_frequency: int = 100
    """a training cycle every this many vector steps (the paper's: 2 rollouts of 50 steps)"""
    gradient_steps: int = 40
    """gradient steps per training cycle"""
    hidden_size: int = 256
    """width of the hidden layers after the features (the Nature DQN has one of 512)"""
    n_layers: int = 2
    """number of hidden layers of the state embedding, after the features"""
    late_size: int = 64
    """width of the layers where the context enters (once per (transition, goal) pair)"""
    late_layers: int = 1
    """layers from the one where the context enters to the head: 1 is z = relu(W h(s) + U c) alone; each
    more adds a late_size x late_size layer per (transition, goal) pair, so state and goal mix deeper"""

    eval_every: int = 10_000
    """evaluate on the held-out splits every this many timesteps (0: only at the end); goal envs:
    every goal of every split once, `eval-episodes` envs stepped together"""
    eval_boltzmann_episodes: int | None = None
    """goal envs: also evaluate the Boltzmann policy at --temperature (the paper's evaluation), this many
    episodes per goal (0: greedy only); unset: 3 on fe/MsPacmanGoal-v2, else 0 (as before the flag)"""


def layer_init(layer: nn.Module, std: float = np.sqrt(2), bias_const: float = 0.0) -> nn.Module:
    torch.nn.init.orthogonal_(layer.weight, std)
    if layer.bias is not None:
        torch.nn.init.constant_(layer.bias, bias_const)
    return layer


class Agent(nn.Module):
    """The Q-network: an embedding h(s) of the state alone (Nature CNN for frames, then an MLP), then
    the context entering late: z = relu(W h(s) + U c), and the head on z.

    The state is embedded once per transition and each (transition, context) pair costs only the last
    layer, so relabelling with K goals costs far less than K forward passes. plain: Q(s, ·, c) = V z.
    psi: the head outputs ψ(s, c) of shape (actions, 1 + ctx_dim) and Q(s, a, c) = Σ_k ψ_{a,k}(s, c) c~_k
    with c~ = (1, c): the paper's head, plus a constant feature because the context is standardised (an
    affine image of the raw coefficients). With no context it is plain.
    """

    def __init__(
        self,
        base_space: gym.spaces.Box,
        ctx_dim: int,
        n_actions: int,
        args: Args,
        context_net: rl.ExampleSetTransformer | None = None,
    ) -> None:
        super().__init__()
        self.context_net = context_net  # --context transformer: c from an example set, trained with Q
        self.scale = 1.0 / 255.0 if base_space.dtype == np.uint8 else 1.0
        if len(base_space.shape) == 3:
            self.features = nn.Sequential(
                layer_init(nn.Conv2d(base_space.shape[0], 32, 8, stride=4)), nn.ReLU(),
                layer_init(nn.Conv2d(32, 64, 4, stride=2)), nn.ReLU(),
                layer_init(nn.Conv2d(64, 64, 3, stride=1)), nn.ReLU(),
                nn.Flatten(),
            )  # fmt: skip
        else:
            self.features = nn.Flatten()
        with torch.no_grad():
            width = self.features(torch.zeros(1, *base_space.shape)).shape[1]
        layers = []
        for _ in range(args.n_layers):
            layers += [layer_init(nn.Linear(width, args.hidden_size)), nn.ReLU()]
            width = args.hidden_size
        self.body = nn.Sequential(*layers, layer_init(nn.Linear(width, args.late_size)))
        self.late_ctx = layer_init(nn.Linear(ctx_dim, args.late_size, bias=False)) if ctx_dim else None
        self.psi = args.head == "psi"
        self.n_actions, self.n_features = n_actions, 1 + ctx_dim
        outputs = n_actions * (self.n_features if self.psi else 1)
        self.head = layer_init(nn.Linear(args.late_size, outputs), std=1.0)
        if args.late_layers < 1:
            raise ValueError(f"expected --late-layers >= 1, received {args.late_layers}")
        mixing = [
            m
            for _ in range(args.late_layers - 1)
            for m in (layer_init(nn.Linear(args.late_size, args.late_size)), nn.ReLU())
        ]
        self.late = nn.Sequential(*mixing)

    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        """(B, late_size): the state's part of the last hidden layer, before the context is added."""
        return self.body(self.features(obs.float() * self.scale))

    def q(self, h: torch.Tensor, ctx: torch.Tensor) -> torch.Tensor:
        """Q of embedded states h (B, L) under contexts ctx (B or 1, K, C): (B, K, actions)."""
        z = h[:, None, :] if self.late_ctx is None else h[:, None, :] + self.late_ctx(ctx)
        z = self.late(torch.relu(z))
        if not self.psi:
            return self.head(z)
        # Q_a = Σ_f ψ_{a,f} c~_f with ψ = W z + b, summed in the other order: M_a(c) = Σ_f W_{a,f,:} c~_f
        # once per context, then Q_a = M_a(c)·z + b_a·c~. The same value, without the (B, K, A, F) tensor ψ.
        c = torch.cat([torch.ones_like(ctx[..., :1]), ctx], -1)
        weight = self.head.weight.view(self.n_actions, self.n_features, -1)
        m = torch.einsum("bkf,afl->bkal", c, weight)
        bias = c @ self.head.bias.view(self.n_actions, self.n_features).T
        if len(m) == 1:  # contexts shared by the batch (relabelled goals): one (B, L) @ (L, A) per goal
            return torch.einsum("bkl,kal->bka", z, m[0]) + bias
        return torch.einsum("bkl,bkal->bka", z, m) + bias

    def forward(self, obs: torch.Tensor, ctx: torch.Tensor) -> torch.Tensor:
        """Q(s, ·, c) for one context per state: (B, actions)."""
        return self.q(self.embed(obs), ctx[:, None, :])[:, 0]


def linear_schedule(start_e: float, end_e: float, duration: int, t: int) -> float:
    slope = (end_e - start_e) / duration
    return max(slope * t + start_e, end_e)


def td_loss(
    q_network: Agent, target_network: Agent, data: dict, relabel, args: Args, rng: np.random.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """The mean TD loss (``--loss``) over every (transition, goal) pair of a batch.

    With ``relabel`` (a ``GoalRelabeller``), K goals drawn from the training goals for the whole batch
    replace each transition's own: reward, termination and context are recomputed per pair. Without
    it, each transition's stored reward, termination and context (K = 1). Returns the loss and the
    (B, K) Q-values of the taken actions.
    """
    if "goals" in data:  # HER: each transition's own goals; the oracle's context is the goal's task
        rewards, terminated = relabel.at_goals(data["position"], data["caught"], data["goals"])
        ctx = next_ctx = target_ctx = goals.goal_tasks(data["goals"])
    elif relabel is not None:
        if args.relabel_replacement is False:  # the paper's; unset (None) is with, as before the flag
            drawn = rng.choice(len(relabel), args.relabel_goals, replace=False)
        else:
            drawn = rng.integers(0, len(relabel), args.relabel_goals)
        drawn = torch.as_tensor(drawn, device=data["obs"].device)
        rewards, terminated, ctx = relabel(data["position"], data["caught"], drawn)
        ctx = next_ctx = target_ctx = ctx[None]  # (1, K, C): a goal's context is the same at s and s'
        if q_network.context_net is not None:  # each network's context of each goal's example set
            ex_x, ex_y = (examples[drawn] for examples in relabel.examples)
            ctx = next_ctx = q_network.context_net(ex_x, ex_y)[None]  # trained by this loss
            with torch.no_grad():
                target_ctx = target_network.context_net(ex_x, ex_y)[None]
    else:
        rewards, terminated = data["rewards"][:, None], data["terminated"][:, None]
        ctx, next_ctx = data["ctx"][:, None], data["next_ctx"][:, None]
        target_ctx = next_ctx
    with torch.no_grad():
        next_q = target_network.q(target_network.embed(data["next_obs"]), target_ctx)
        if args.target == "boltzmann":  # the expected value under a Boltzmann policy (--target-weights)
            w = next_q if args.target_weights == "target" else q_network.q(q_network.embed(data["next_obs"]),
                                                                           next_ctx)  # fmt: skip
            # softmax by hand: torch.softmax over a last dim of 5 is 3x slower on CPU
            weights = torch.exp((w - w.amax(-1, keepdim=True)) / args.temperature)
            next_value = (weights * next_q).sum(-1) / weights.sum(-1)
        else:
            next_value = next_q.max(-1).values
        # Truncation is not termination: a time-limited step bootstraps from its final observation's
        # value; only a terminal step (goal reached, caught) does not.
        td_target = rewards + args.gamma * next_value * (1 - terminated)
    q = q_network.q(q_network.embed(data["obs"]), ctx)
    chosen = q.gather(2, data["actions"][:, None, None].expand(-1, q.shape[1], 1)).squeeze(2)
    loss = F.mse_loss if args.loss == "mse" else F.smooth_l1_loss
    return loss(chosen, td_target), chosen


if __name__ == "__main__":
    args = tyro.cli(Args)
    setup = rl.setup_errors_in_one_line()  # a bad flag, id or budget: one line, not a traceback
    device, resumed, start_iteration = rl.load_resumed(args)
    choices = goals.resolve_choices(args)  # unset choices given the env's default; args keep them unset
    if args.obs_type == "pixels" and device.type == "cpu":
        # Measured here: about 8 steps/s on a 2-core CPU, so the paper's 250k steps take about 9 hours.
        print(
            "note: the Nature-CNN DQN on frames runs about 8 env steps/s on CPU (250k steps: about 9 h); "
            "--obs-type ram trains the same task far faster, a GPU runs the frames"
        )
    unit = f"vector step ({args.num_envs} envs)"
    num_iterations = rl.plan_iterations(args.total_timesteps, args.num_envs, unit, start_iteration)
    # A checkpoint holds the actions taken (rl.ActionHistory): a resumed run replays them, which puts
    # the envs and the replay buffer back as they were. One written before that existed holds no actions:
    # the run goes on with new episodes and refills the buffer for learning-starts steps before learning.
    exact = resumed is not None and "actions" in resumed["state_dicts"]
    start_step = start_iteration * args.num_envs
    # The step the envs were last reset from nothing: the run's start, or a resume without actions.
    first_step = (
        start_step - len(resumed["state_dicts"]["actions"]["actions"]) * args.num_envs
        if exact
        else start_step
    )
    learning_starts = first_step + args.learning_starts
    if num_iterations * args.num_envs <= learning_starts:
        where = f"--learning-starts {args.learning_starts}"
        if resumed:  # the replay buffer refills first
            where = f"step {learning_starts}, where learning resumes (step {start_step} + {where})"
        raise ValueError(
            f"--total-timesteps {args.total_timesteps} ({num_iterations * args.num_envs} env steps) is not"
            f" larger than {where}: the Q-network would never be trained"
        )
    run = rl.Run.start(args, device, resumed)  # TensorBoard (a new run, or the resumed one), seeds
    rng, writer = run.rng, run.writer  # rng: replay samples and epsilon draws

    # Goal envs: every goal of every split once per evaluation (None: seeded episodes, eval_envs).
    goal_evals = rl.goal_evaluations(args, run.encoder)
    envs, eval_envs = goals.make_training_envs(choices, run.encoder, goal_evals is None, run.run_dir)
    assert isinstance(envs.single_action_space, gym.spaces.Discrete), (
        "only discrete action space is supported"
    )

    base_space, dims = rl.observation_layout(envs)
    n_actions = int(envs.single_action_space.n)
    # Each training goal's context, computed once (from the env's own example data, or the goal itself),
    # or, --context transformer, each goal's example set, which the networks' transformers read.
    relabel = rl.make_relabeller(
        args, run.encoder, lambda o: rl.split_obs(rl.stack_observations([o]), *dims)[1][0], device
    )
    learned = args.context == "transformer"
    if learned and relabel is None:
        raise ValueError(
            "--context transformer trains the transformer on relabelled goals' example sets: it needs a "
            f"goal env and --relabel-goals > 1; received --env-id {args.env_id}, --relabel-goals "
            f"{args.relabel_goals}"
        )

    def network() -> Agent:
        family = family_of(args.env_id)
        net = rl.ExampleSetTransformer.from_args(args, family.n, family.m) if learned else None
        ctx_dim = args.transformer_context_dim if learned else dims[1]
        return Agent(base_space, ctx_dim, n_actions, args, net).to(device)

    q_network = network()
    optimizer = optim.Adam(q_network.parameters(), lr=args.learning_rate)
    target_network = network()
    target_network.load_state_dict(q_network.state_dict())
    rb = ReplayBuffer(args.buffer_size, base_space, dims[1])

    stateful = {"q_network": q_network, "target_network": target_network, "optimizer": optimizer}
    if exact:
        stateful["actions"] = rl.ActionHistory(envs.action_space, args.seed)
    global_step, env_seed = run.restore(stateful)
    history = stateful.setdefault("actions", rl.ActionHistory(envs.action_space, env_seed))
    next_eval = (global_step // args.eval_every + 1) * args.eval_every if args.eval_every else 0

    def evaluation() -> dict:  # run.evaluate logs it and keeps its time apart from training's
        seed, act = args.seed + rl.EVAL_SEED_OFFSET, greedy(q_network, dims, device)
        if goal_evals is not None:  # both modes: greedy, and the paper's Boltzmann policy
            policy = lambda t, g: greedy(q_network, dims, device, t, g)  # noqa: E731
            result = goals.evaluate_goal_policy(goal_evals, policy, seed, args.temperature,
                                                choices.eval_boltzmann_episodes, global_step)  # fmt: skip
        else:
            result = {name: rl.evaluate(e, seed, act) for name, e in eval_envs.items()}
        return result

    def soft_update_target() -> None:  # Polyak averaging
        for target_param, q_param in zip(target_network.parameters(), q_network.parameters(), strict=True):
            target_param.data.copy_(args.tau * q_param.data + (1.0 - args.tau) * target_param.data)

    # --context transformer: each env's episode's examples, and their contexts under the current weights
    # (computed again when an episode begins or a training cycle changed the weights).
    episode_infos: list[dict] = [{}] * args.num_envs
    episode_contexts: list[torch.Tensor | None] = [None]

    def start_episodes(infos: dict, slots) -> None:
        """Keeps the example sets of the episodes that begin in ``slots`` (a reset's or autoreset's infos)."""
        if learned and len(slots):
            for i, info in zip(slots, rl.vector_reset_infos(infos, slots), strict=True):
                episode_infos[i] = info
            episode_contexts[0] = None

    def acting_context(ctx: np.ndarray) -> torch.Tensor:
        """The context the policy acts on: the observation's, or the transformer's of each episode."""
        if not learned:
            return torch.as_tensor(ctx, device=device)
        if episode_contexts[0] is None:
            with torch.no_grad():
                episode_contexts[0] = rl.contexts_of_infos(q_network.context_net, episode_infos, device)
        return episode_contexts[0]

    def after_step(obs, actions, next_obs, rewards, terminations, truncations, infos) -> None:
        """Keeps what a vector step gives (the loop's own, or a resume's replay): its transitions, in the
        replay buffer, and the example sets of the episodes that begin (a learned context's)."""
        start_episodes(infos, np.flatnonzero(np.logical_or(terminations, truncations)))
        # Under SAME_STEP autoreset `next_obs` already starts the next episode where one ended; the
        # transition's real next observation is infos["final_obs"].
        base, ctx = rl.split_obs(obs, *dims)
        next_base, next_ctx = (np.array(a) for a in rl.split_obs(next_obs, *dims))
        for i in np.flatnonzero(infos.get("_final_obs", [])):
            last = infos["final_obs"][i]
            last = {k: v[None] for k, v in last.items()} if isinstance(last, dict) else np.asarray(last)[None]
            next_base[i], next_ctx[i] = (a[0] for a in rl.split_obs(last, *dims))
        # Only termination is stored as the end of the return; truncations bootstrap (below).
        # What relabelling needs: her position after the step, whether she was caught on it, the goal.
        position, caught, goal = goals.transition_goal_info(infos, args.num_envs)
        ended = np.logical_or(terminations, truncations) if choices.relabel == "future" else None
        rb.add(base, ctx, next_base, next_ctx, actions, rewards, terminations, position, caught, goal=goal,
               ended=ended)  # fmt: skip

    every_env = list(range(args.num_envs))
    if exact:
        print(f"resuming: replaying {len(history):,} vector steps to restore the envs and the replay buffer")
        obs = history.replay(envs, after_step, lambda _obs, infos: start_episodes(infos, every_env))
    else:
        obs, reset_infos = envs.reset(seed=env_seed)
        envs.action_space.seed(env_seed)
        start_episodes(reset_infos, every_env)
    setup.done()
    for iteration in range(start_iteration + 1, num_iterations + 1):
        global_step += args.num_envs
        base, ctx = rl.split_obs(obs, *dims)
        if global_step <= args.learning_starts:
            actions = envs.action_space.sample()
        else:
            with torch.no_grad():
                q_values = q_network(torch.as_tensor(base, device=device), acting_context(ctx))
            if args.exploration == "boltzmann":
                actions = (
                    torch.distributions.Categorical(logits=q_values / args.temperature).sample().cpu().numpy()
                )
            else:
                epsilon = linear_schedule(
                    args.start_e,
                    args.end_e,
                    int(args.exploration_fraction * args.total_timesteps),
                    global_step,
                )
                actions = q_values.argmax(1).cpu().numpy()
                explore = rng.random(args.num_envs) < epsilon
                actions[explore] = envs.action_space.sample()[explore]
                if iteration % 100 == 0:
                    writer.add_scalar("charts/epsilon", epsilon, global_step)

        next_obs, rewards, terminations, truncations, infos = envs.step(actions)

        final = infos.get("final_info", {})
        for i in run.log.record_episodes(writer, infos, global_step):
            if "is_success" in final:
                writer.add_scalar("charts/success", float(final["is_success"][i]), global_step)

        after_step(obs, actions, next_obs, rewards, terminations, truncations, infos)
        history.append(actions)
        obs = next_obs

        # A training cycle: --gradient-steps gradient steps, then one soft target update (the paper's).
        if global_step > learning_starts and iteration % args.train_frequency == 0:
            for _ in range(args.gradient_steps):
                future = args.relabel_goals if choices.relabel == "future" else 0
                data = rb.sample(args.batch_size, rng, device, future)
                loss, chosen = td_loss(q_network, target_network, data, relabel, choices, rng)
                optimizer.zero_grad()
                loss.backward()
                # Clipping goes between backward and step: after step it would change nothing.
                nn.utils.clip_grad_norm_(q_network.parameters(), args.max_grad_norm)
                optimizer.step()
                if args.target_update == "gradient-step":
                    soft_update_target()
            if args.target_update == "cycle":
                soft_update_target()
            episode_contexts[0] = None  # the weights moved
            if iteration % 100 < args.train_frequency:  # about every 100 iterations
                writer.add_scalar("losses/td_loss", loss.item(), global_step)
                writer.add_scalar("losses/q_values", chosen.mean().item(), global_step)
                run.report(global_step, num_iterations * args.num_envs)

        if args.eval_every and global_step >= next_eval and iteration < num_iterations:
            run.evaluate(evaluation, global_step)
            next_eval += args.eval_every
        if iteration == num_iterations:
            final_eval = run.evaluate(evaluation, global_step)
        # Periodically (a step count crossed a multiple of --checkpoint-every) and at the end.
        crossed = args.checkpoint_every and global_step % args.checkpoint_every < args.num_envs
        if args.save_model and (crossed or iteration == num_iterations):
            run.save(global_step, iteration, stateful)

    deviations = {"paper_deviations": goal_evals and goals.paper_deviations(choices)}
    all_envs = [envs, *eval_envs.values(), *(goal_evals or {}).values()]
    run.finish(q_network, global_step, final_eval, all_envs, extra=deviations)
