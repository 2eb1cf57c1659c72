"""The goal-observed view of a goal-reward environment, for goal-relabelling baselines such as HER."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class GoalObservationWrapper(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Shows the agent its goal: ``{"observation", "achieved_goal", "desired_goal"}`` observations.

    The layout Stable-Baselines3's ``HerReplayBuffer`` (and gymnasium-robotics' ``GoalEnv``) expect,
    with ``compute_reward`` computed by the environment's ``relabelled_reward``. A baseline that sees
    the goal is not zero-shot: it is the upper-information reference beside the function encoder,
    which only sees example rewards. For fe/MsPacmanGoal the achieved goal is her scaled position
    (``info["function_sample"]["x"]``) and the desired goal the scaled goal (``info["task"]``).

    Relabelling recomputes rewards only: an episode that ended on a capture or on success for its
    own goal stays ended in the replay buffer, whatever goal it is relabelled with.

    Args:
        env: an environment with ``relabelled_reward(achieved_goal, desired_goal, info)`` on its
            unwrapped env and ``info["function_sample"]["x"]`` and ``info["task"]`` of the same shape.

    Raises:
        ValueError: if the environment has no ``relabelled_reward`` or no 1-D ``task_space``.

    Example:
        >>> import gymnasium as gym
        >>> import fe_envs
        >>> from fe_envs.wrappers.goal import GoalObservationWrapper
        >>> env = GoalObservationWrapper(gym.make("fe/MsPacmanGoal-v1", obs_type="ram", n_example_points=0))
        >>> obs, info = env.reset(seed=0)
        >>> sorted(obs), obs["desired_goal"].tolist() == info["task"].tolist()
        (['achieved_goal', 'desired_goal', 'observation'], True)
        >>> obs, reward, *_, info = env.step(3)
        >>> bool(abs(env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) - reward) < 1e-6)
        True
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ObservationWrapper.__init__(self, env)
        if not callable(getattr(env.unwrapped, "relabelled_reward", None)):
            raise ValueError(
                f"GoalObservationWrapper needs relabelled_reward(achieved_goal, desired_goal, info) on "
                f"the environment; {env.unwrapped} has none"
            )
        task_space = getattr(env.unwrapped, "task_space", None)
        if not isinstance(task_space, spaces.Box) or len(task_space.shape) != 1:
            raise ValueError(f"GoalObservationWrapper needs a 1-D Box task_space, got {task_space!r}")
        self.observation_space = spaces.Dict(
            {"observation": env.observation_space, "achieved_goal": task_space, "desired_goal": task_space}
        )
        self._info: dict[str, Any] = {}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._info = info
        return self.observation(obs), info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._info = info
        return self.observation(obs), reward, terminated, truncated, info

    def observation(self, observation: Any) -> dict[str, Any]:
        return {
            "observation": observation,
            "achieved_goal": np.asarray(self._info["function_sample"]["x"], np.float32).copy(),
            "desired_goal": np.asarray(self._info["task"], np.float32).copy(),
        }

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        """The environment's reward for (achieved, desired) goal pairs; see its ``relabelled_reward``."""
        return self.env.unwrapped.relabelled_reward(achieved_goal, desired_goal, info)
