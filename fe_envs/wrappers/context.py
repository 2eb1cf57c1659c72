"""Baseline context wrappers, so every agent can switch between no context, the truth and the encoder."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from fe_envs.wrappers.function_encoding import FunctionEncodingWrapper
from fe_envs.wrappers.layout import ContextLayout

CONTEXTS = ("none", "fe", "oracle")


class TaskContextWrapper(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """The oracle baseline: appends the true task, ``info["task"]``, to observations.

    For fe/HalfCheetahHiP the true hidden-parameter ratios, for fe/TagPO the one-hot adversary id (the
    paper's "OHE" baseline), for fe/MsPacmanGoal the scaled goal. The task is read from reset's info and
    held for the episode.

    Args:
        env: an environment that reports ``info["task"]`` at reset and declares its space as
            ``env.unwrapped.task_space`` (every fe_envs environment does).
        observation: ``"auto"`` (the default: ``"concat"`` for a 1-D Box, ``"dict"`` otherwise),
            ``"concat"`` (the task appended) or ``"dict"`` (``{"observation": obs, "context": task}``,
            the key FunctionEncodingWrapper uses too).

    Example:
        >>> import gymnasium as gym
        >>> import fe_envs
        >>> from fe_envs.wrappers import TaskContextWrapper
        >>> env = TaskContextWrapper(gym.make("fe/HalfCheetahHiP-v0", n_example_points=0))
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, bool((obs[17:] == info["task"]).all())
        ((31,), True)
    """

    def __init__(self, env: gym.Env, *, observation: str = "auto") -> None:
        gym.utils.RecordConstructorArgs.__init__(self, observation=observation)
        gym.ObservationWrapper.__init__(self, env)
        task_space = getattr(env.unwrapped, "task_space", None)
        if not isinstance(task_space, spaces.Box) or len(task_space.shape) != 1:
            raise ValueError(
                f"the oracle needs env.unwrapped.task_space, a 1-D Box describing info['task']; "
                f"{env.unwrapped} has {task_space!r}"
            )
        self._layout = ContextLayout(env.observation_space, task_space, observation, "TaskContextWrapper")
        self.observation_mode = self._layout.mode
        self.observation_space = self._layout.space
        self._task = np.zeros(task_space.shape, np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if "task" not in info:
            raise ValueError(
                f"the oracle needs info['task'] at reset; {self.env.unwrapped} gave {sorted(info)}"
            )
        task = np.asarray(info["task"], np.float32).reshape(-1)
        if task.shape != self._task.shape:
            raise ValueError(f"info['task'] has shape {task.shape}, expected {self._task.shape}")
        self._task = task
        return self.observation(obs), info

    def observation(self, observation: Any) -> Any:
        return self._layout.combine(observation, self._task)


class NoContextWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """The no-information baseline: observations pass through unchanged (``--context none``)."""

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)


def with_context(env: gym.Env, context: str, *, observation: str = "auto", **fe_kwargs: Any) -> gym.Env:
    """Wraps ``env`` for ``context`` in ``none | fe | oracle``; ``fe_kwargs`` go to FunctionEncodingWrapper.

    ``observation`` (``"auto"``, ``"concat"`` or ``"dict"``) applies to both the encoder and the oracle
    wrapper; as a Dict, either puts its context under ``"context"``.

    Example:
        >>> import gymnasium as gym
        >>> import fe_envs
        >>> from fe_envs.wrappers import with_context
        >>> env = with_context(gym.make("fe/HalfCheetahHiP-v0", n_example_points=0), "oracle")
        >>> env.observation_space.shape
        (31,)
    """
    if context == "none":
        return NoContextWrapper(env)
    if context == "oracle":
        return TaskContextWrapper(env, observation=observation)
    if context == "fe":
        return FunctionEncodingWrapper(env, observation=observation, **fe_kwargs)
    raise ValueError(f"context must be one of {CONTEXTS}, got {context!r}")
