"""What function a wrapper encodes: how to read (x, y) pairs from an environment's transitions."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

Reader = Callable[[np.ndarray, np.ndarray, np.ndarray, float, dict[str, Any]], np.ndarray]


@dataclass(frozen=True)
class FunctionSpec:
    """Reads one sample (x, y) of the perturbing function from a transition.

    Both readers are called as ``read(obs, action, next_obs, reward, info)`` after every step.

    Args:
        x: returns the function's input, shape (n,).
        y: returns the function's output there, shape (m,).
        input_dim: n.
        output_dim: m.
        name: a short description for error messages.
    """

    x: Reader
    y: Reader
    input_dim: int
    output_dim: int
    name: str = "custom"

    def __call__(self, obs: Any, action: Any, next_obs: Any, reward: float, info: dict[str, Any]):
        """The sample (x, y) of this transition, as float32 arrays."""
        return (
            np.asarray(self.x(obs, action, next_obs, reward, info), dtype=np.float32).reshape(self.input_dim),
            np.asarray(self.y(obs, action, next_obs, reward, info), dtype=np.float32).reshape(
                self.output_dim
            ),
        )

    # The built-in readers are module-level functions, not lambdas, so wrapped envs pickle.

    @classmethod
    def from_info(cls, input_dim: int, output_dim: int) -> FunctionSpec:
        """The sample an fe_envs environment puts in ``info["function_sample"]``."""
        return cls(
            x=_sample_x,
            y=_sample_y,
            input_dim=input_dim,
            output_dim=output_dim,
            name='info["function_sample"]',
        )

    @classmethod
    def transition(cls, obs_dim: int, action_dim: int) -> FunctionSpec:
        """The transition function, x = (obs, action), y = next_obs − obs (fe/HalfCheetahHiP's layout)."""
        return cls(
            x=_obs_action,
            y=_delta_obs,
            input_dim=obs_dim + action_dim,
            output_dim=obs_dim,
            name="transition (obs, action) -> next_obs - obs",
        )

    @classmethod
    def reward(cls, obs_dim: int, action_dim: int = 0) -> FunctionSpec:
        """The reward function, x = (obs, action) (or obs alone with ``action_dim=0``), y = reward."""
        return cls(
            x=_obs_action if action_dim else _obs,
            y=_reward,
            input_dim=obs_dim + action_dim,
            output_dim=1,
            name="reward",
        )


def _sample_x(obs: Any, action: Any, next_obs: Any, reward: float, info: dict[str, Any]) -> np.ndarray:
    return info["function_sample"]["x"]


def _sample_y(obs: Any, action: Any, next_obs: Any, reward: float, info: dict[str, Any]) -> np.ndarray:
    return info["function_sample"]["y"]


def _obs_action(obs: Any, action: Any, next_obs: Any, reward: float, info: dict[str, Any]) -> np.ndarray:
    return np.concatenate([np.ravel(obs), np.ravel(action)])


def _obs(obs: Any, action: Any, next_obs: Any, reward: float, info: dict[str, Any]) -> np.ndarray:
    return np.ravel(obs)


def _delta_obs(obs: Any, action: Any, next_obs: Any, reward: float, info: dict[str, Any]) -> np.ndarray:
    return np.ravel(next_obs) - np.ravel(obs)


def _reward(obs: Any, action: Any, next_obs: Any, reward: float, info: dict[str, Any]) -> np.ndarray:
    return np.array([reward])
