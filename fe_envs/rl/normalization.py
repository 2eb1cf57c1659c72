"""Running normalisation for on-policy agents: observation statistics and the discounted return's scale.

What gymnasium's NormalizeObservation / NormalizeReward wrappers do for cleanrl's PPO, kept beside the
agent instead, so that the statistics save with the model (``RunningMeanStd`` is a module with buffers) and
a resumed run replays its steps through the same code without changing them (``learn=False``).
"""

from __future__ import annotations

import numpy as np
import torch


class RunningMeanStd(torch.nn.Module):
    """Running mean and variance over a stream of batches (the parallel algorithm), in float64 buffers.

    The arithmetic is numpy's on the buffers' values: a vector step's few rows cost microseconds there,
    where the same dozen small torch operations cost a quarter of a millisecond, every step.

    Args:
        shape: the shape of one sample (``()`` for scalars).

    Example:
        >>> rms = RunningMeanStd((2,))
        >>> rms.update(np.array([[0.0, 1.0], [2.0, 3.0]]))
        >>> rms.mean.tolist(), round(rms.count.item())
        ([0.99995..., 1.99990...], 2)
    """

    def __init__(self, shape: tuple[int, ...] = ()) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(shape, dtype=torch.float64))
        self.register_buffer("var", torch.ones(shape, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))

    def update(self, x: np.ndarray) -> None:
        """Takes in a batch ``x`` of shape ``(batch, *shape)``."""
        x = np.asarray(x, np.float64)
        if x.shape[1:] != tuple(self.mean.shape):
            raise ValueError(f"expected a batch of shape (B, *{tuple(self.mean.shape)}), received {x.shape}")
        mean, var, count = (b.cpu().numpy() for b in (self.mean, self.var, self.count))
        batch_mean, batch_var, n = x.mean(0), x.var(0), x.shape[0]
        delta, total = batch_mean - mean, count + n
        new_var = (var * count + batch_var * n + delta**2 * count * n / total) / total
        self.mean.copy_(torch.from_numpy(np.asarray(mean + delta * n / total)))
        self.var.copy_(torch.from_numpy(np.asarray(new_var)))
        self.count.copy_(torch.from_numpy(np.asarray(total)))

    def normalize(self, x: np.ndarray) -> np.ndarray:
        """``x`` standardised by the statistics and clipped to [-10, 10], as float32."""
        mean, var = self.mean.cpu().numpy(), self.var.cpu().numpy()
        return np.clip((np.asarray(x, np.float64) - mean) / np.sqrt(var + 1e-8), -10.0, 10.0).astype(
            np.float32
        )


class ReturnNormalizer:
    """Rewards divided by the running std of the discounted return, per vector env (``--norm-reward``).

    It also keeps which episodes the last step ended (their discounted return starts again), which the
    rollout needs as its ``done`` flags; a resumed run's replay rebuilds both through ``replayed``.

    Args:
        num_envs: sub-envs of the vector env.
        gamma: the discount of the return.
        enabled: False: rewards pass unchanged (the done flags are still kept).
    """

    def __init__(self, num_envs: int, gamma: float, enabled: bool = True) -> None:
        self.gamma, self.enabled = gamma, enabled
        self.rms = RunningMeanStd()
        self.discounted_return = np.zeros(num_envs)
        self.episode_over = np.zeros(num_envs, dtype=bool)

    def step(self, reward: np.ndarray, terminations, truncations, learn: bool = True) -> np.ndarray:
        """The rewards to learn from; with ``learn`` the statistics take the step in and scale them."""
        self.episode_over = np.logical_or(terminations, truncations)
        if self.enabled:
            self.discounted_return = self.discounted_return * self.gamma + reward
            if learn:
                self.rms.update(self.discounted_return)
                reward = np.clip(reward / np.sqrt(self.rms.var.item() + 1e-8), -10.0, 10.0)
            self.discounted_return[self.episode_over] = 0.0
        return reward

    def replayed(self, _obs, _actions, _next_obs, reward, terminations, truncations, _infos) -> None:
        """``step`` as ``fe_envs.rl.ActionHistory.replay`` calls back, leaving the statistics as they are."""
        self.step(reward, terminations, truncations, learn=False)
