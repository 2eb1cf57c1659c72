"""The vector version of FunctionEncodingWrapper: all sub-environments encoded in one batched pass."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from fe_envs.wrappers.function_encoding import coefficient_space, concatenated_box, resolve_encoder


class FunctionEncodingVectorWrapper(gym.vector.VectorWrapper):
    """Appends coefficients from each sub-environment's reset ``info["function_data"]`` to its observation.

    Where the per-environment ``FunctionEncodingWrapper`` runs one encoder forward pass per reset, this
    wrapper encodes every sub-environment that reset in a step (all of them at ``reset``) in one batched
    call. It works with either autoreset mode: a sub-environment's new coefficients are taken from the
    step whose info carries its ``function_data`` (masked by ``info["_function_data"]``). For online
    (within-episode) coefficients use the per-environment wrapper inside the vector env.

    Args:
        env: a vector env of fe_envs environments with 1-D Box observations.
        encoder: a ``FunctionEncoder``, a path, or None for the encoder shipped for the env's id.
        normalize: standardise the coefficients with the encoder's training statistics.

    Example:
        >>> import gymnasium as gym, torch
        >>> import fe_envs
        >>> from fe_envs.encoder import FunctionEncoder
        >>> from fe_envs.wrappers.vector import FunctionEncodingVectorWrapper
        >>> _ = torch.manual_seed(0)
        >>> encoder = FunctionEncoder(23, 17, n_basis=8, hidden_size=16, n_layers=1)
        >>> envs = gym.make_vec("fe/HalfCheetahHiP-v0", num_envs=2, n_example_points=20)
        >>> envs = FunctionEncodingVectorWrapper(envs, encoder)
        >>> obs, info = envs.reset(seed=0)
        >>> obs.shape
        (2, 25)
    """

    def __init__(self, env: gym.vector.VectorEnv, encoder: Any = None, *, normalize: bool = True) -> None:
        super().__init__(env)
        base = env.single_observation_space
        if not isinstance(base, spaces.Box) or len(base.shape) != 1:
            raise ValueError(f"FunctionEncodingVectorWrapper needs 1-D Box observations, got {base}")
        self.encoder = resolve_encoder(encoder, env).eval()
        self.normalize = normalize
        c_space = coefficient_space(self.encoder)
        self.single_observation_space = concatenated_box(base, c_space)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._mean = self.encoder.coefficient_mean.detach().cpu().numpy().astype(np.float32)
        self._std = self.encoder.coefficient_std.detach().cpu().numpy().astype(np.float32)
        self._coefficients = np.repeat(self._mean[None], self.num_envs, axis=0)

    @property
    def coefficients(self) -> np.ndarray:
        """The current coefficients of every sub-environment, (num_envs, *coefficient_shape)."""
        return self._coefficients.copy()

    def reset(self, *, seed: Any = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._update(info, required=True)
        return self._observe(obs), info

    def step(self, actions: Any):
        obs, rewards, terminations, truncations, info = self.env.step(actions)
        self._update(info, required=False)
        return self._observe(obs), rewards, terminations, truncations, info

    def _update(self, info: dict[str, Any], required: bool) -> None:
        data = info.get("function_data")
        if data is None:
            if required:
                raise ValueError(
                    "FunctionEncodingVectorWrapper needs info['function_data'] at reset; "
                    f"the sub-environments gave info keys {sorted(info)} (set n_example_points > 0)"
                )
            return
        mask = np.asarray(info.get("_function_data", np.ones(self.num_envs, bool)))
        rows = np.flatnonzero(mask)
        if rows.size:
            # One batched solve for every sub-environment that started an episode.
            x, y = np.asarray(data["x"])[rows], np.asarray(data["y"])[rows]
            self._coefficients[rows] = self.encoder.compute_coefficients(x, y)

    def _observe(self, obs: np.ndarray) -> np.ndarray:
        c = self._coefficients
        if self.normalize:
            c = (c - self._mean) / self._std
        flat = c.reshape(self.num_envs, -1)
        return np.concatenate([obs, flat], axis=1).astype(self.single_observation_space.dtype, copy=False)
