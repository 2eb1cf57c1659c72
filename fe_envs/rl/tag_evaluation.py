"""What the agents need of a runner family (fe/TagPO): every runner of each split played equally often on
fixed, seeded episodes, and the hand-made reference taggers' returns on exactly those episodes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from fe_envs.catalog import family_of
from fe_envs.rl.environments import chosen_splits, make_env, stack_observations


def toward(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Tag's full-strength action (5,) in [0, 1] from ``position`` straight at ``target`` (both (2,))."""
    delta = np.asarray(target, np.float64) - np.asarray(position, np.float64)
    unit = delta / max(float(np.linalg.norm(delta)), 1e-9)
    return np.array([0.0, max(unit[0], 0), max(-unit[0], 0), max(unit[1], 0), max(-unit[1], 0)], np.float32)


def runner_path(env: gym.Env, runner: int, steps: int) -> np.ndarray:
    """The positions (steps, 2) of league runner ``runner`` after each step from the centre: the same in
    every episode, since runners never see the tagger (the env's own league and physics replayed)."""
    from fe_envs.envs.tag_physics import TagGame

    league, game, path = env.unwrapped.league, TagGame(), []
    for _ in range(steps):
        action = league.actions(runner, game.pos[1][None].astype(np.float32))[0]
        game.step(np.zeros(5), action.astype(np.float64))
        path.append(game.pos[1].copy())
    return np.array(path)


REFERENCES = ("stand_still", "region", "pursuer")
"""Tag's reference taggers (fe_envs/assets/tag/README.md): staying at the centre (knows nothing), heading
for the runner's mean position and hovering there (needs its identity), the pursuer that sees it."""


class RunnerEvaluation:
    """Every runner of one tag split, ``rounds`` episodes each, in ``n_envs`` envs stepped together.

    The episodes are fixed: runner ``runners[i]`` in round ``k`` is episode ``e = k * len(runners) + i``,
    reset with ``seed + e`` (which draws its example points) and ``options={"adversary": runners[i]}``,
    so every variant of a seed plays the same episodes whatever ``n_envs``. The reference taggers
    (``REFERENCES``) play the same episodes in ``raw`` (the bare env) and are stored beside the agent's
    results; ``episodes`` keeps the last evaluation's per-episode results, in episode order.

    Args:
        thunk: makes one env of the agent's stack (``make_env``).
        raw: makes the bare env of the split (no wrappers but the time limit), for the references.
        rounds: episodes per runner.
        n_envs: envs stepped together (at most the number of episodes).
    """

    def __init__(
        self, thunk: Callable[[], gym.Env], raw: Callable[[], gym.Env], rounds: int, n_envs: int
    ) -> None:
        if rounds < 1 or n_envs < 1:
            raise ValueError(f"expected rounds >= 1 and n_envs >= 1; received {rounds} and {n_envs}")
        self.raw = raw()
        self.runners = tuple(int(i) for i in self.raw.unwrapped.adversary_ids)
        self.plan = [runner for _ in range(rounds) for runner in self.runners]
        self.envs = [thunk() for _ in range(min(n_envs, len(self.plan)))]
        self.episodes: list[dict[str, Any]] = []
        self._references: dict[int, dict[str, float]] = {}

    def run(self, act: Callable[[Any, list[dict]], np.ndarray], seed: int) -> dict[str, float]:
        """Plays every episode, acting with ``act(batch of observations, the episodes' reset infos)``.

        Returns:
            Over the episodes: the mean and std of the returns and the mean length; each runner's mean
            return (``return/runner_<i>``); and each reference's mean return on the same episodes
            (``reference/<name>``).
        """
        queue = iter(range(len(self.plan)))
        slots: list[list | None] = [None] * len(self.envs)
        obs: list[Any] = [None] * len(self.envs)
        reset_infos: list[dict | None] = [None] * len(self.envs)
        done: dict[int, dict[str, Any]] = {}

        def start(j: int) -> None:
            e = next(queue, None)
            slots[j] = None if e is None else [e, 0.0, 0]
            if e is not None:
                obs[j], reset_infos[j] = self.envs[j].reset(
                    seed=seed + e, options={"adversary": self.plan[e]}
                )

        for j in range(len(self.envs)):
            start(j)
        while active := [j for j in range(len(self.envs)) if slots[j] is not None]:
            actions = act(stack_observations([obs[j] for j in active]), [reset_infos[j] for j in active])
            for action, j in zip(actions, active, strict=True):
                obs[j], reward, terminated, truncated, _ = self.envs[j].step(action)
                slots[j][1] += float(reward)
                slots[j][2] += 1
                if terminated or truncated:
                    e, ret, length = slots[j]
                    done[e] = {"runner": self.plan[e], "seed": seed + e, "return": ret, "length": length}
                    start(j)
        self.episodes = [done[e] for e in range(len(self.plan))]
        returns = np.array([e["return"] for e in self.episodes])
        result = {
            "return": float(returns.mean()),
            "return_std": float(returns.std()),
            "length": float(np.mean([e["length"] for e in self.episodes])),
        }
        for runner in self.runners:
            result[f"return/runner_{runner}"] = float(returns[np.array(self.plan) == runner].mean())
        if seed not in self._references:
            self._references[seed] = self.references(seed)
        return {**result, **{f"reference/{name}": v for name, v in self._references[seed].items()}}

    def references(self, seed: int) -> dict[str, float]:
        """Each reference tagger's mean return over this evaluation's episodes (same runners, same seeds)."""
        steps = self.raw.spec.max_episode_steps
        paths = {runner: runner_path(self.raw, runner, steps) for runner in self.runners}
        totals = dict.fromkeys(REFERENCES, 0.0)
        for e, runner in enumerate(self.plan):
            path = paths[runner]
            acting_from = np.concatenate([np.zeros((1, 2)), path[:-1]])  # where it is when the tagger acts
            region = path.mean(axis=0)
            for name in REFERENCES:
                pos, _ = self.raw.reset(seed=seed + e, options={"adversary": runner})
                for t in range(steps):
                    target = {"region": region, "pursuer": acting_from[t]}.get(name)
                    action = np.zeros(5, np.float32) if target is None else toward(pos, target)
                    pos, reward, terminated, truncated, _ = self.raw.step(action)
                    totals[name] += float(reward)
                    if terminated or truncated:
                        break
        return {name: total / len(self.plan) for name, total in totals.items()}

    def close(self) -> None:
        for env in [*self.envs, self.raw]:
            env.close()


def runner_evaluations(
    args: Any, encoder: Any, action_wrappers: Callable[[gym.Env], gym.Env] | None = None
) -> dict[str, RunnerEvaluation] | None:
    """For the tag family: one ``RunnerEvaluation`` per evaluation split, ``args.eval_rounds`` episodes
    per runner, ``args.eval_episodes`` envs stepped together; None for any other family."""
    family = family_of(args.env_id)
    if family.entry_point != "fe_envs.envs.tag:TagPOEnv":  # every league version
        return None
    out = {}
    for name, (split_id, kwargs) in chosen_splits(args, family.eval_splits).items():
        env_id = split_id or args.env_id
        raw_kwargs = {**kwargs, "n_example_points": 0}
        if args.max_episode_steps is not None:
            raw_kwargs["max_episode_steps"] = args.max_episode_steps
        out[name] = RunnerEvaluation(
            make_env(env_id, args, encoder, kwargs, action_wrappers),
            lambda env_id=env_id, raw_kwargs=raw_kwargs: gym.make(env_id, **raw_kwargs),
            args.eval_rounds,
            args.eval_episodes,
        )
    return out
