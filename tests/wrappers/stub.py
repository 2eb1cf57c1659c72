"""A tiny environment with a known perturbing function, for testing wrappers exactly."""

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class LinearTaskEnv(gym.Env):
    """Perturbing function f(x) = w · x (x in R², y in R¹) with w drawn at every reset.

    Observations are 3 numbers, actions 1; reset info has ``function_data`` (N points) and ``task`` (w);
    every step's info has ``function_sample``, a fresh point of f.
    """

    metadata = {"render_modes": []}

    def __init__(self, n_example_points: int = 64, bad: str | None = None):
        self.observation_space = spaces.Box(-10, 10, (3,), np.float32)
        self.action_space = spaces.Box(-1, 1, (1,), np.float32)
        self.task_space = spaces.Box(-5, 5, (2,), np.float32)
        self.n_example_points = n_example_points
        self.bad = bad
        self.w = np.zeros(2, np.float32)

    def _f(self, x):
        return (x @ self.w)[..., None].astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.w = self.np_random.uniform(-2, 2, 2).astype(np.float32)
        info = {"task": self.w.copy()}
        if self.n_example_points:
            x = self.np_random.uniform(-1, 1, (self.n_example_points, 2)).astype(np.float32)
            y = self._f(x)
            if self.bad == "nan":
                y[3] = np.nan
            if self.bad == "dims":
                x = np.concatenate([x, x], axis=1)
            info["function_data"] = {"x": x, "y": y}
        return self.np_random.uniform(-1, 1, 3).astype(np.float32), info

    def step(self, action):
        x = self.np_random.uniform(-1, 1, 2).astype(np.float32)
        info = {"task": self.w.copy(), "function_sample": {"x": x, "y": self._f(x)}}
        obs = self.np_random.uniform(-1, 1, 3).astype(np.float32)
        return obs, float(x.sum()), False, False, info
