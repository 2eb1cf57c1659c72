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
from fe_envs.rl.environments import make_env, stack_observations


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
        from fe_envs.envs.pacman_goals import POSITION_SCALE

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
        # The env's task: the goal scaled, in float32, as info["task"] holds it.
        self.tasks = torch.as_tensor((goals * POSITION_SCALE).astype(np.float32), device=device).double()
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
        from fe_envs.envs.ms_pacman_goal import DEATH_PENALTY, GOAL_BONUS
        from fe_envs.envs.pacman_goals import POSITION_SCALE, SUCCESS_RADIUS, goal_reward

        p = position.double()[:, None, :]  # (B, 1, 2), against (K, 2) goals
        scaled = p * POSITION_SCALE
        task = self.tasks[goal_index]
        # The env stores the dense term as float32 (info["function_sample"]["y"]) and adds the rest.
        dense = goal_reward(scaled[..., 0], scaled[..., 1], task[:, 0], task[:, 1]).float().double()
        caught = caught.bool()[:, None]
        success = ((p - self.goals[goal_index]).abs().amax(-1) <= SUCCESS_RADIUS) & ~caught
        reward = dense + GOAL_BONUS * success + caught * (DEATH_PENALTY + self.capture_steps * dense)
        return reward.float(), (success | caught).float(), self.contexts[goal_index]


class GoalEvaluation:
    """Every goal of one split, one episode each, in ``n_envs`` envs stepped together.

    The env is deterministic given the goal, so one episode per goal (per seed of the agent) measures
    the policy on it; ``episodes`` keeps the last evaluation's per-goal results, in goal order.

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

    def run(self, act: Callable[[Any, list[dict]], np.ndarray], seed: int) -> dict[str, float]:
        """One episode per goal, acting with ``act(batch of observations, the episodes' reset infos)``
        (the infos hold the example data a learned context reads); each env is first reset with
        ``seed + i`` (sticky actions, if any, draw from it).

        Returns:
            The mean and std of the returns, the mean length, the success rate, the mean final
            distance (Chebyshev, pixels) and the share of episodes that ended caught, over the goals;
            and each goal's success and return (``success/goal_<i>``, ``return/goal_<i>``, ``i`` its
            index in the split), so that a study's intervals can resample goals as tag's resample
            runners. ``episodes`` then holds each goal's episode.
        """
        queue = iter(range(len(self.goals)))
        slots: list[list | None] = [None] * len(self.envs)
        obs: list[Any] = [None] * len(self.envs)
        reset_infos: list[dict] = [{}] * len(self.envs)
        done: dict[int, dict[str, Any]] = {}

        def start(j: int, reset_seed: int | None) -> None:
            i = next(queue, None)
            slots[j] = None if i is None else [i, 0.0, 0]
            if i is not None:
                goal = (float(self.goals[i, 0]), float(self.goals[i, 1]))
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
                    i, ret, length = slots[j]
                    done[i] = {
                        "goal": self.goals[i].tolist(), "return": ret, "length": length,
                        "success": bool(info["is_success"]), "distance": float(info["distance"]),
                        "caught": bool(info.get("caught", False)),
                    }  # fmt: skip
                    start(j, None)
        self.episodes = [done[i] for i in range(len(self.goals))]
        returns = np.array([e["return"] for e in self.episodes])
        return {
            "return": float(returns.mean()),
            "return_std": float(returns.std()),
            "length": float(np.mean([e["length"] for e in self.episodes])),
            "success_rate": float(np.mean([e["success"] for e in self.episodes])),
            "final_distance": float(np.mean([e["distance"] for e in self.episodes])),
            "caught_rate": float(np.mean([e["caught"] for e in self.episodes])),
            **{f"success/goal_{i}": float(e["success"]) for i, e in enumerate(self.episodes)},
            **{f"return/goal_{i}": float(e["return"]) for i, e in enumerate(self.episodes)},
        }

    def close(self) -> None:
        for env in self.envs:
            env.close()


def goal_evaluations(args: Any, encoder: Any) -> dict[str, GoalEvaluation] | None:
    """For a goal family: one ``GoalEvaluation`` per evaluation split over ``evaluation_goals``, with
    ``args.eval_episodes`` envs stepped together; None for any other family."""
    goals = evaluation_goals(args.env_id)
    if goals is None:
        return None
    splits = family_of(args.env_id).eval_splits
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
