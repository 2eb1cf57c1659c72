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
    held for the episode, or, with ``follow=True``, read again from every step's info (for envs whose
    task changes within an episode: ``task_change_every`` / ``task_change_rate``).

    Args:
        env: an environment that reports ``info["task"]`` at reset and declares its space as
            ``env.unwrapped.task_space`` (every fe_envs environment does).
        observation: ``"auto"`` (the default: ``"concat"`` for a 1-D Box, ``"dict"`` otherwise),
            ``"concat"`` (the task appended) or ``"dict"`` (``{"observation": obs, "context": task}``,
            the key FunctionEncodingWrapper uses too).
        task_scale: ``(mean, std)``, each a number or an array of the task's shape: the task enters the
            observation as ``(task - mean) / std``, standardised like the FE wrapper's coefficients, so
            that a comparison of the two measures information, not input scaling. None: the raw task
            (``info["task"]`` is always raw).
        follow: after each step, take the task from that step's ``info["task"]`` (the task the step ran
            under) instead of holding the reset's.

    Example:
        >>> import gymnasium as gym
        >>> import fe_envs
        >>> from fe_envs.wrappers import TaskContextWrapper
        >>> env = TaskContextWrapper(gym.make("fe/HalfCheetahHiP-v0", n_example_points=0))
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, bool((obs[17:] == info["task"]).all())
        ((31,), True)
    """

    def __init__(
        self,
        env: gym.Env,
        *,
        observation: str = "auto",
        task_scale: tuple[Any, Any] | None = None,
        follow: bool = False,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, observation=observation, task_scale=task_scale, follow=follow
        )
        if not isinstance(follow, bool):
            raise TypeError(f"follow must be True or False; received {follow!r}")
        self.follow = follow
        gym.ObservationWrapper.__init__(self, env)
        task_space = getattr(env.unwrapped, "task_space", None)
        if not isinstance(task_space, spaces.Box) or len(task_space.shape) != 1:
            raise ValueError(
                f"the oracle needs env.unwrapped.task_space, a 1-D Box describing info['task']; "
                f"{env.unwrapped} has {task_space!r}"
            )
        self._mean, self._std = _task_scale(task_scale, task_space.shape)
        if task_scale is not None:
            big = float(np.finfo(np.float32).max)
            task_space = spaces.Box(-big, big, task_space.shape, np.float32)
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
        self._set_task(info["task"])
        return self.observation(obs), info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.follow:
            if "task" not in info:
                raise ValueError(
                    f"follow=True needs info['task'] at every step; {self.env.unwrapped} gave none"
                )
            self._set_task(info["task"])
        return self.observation(obs), reward, terminated, truncated, info

    def _set_task(self, raw: Any) -> None:
        task = np.asarray(raw, np.float32).reshape(-1)
        if task.shape != self._task.shape:
            raise ValueError(f"info['task'] has shape {task.shape}, expected {self._task.shape}")
        self._task = ((task - self._mean) / self._std).astype(np.float32)

    def observation(self, observation: Any) -> Any:
        return self._layout.combine(observation, self._task)


def _task_scale(task_scale: tuple[Any, Any] | None, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    if task_scale is None:
        return np.zeros(shape, np.float32), np.ones(shape, np.float32)
    if not isinstance(task_scale, tuple | list) or len(task_scale) != 2:
        raise ValueError(f"task_scale must be (mean, std); received {task_scale!r}")
    mean, std = (np.broadcast_to(np.asarray(v, np.float64), shape) for v in task_scale)
    if not (np.isfinite(mean).all() and np.isfinite(std).all() and (std > 0).all()):
        raise ValueError(f"task_scale needs a finite mean and a finite std > 0; received {task_scale!r}")
    return mean.astype(np.float32), std.astype(np.float32)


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
