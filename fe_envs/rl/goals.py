"""What the agents need of a goal family (fe/MsPacmanGoal): its goal sets, the step reward and context of
a stored transition for other goals (relabelling), and the every-goal evaluation.

Only Ms. Pac-Man has goals; every function here returns None (or refuses) for other families.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from fe_envs.catalog import family_of
from fe_envs.rl.environments import chosen_splits, make_env, stack_observations


def split_goals(env_id: str, kwargs: Mapping[str, Any]) -> np.ndarray | None:
    """The goals, (G, 2) pixels, that an env of ``env_id`` made with ``kwargs`` draws from; None for a
    family without a goal set (only Ms. Pac-Man has one)."""
    if family_of(env_id).name != "ms_pacman_goal":
        return None
    from fe_envs.envs.pacman_goals import load_goal_set

    # Each step length has its own goal set (v2's 12-frame steps reach farther in 50 steps than v1's).
    sub_steps = kwargs.get("sub_steps", gym.spec(env_id).kwargs.get("sub_steps", 1))
    return load_goal_set(sub_steps).select(kwargs.get("goal_set", "train"))


def evaluation_goals(env_id: str) -> dict[str, np.ndarray] | None:
    """Every goal of every evaluation split of ``env_id`` (split -> (G, 2) pixels), each evaluated once:
    the same goals for every variant, seed and evaluation. None for a family without a goal set."""
    family = family_of(env_id)
    if split_goals(env_id, {}) is None:
        return None
    return {name: split_goals(env_id, kwargs) for name, (_, kwargs) in family.eval_splits.items()}


def step_goal_info(infos: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """``(position (n, 2) pixels, caught (n,))`` after a vector step of a goal env: what relabelling
    stores. Under SAME_STEP autoreset an ended episode's step is in ``final_info`` (``infos`` holds the
    next episode's reset there)."""
    position = np.array(infos["position"], np.float32)
    caught = np.array(infos["caught"], bool)
    final = infos.get("final_info", {})
    for i in np.flatnonzero(infos.get("_final_info", [])):
        position[i], caught[i] = final["position"][i], final["caught"][i]
    return position, caught


class GoalRelabeller:
    """What stored transitions of fe/MsPacmanGoal would have been with other goals: the step's reward,
    its termination (success or capture) and the context the agent would have seen.

    The reward is the env's (``MsPacmanGoalEnv.step``; the tests replay the actions with the other goal
    and compare): with p the position after the step and g the goal, scaled by 1/170,
    r = -|p - g|_1 + 1[success] - 1[caught] (1 + capture_steps |p - g|_1), success = Chebyshev distance
    <= 6 px and not caught. A goal's context depends on the goal alone, so it is computed once per goal
    (``from_env``: the function-encoder coefficients of the env's own example data, or the oracle's
    scaled goal) and looked up. A learned context (``--context transformer``) is a function of the
    goal's example set instead, which ``examples`` keeps for the agent's network to read.

    Args:
        goals: (G, 2) goals in pixels.
        contexts: (G, C) the context of each goal (C = 0 for no context).
        capture_steps: the env's ``capture_steps``.
        device: where the returned tensors live.
        examples: None, or each goal's example set from a reset: x (G, e, n), y (G, e, m).
    """

    def __init__(
        self,
        goals: np.ndarray,
        contexts: np.ndarray,
        capture_steps: int,
        device: torch.device,
        examples: tuple[np.ndarray, np.ndarray] | None = None,
    ):
        if goals.ndim != 2 or goals.shape[1] != 2 or len(contexts) != len(goals):
            raise ValueError(
                f"expected goals (G, 2) and contexts (G, C); received {goals.shape} and {contexts.shape}"
            )
        if examples is not None and not (len(examples[0]) == len(examples[1]) == len(goals)):
            raise ValueError(
                f"expected one example set per goal ({len(goals)}); received {[len(e) for e in examples]}"
            )
        self.examples = (
            None
            if examples is None
            else tuple(torch.as_tensor(e, dtype=torch.float32, device=device) for e in examples)
        )
        self.goals = torch.as_tensor(goals, dtype=torch.float64, device=device)
        self.tasks = goal_tasks(self.goals).double()
        self.contexts = torch.as_tensor(contexts, dtype=torch.float32, device=device)
        self.capture_steps = capture_steps

    @classmethod
    def from_env(
        cls, env: gym.Env, goals: np.ndarray, context_of: Callable[[Any], np.ndarray], device: torch.device
    ) -> GoalRelabeller:
        """Resets ``env`` (the agent's wrapper stack) once per goal and reads each goal's context from the
        first observation with ``context_of(obs) -> (C,)``, and its example set from the reset's info
        where it has one (``function_data``); the env is closed afterwards."""
        from fe_envs.rl.learned_context import examples_of

        contexts, examples = [], []
        for goal in goals:
            obs, info = env.reset(options={"goal": (float(goal[0]), float(goal[1]))})
            contexts.append(np.asarray(context_of(obs), np.float32))
            if "function_data" in info:
                examples.append(examples_of(info))
        capture_steps = int(env.unwrapped.capture_steps)
        env.close()
        sets = (np.stack([x for x, _ in examples]), np.stack([y for _, y in examples])) if examples else None
        return cls(np.asarray(goals, np.float64), np.stack(contexts), capture_steps, device, sets)

    def __len__(self) -> int:
        return len(self.goals)

    def __call__(
        self, position: torch.Tensor, caught: torch.Tensor, goal_index: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Every (transition, goal) pair of a batch.

        Args:
            position: (B, 2) pixels after each step.
            caught: (B,) whether she was caught on it.
            goal_index: (K,) indices into ``goals``.

        Returns:
            ``(reward (B, K), terminated (B, K), context (K, C))``, float32.
        """
        rewards, terminated = self.at_goals(position, caught, self.goals[goal_index], self.tasks[goal_index])
        return rewards, terminated, self.contexts[goal_index]

    def at_goals(
        self,
        position: torch.Tensor,
        caught: torch.Tensor,
        goals: torch.Tensor,
        tasks: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(reward (B, K), terminated (B, K))`` of each transition for goals (K, 2) shared by the batch
        or (B, K, 2) of its own (HER's future goals), in pixels; ``tasks``: their scaled float32 form
        where known (``goal_tasks``)."""
        from fe_envs.envs.ms_pacman_goal import DEATH_PENALTY, GOAL_BONUS
        from fe_envs.envs.pacman_goals import POSITION_SCALE, SUCCESS_RADIUS, goal_reward

        goals = goals.double()
        task = goal_tasks(goals).double() if tasks is None else tasks
        p = position.double()[:, None, :]  # (B, 1, 2), against (K, 2) or (B, K, 2) goals
        scaled = p * POSITION_SCALE
        # The env stores the dense term as float32 (info["function_sample"]["y"]) and adds the rest.
        dense = goal_reward(scaled[..., 0], scaled[..., 1], task[..., 0], task[..., 1]).float().double()
        caught = caught.bool()[:, None]
        success = ((p - goals).abs().amax(-1) <= SUCCESS_RADIUS) & ~caught
        reward = dense + GOAL_BONUS * success + caught * (DEATH_PENALTY + self.capture_steps * dense)
        return reward.float(), (success | caught).float()


def goal_tasks(goals: torch.Tensor) -> torch.Tensor:
    """The env's task of goals in pixels: scaled, in float32, as ``info["task"]`` holds it (and the
    oracle's context)."""
    from fe_envs.envs.pacman_goals import POSITION_SCALE

    return (goals.double() * POSITION_SCALE).float()


class GoalEvaluation:
    """Every goal of one split, ``episodes`` episodes each, in ``n_envs`` envs stepped together.

    The env is deterministic given the goal, so one episode per goal (per seed of the agent) measures
    a greedy policy on it; a sampled policy (the paper's Boltzmann evaluation) plays each goal several
    times. ``episodes`` keeps the last evaluation's episodes, goal by goal (each goal's repeats together).

    Args:
        thunk: makes one env (``make_env``).
        goals: (G, 2) the goals in pixels.
        n_envs: envs stepped together (at most G).
    """

    def __init__(self, thunk: Callable[[], gym.Env], goals: np.ndarray, n_envs: int) -> None:
        if len(goals) == 0 or n_envs < 1:
            raise ValueError(f"expected goals and n_envs >= 1; received {len(goals)} goals, n_envs {n_envs}")
        self.goals = np.asarray(goals, np.float64)
        self.envs = [thunk() for _ in range(min(n_envs, len(goals)))]
        self.episodes: list[dict[str, Any]] = []

    def run(
        self, act: Callable[[Any, list[dict]], np.ndarray], seed: int, episodes: int = 1
    ) -> dict[str, float]:
        """``episodes`` episodes per goal, acting with ``act(batch of observations, the episodes' reset
        infos)`` (the infos hold the example data a learned context reads); each env is first reset with
        ``seed + i`` (sticky actions, if any, draw from it).

        Returns:
            The mean and std of the returns, the mean length, the success rate, the mean final
            distance (Chebyshev, pixels) and the share of episodes that ended caught, over the
            episodes; and each goal's success and return, averaged over its episodes
            (``success/goal_<i>``, ``return/goal_<i>``, ``i`` its index in the split), so that a study's
            intervals can resample goals as tag's resample runners. ``episodes`` then holds them.
        """
        if episodes < 1:
            raise ValueError(f"expected episodes >= 1 per goal; received {episodes}")
        queue = iter([(i, r) for i in range(len(self.goals)) for r in range(episodes)])
        slots: list[list | None] = [None] * len(self.envs)
        obs: list[Any] = [None] * len(self.envs)
        reset_infos: list[dict] = [{}] * len(self.envs)
        done: dict[tuple[int, int], dict[str, Any]] = {}

        def start(j: int, reset_seed: int | None) -> None:
            key = next(queue, None)
            slots[j] = None if key is None else [key, 0.0, 0]
            if key is not None:
                goal = (float(self.goals[key[0], 0]), float(self.goals[key[0], 1]))
                obs[j], reset_infos[j] = self.envs[j].reset(seed=reset_seed, options={"goal": goal})

        for j in range(len(self.envs)):
            start(j, seed + j)
        while active := [j for j in range(len(self.envs)) if slots[j] is not None]:
            actions = act(stack_observations([obs[j] for j in active]), [reset_infos[j] for j in active])
            for action, j in zip(actions, active, strict=True):
                obs[j], reward, terminated, truncated, info = self.envs[j].step(int(action))
                slots[j][1] += float(reward)
                slots[j][2] += 1
                if terminated or truncated:
                    (i, r), ret, length = slots[j]
                    done[i, r] = {
                        "goal": self.goals[i].tolist(), "return": ret, "length": length,
                        "success": bool(info["is_success"]), "distance": float(info["distance"]),
                        "caught": bool(info.get("caught", False)),
                    }  # fmt: skip
                    start(j, None)
        self.episodes = [done[key] for key in sorted(done)]
        per_goal = [self.episodes[i * episodes : (i + 1) * episodes] for i in range(len(self.goals))]
        returns = np.array([e["return"] for e in self.episodes])
        return {
            "return": float(returns.mean()),
            "return_std": float(returns.std()),
            "length": float(np.mean([e["length"] for e in self.episodes])),
            "success_rate": float(np.mean([e["success"] for e in self.episodes])),
            "final_distance": float(np.mean([e["distance"] for e in self.episodes])),
            "caught_rate": float(np.mean([e["caught"] for e in self.episodes])),
            **{
                f"success/goal_{i}": float(np.mean([e["success"] for e in g])) for i, g in enumerate(per_goal)
            },
            **{f"return/goal_{i}": float(np.mean([e["return"] for e in g])) for i, g in enumerate(per_goal)},
        }

    def close(self) -> None:
        for env in self.envs:
            env.close()


BOLTZMANN_SUFFIX = "_boltzmann"
"""A split's Boltzmann-sampled evaluation is recorded as ``<split>_boltzmann`` beside the split's own key,
which keeps its meaning from before the sampled mode existed: greedy actions, one episode per goal."""


def q_policy(
    q_network: torch.nn.Module,
    dims: tuple[int, int],
    device: torch.device,
    temperature: float | None = None,
    rng: np.random.Generator | None = None,
) -> Callable[..., np.ndarray]:
    """A Q-network's policy on a batch of observations (and, for a learned context, the episodes' reset
    infos): greedy (``temperature`` None), or actions drawn from softmax(Q / temperature) with ``rng``
    (the paper's Boltzmann policy, which it trains and evaluates with)."""
    from fe_envs.rl.environments import split_obs
    from fe_envs.rl.learned_context import contexts_of_infos

    if temperature is not None and (temperature <= 0 or rng is None):
        raise ValueError(f"expected a temperature > 0 and an rng; received {temperature!r} and {rng!r}")

    def act(obs, reset_infos: list[dict] | None = None) -> np.ndarray:
        base, ctx = split_obs(obs, *dims)
        with torch.no_grad():
            ctx = torch.as_tensor(ctx, device=device)
            if q_network.context_net is not None:
                ctx = contexts_of_infos(q_network.context_net, reset_infos, device)
            q = q_network(torch.as_tensor(base, device=device), ctx)
        if temperature is None:
            return q.argmax(1).cpu().numpy()
        return boltzmann_actions(q, temperature, rng)

    return act


def boltzmann_actions(q: torch.Tensor, temperature: float, rng: np.random.Generator) -> np.ndarray:
    """One action per row of Q-values (n, A), drawn from softmax(Q / temperature) with ``rng``."""
    logits = q.double().cpu().numpy() / temperature
    p = np.exp(logits - logits.max(1, keepdims=True))
    cumulative = np.cumsum(p / p.sum(1, keepdims=True), 1)
    u = rng.random((len(p), 1))
    return np.minimum((cumulative < u).sum(1), p.shape[1] - 1)


def evaluate_goal_policy(
    evaluations: Mapping[str, GoalEvaluation],
    policy: Callable[..., Callable[..., np.ndarray]],
    seed: int,
    temperature: float,
    episodes: int,
    step: int,
) -> dict[str, dict[str, float]]:
    """Both evaluation modes on every goal of every split: greedy, one episode per goal, under the split's
    name; and, for ``episodes`` > 0, the Boltzmann policy at ``temperature``, ``episodes`` episodes per
    goal, under ``<split>_boltzmann``. ``policy(temperature, rng)`` gives the acting function; the draws
    come from a generator of (``seed``, ``step``), so a resumed run evaluates as the whole one did."""
    result = {name: evaluation.run(policy(None, None), seed) for name, evaluation in evaluations.items()}
    if episodes > 0:
        rng = np.random.default_rng([seed, step])
        for name, evaluation in evaluations.items():
            result[name + BOLTZMANN_SUFFIX] = evaluation.run(policy(temperature, rng), seed, episodes)
    return result


def goal_evaluations(args: Any, encoder: Any) -> dict[str, GoalEvaluation] | None:
    """For a goal family: one ``GoalEvaluation`` per evaluation split over ``evaluation_goals``, with
    ``args.eval_episodes`` envs stepped together; None for any other family."""
    goals = evaluation_goals(args.env_id)
    if goals is None:
        return None
    splits = chosen_splits(args, family_of(args.env_id).eval_splits)
    return {
        name: GoalEvaluation(make_env(split_id or args.env_id, args, encoder, kwargs), goals[name],
                             args.eval_episodes)
        for name, (split_id, kwargs) in splits.items()
    }  # fmt: skip


def make_relabeller(
    args: Any, encoder: Any, context_of: Callable[[Any], np.ndarray], device: torch.device
) -> GoalRelabeller | None:
    """The ``GoalRelabeller`` over the training goals of ``args.env_id`` for ``--relabel-goals`` K > 1
    (None for K <= 1), with each goal's context read from a fresh env of the agent's wrapper stack.

    Raises:
        ValueError: for a family without goals, or ``--context-source online`` (its context changes
            within an episode, so it is no function of the goal).
    """
    if args.relabel_goals <= 1:
        return None
    family = family_of(args.env_id)
    goals = split_goals(args.env_id, family.train_kwargs)
    if goals is None:
        raise ValueError(
            f"--relabel-goals {args.relabel_goals} needs a goal env (fe/MsPacmanGoal-*); received "
            f"--env-id {args.env_id}: pass --relabel-goals 0"
        )
    if args.context == "fe" and args.context_source != "examples":
        raise ValueError(
            "--relabel-goals needs each goal's context, which --context-source online does not give "
            f"(it changes within the episode); received --context-source {args.context_source}"
        )
    env = make_env(args.env_id, args, encoder, family.train_kwargs)()
    return GoalRelabeller.from_env(env, goals, context_of, device)


class ReplayBuffer:
    """Transitions in preallocated arrays; base observations keep their dtype (uint8 RAM and frames).

    For relabelling, each transition also keeps Ms. Pac-Man's position after the step (pixels), whether
    she was caught on it and its episode's goal: with a goal, they give the step's reward and
    termination. Given each step's episode ends (``add(..., ended=)``), it also counts the transitions
    after each one in its episode, which HER's future goals are drawn from (``future_goals``).
    """

    NAMES = ("obs", "ctx", "next_obs", "next_ctx", "actions", "rewards", "terminated", "position", "caught")

    def __init__(self, size: int, base_space: gym.spaces.Box, ctx_dim: int) -> None:
        self.size, self.pos, self.full = size, 0, False
        self.obs = np.zeros((size, *base_space.shape), base_space.dtype)
        self.next_obs = np.zeros_like(self.obs)
        self.ctx = np.zeros((size, ctx_dim), np.float32)
        self.next_ctx = np.zeros_like(self.ctx)
        self.actions = np.zeros(size, np.int64)
        self.rewards = np.zeros(size, np.float32)
        self.terminated = np.zeros(size, np.float32)
        self.position = np.zeros((size, 2), np.float32)
        self.caught = np.zeros(size, np.float32)
        self.goal = np.zeros((size, 2), np.float32)
        self.later = np.zeros(size, np.int64)  # transitions after this one in its episode, so far
        self._open: list[list[int]] = []  # each env's rows of its running episode
        self.stride = 1  # rows per vector step: an env's next step is this many rows on (mod size)

    def add(self, *values, goal: np.ndarray | None = None, ended: np.ndarray | None = None) -> None:
        """One row of each array in ``NAMES`` order, for every sub-env (position and caught: zeros
        where the env has no goal); ``goal`` (n, 2) each episode's goal, ``ended`` (n,) whether the
        step ended its episode (termination or truncation)."""
        n = len(values[0])
        if ended is not None and not self._open:
            self._open, self.stride = [[] for _ in range(n)], n
        for i in range(n):
            for name, value in zip(self.NAMES, values, strict=True):
                getattr(self, name)[self.pos] = value[i]
            self.goal[self.pos] = 0.0 if goal is None else goal[i]
            if ended is not None:
                rows = self._open[i]
                self.later[rows] += 1
                self.later[self.pos] = 0
                rows.append(self.pos)
                if ended[i]:
                    self._open[i] = []
            self.pos = (self.pos + 1) % self.size
            self.full = self.full or self.pos == 0

    def sample(
        self, batch_size: int, rng: np.random.Generator, device: torch.device, future: int = 0
    ) -> dict[str, torch.Tensor]:
        """A batch of ``NAMES`` (and ``goal``); with ``future`` k > 0 also ``goals`` (batch, k, 2): the
        episode's own goal, then k - 1 of ``future_goals``."""
        idx = rng.integers(0, self.size if self.full else self.pos, size=batch_size)
        batch = {name: torch.as_tensor(getattr(self, name)[idx], device=device) for name in self.NAMES}
        batch["goal"] = torch.as_tensor(self.goal[idx], device=device)
        if future:
            goals = np.concatenate([self.goal[idx, None], self.future_goals(idx, future - 1, rng)], 1)
            batch["goals"] = torch.as_tensor(goals, device=device)
        return batch

    def future_goals(self, idx: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
        """HER's "future" strategy: for each row, k positions she reached on its own step or a later one
        of its episode, each step equally likely: (len(idx), k, 2) pixels."""
        ahead = (rng.random((len(idx), k)) * (self.later[idx, None] + 1)).astype(np.int64)
        return self.position[(idx[:, None] + self.stride * ahead) % self.size]


def transition_goal_info(infos: dict[str, Any], n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(position (n, 2), caught (n,), goal (n, 2))`` of a vector step's transitions: what relabelling
    stores; zeros for a family without goals."""
    if "caught" not in infos:
        return np.zeros((n, 2), np.float32), np.zeros(n, bool), np.zeros((n, 2), np.float32)
    position, caught = step_goal_info(infos)
    goal = np.array(infos["goal"], np.float32)
    final = infos.get("final_info", {})
    for i in np.flatnonzero(infos.get("_final_info", [])):
        goal[i] = final["goal"][i]
    return position, caught, goal


# The paper's DQN for Ms. Pac-Man (as its code has it), where agents/dqn.py
# has a flag for it; the loop's shape (cycles, gradient steps, batch, γ, τ, lr) is dqn.py's default.
PAPER_DQN = {
    "exploration": "boltzmann",
    "temperature": 0.1,
    "target": "boltzmann",
    "target_weights": "target",
    "relabel": "goals",
    "relabel_goals": 40,
    "relabel_replacement": False,
    "buffer_size": 1_000_000,
    "learning_starts": 0,
    "end_on_success": False,
    "loss": "mse",
    "max_grad_norm": None,
    "eval_boltzmann_episodes": "> 0 (the paper's evaluation samples at the temperature)",
}
# What an unset (None) choice of dqn.py means: the paper's at its time scale (fe/MsPacmanGoal-v2), and
# everywhere else what dqn.py did before the flag existed, so earlier runs and checkpoints stay as they were.
CHOICES_BEFORE = {
    "target_weights": "online",
    "relabel_replacement": True,
    "end_on_success": True,
    "eval_boltzmann_episodes": 0,
}
CHOICES_V2 = {
    "target_weights": "target",
    "relabel_replacement": False,
    "end_on_success": False,
    "eval_boltzmann_episodes": 3,
}


def at_paper_time_scale(env_id: str) -> bool:
    """Whether ``env_id`` is Ms. Pac-Man at the paper's 12-frame agent step (fe/MsPacmanGoal-v2)."""
    return family_of(env_id).name == "ms_pacman_goal" and gym.spec(env_id).kwargs.get("sub_steps", 1) == 3


def resolve_choices(args: Any) -> Any:
    """A copy of dqn.py's ``args`` with each unset (None) choice of ``CHOICES_BEFORE`` given the env's
    default: the paper's on fe/MsPacmanGoal-v2, the earlier behaviour elsewhere. The run's own ``args``
    keep the None, so that its checkpoint resumes under either."""
    import dataclasses

    paper = at_paper_time_scale(args.env_id)
    unset = CHOICES_V2 if paper else CHOICES_BEFORE
    resolved = dataclasses.replace(args, **{n: v for n, v in unset.items() if getattr(args, n) is None})
    train_goals = split_goals(args.env_id, {})
    if not resolved.end_on_success and train_goals is None:
        raise ValueError(f"--no-end-on-success needs a goal env (fe/MsPacmanGoal-*); received {args.env_id}")
    distinct = train_goals is not None and not resolved.relabel_replacement
    if distinct and resolved.relabel_goals > len(train_goals):
        raise ValueError(
            f"--no-relabel-replacement draws --relabel-goals {resolved.relabel_goals} distinct training"
            f" goals; {args.env_id} has {len(train_goals)}"
        )
    if resolved.relabel == "future" and (resolved.context != "oracle" or resolved.relabel_goals < 2):
        raise ValueError(
            "--relabel future (HER) gives the agent the goal itself and relabels with K - 1 future goals: it "
            f"needs --context oracle and --relabel-goals >= 2; received --context {resolved.context}, "
            f"--relabel-goals {resolved.relabel_goals}"
        )
    return resolved


def paper_deviations(args: Any) -> dict[str, dict[str, Any]]:
    """Each choice of the resolved ``args`` that differs from the paper's DQN: name -> ours, the paper's."""
    ours = {name: getattr(args, name) for name in PAPER_DQN}
    deviations = {n: {"ours": v, "paper": PAPER_DQN[n]} for n, v in ours.items() if v != PAPER_DQN[n]}
    if args.eval_boltzmann_episodes:
        deviations.pop("eval_boltzmann_episodes")
    if args.learning_starts < args.train_frequency * args.num_envs:  # learning from the first cycle
        deviations.pop("learning_starts", None)
    return deviations


def boltzmann_episodes(args: Any) -> int:
    """``args.eval_boltzmann_episodes``, unset (None): 3 on fe/MsPacmanGoal-v2 (the paper's evaluation
    beside greedy), 0 elsewhere (greedy only, as before the flag)."""
    if args.eval_boltzmann_episodes is not None:
        return args.eval_boltzmann_episodes
    return CHOICES_V2["eval_boltzmann_episodes"] if at_paper_time_scale(args.env_id) else 0


def make_training_envs(args: Any, encoder: Any, with_eval: bool, run_dir: str | None):
    """``fe_envs.rl.make_run_envs``, with the training envs' episodes ending on success only where the
    resolved ``args.end_on_success`` says (the paper's do not; evaluation episodes always do)."""
    import os

    from fe_envs.rl.environments import make_run_envs, make_vec

    if args.end_on_success:
        return make_run_envs(args, encoder, with_eval=with_eval, run_dir=run_dir)
    video_dir = os.path.join(run_dir, "videos") if args.capture_video and run_dir else None
    kwargs = {**family_of(args.env_id).train_kwargs, "end_on_success": False}
    return make_vec(args.env_id, args.num_envs, args, encoder, kwargs, video_dir=video_dir), {}
