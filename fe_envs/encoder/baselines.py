"""Baselines that cannot use example data: a plain MLP regressor over all functions of a family.

The comparison the paper makes: an MLP trained on the pooled data of every function learns the family's
mean function, so its error is what knowing nothing about the current function costs.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from fe_envs.encoder.model import mlp


class MLPRegressor(torch.nn.Module):
    """An MLP f̂(x) on standardised inputs and scaled outputs, the statistics kept as buffers.

    Args:
        input_dim: n.
        output_dim: m.
        hidden_size: width of the hidden layers.
        n_layers: number of hidden layers.
        activation: as for ``FunctionEncoder``.
    """

    def __init__(
        self,
        input_dim: int,
        output_dim: int,
        *,
        hidden_size: int = 256,
        n_layers: int = 4,
        activation: str = "relu",
    ) -> None:
        super().__init__()
        self.net = mlp(input_dim, output_dim, hidden_size, n_layers, activation)
        self.register_buffer("x_mean", torch.zeros(input_dim))
        self.register_buffer("x_std", torch.ones(input_dim))
        self.register_buffer("y_scale", torch.ones(output_dim))

    def forward(self, xs: torch.Tensor) -> torch.Tensor:
        """Predictions in the data's units at raw inputs (…, n)."""
        return self.net((xs - self.x_mean) / self.x_std) * self.y_scale

    def fit(
        self,
        xs: Any,
        ys: Any,
        *,
        n_steps: int = 1000,
        functions_per_step: int = 10,
        points_per_function: int | None = None,
        lr: float = 1e-3,
        clip_grad_norm: float | None = 1.0,
        seed: int = 0,
        progress: bool = True,
    ) -> list[float]:
        """Regression on xs (F, D, n) → ys (F, D, m), batches drawn like ``FunctionEncoder.fit``'s."""
        from fe_envs.encoder.training import check_steps

        check_steps(n_steps)
        xs_t = torch.as_tensor(np.asarray(xs), dtype=torch.float32)
        ys_t = torch.as_tensor(np.asarray(ys), dtype=torch.float32)
        flat_x, flat_y = xs_t.reshape(-1, xs_t.shape[-1]), ys_t.reshape(-1, ys_t.shape[-1])
        x_std, y_std = flat_x.std(0, correction=0), flat_y.std(0, correction=0)
        self.x_mean.copy_(flat_x.mean(0))
        self.x_std.copy_(torch.where(x_std > 1e-8, x_std, torch.ones_like(x_std)))
        self.y_scale.copy_(torch.where(y_std > 1e-8, y_std, torch.ones_like(y_std)))
        generator = torch.Generator().manual_seed(seed)
        optimizer = torch.optim.Adam(self.parameters(), lr=lr)
        d = xs_t.shape[1]
        points = d if points_per_function is None else min(points_per_function, d)
        history = []
        for _ in tqdm(range(n_steps), desc="fitting MLP", disable=not progress, leave=False):
            functions = torch.randperm(xs_t.shape[0], generator=generator)[:functions_per_step]
            index = torch.randperm(d, generator=generator)[:points]
            x, y = xs_t[functions][:, index], ys_t[functions][:, index]
            loss = torch.mean((self(x) / self.y_scale - y / self.y_scale) ** 2)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if clip_grad_norm is not None:
                torch.nn.utils.clip_grad_norm_(self.parameters(), clip_grad_norm)
            optimizer.step()
            history.append(loss.item())
        return history

    @torch.no_grad()
    def evaluate(self, xs: Any, ys: Any) -> dict[str, float]:
        """MSE on xs (F, D, n), ys (F, D, m), normalised (``mse``) and raw (``mse_raw``)."""
        xs_t = torch.as_tensor(np.asarray(xs), dtype=torch.float32)
        ys_t = torch.as_tensor(np.asarray(ys), dtype=torch.float32)
        error = self(xs_t) - ys_t
        return {
            "mse": float(((error / self.y_scale) ** 2).mean()),
            "mse_raw": float((error**2).mean()),
        }
