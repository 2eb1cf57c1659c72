"""Baselines for the function encoder: an MLP that sees no example data, and a transformer that does.

The comparisons the paper makes: an MLP trained on the pooled data of every function learns the family's
mean function, so its error is what knowing nothing about the current function costs
(``MLPRegressor``); a transformer given the example (x, y) pairs is the other way to use them
(``ExampleTransformer``).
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


class ExampleTransformer(torch.nn.Module):
    """Predicts f(x) from example pairs: an encoder over embedded (x, y) pairs, a decoder over queries.

    The paper's transformer baseline: no positional encodings, so the examples are a set, and each query
    attends only to itself in the decoder's self-attention, so a prediction does not depend on which
    other queries share its batch (evaluation can use any number). Inputs are normalised by the caller.

    Args:
        input_dim: n.
        output_dim: m.
        d_model: width of the embeddings and of attention.
        n_heads: attention heads.
        n_layers: encoder layers (and as many decoder layers).
        dim_feedforward: width of each layer's feed-forward block.

    Example:
        >>> _ = torch.manual_seed(0)
        >>> model = ExampleTransformer(3, 2, d_model=8, n_heads=2, n_layers=1, dim_feedforward=16)
        >>> model(torch.randn(4, 10, 3), torch.randn(4, 10, 2), torch.randn(4, 5, 3)).shape
        torch.Size([4, 5, 2])
    """

    query_chunk = 1024
    """queries decoded at once: bounds the (q, q) attention mask's memory"""

    def __init__(
        self,
        input_dim: int,
        output_dim: int,
        *,
        d_model: int,
        n_heads: int,
        n_layers: int,
        dim_feedforward: int,
    ) -> None:
        super().__init__()
        self.pair_embedding = torch.nn.Linear(input_dim + output_dim, d_model)
        self.query_embedding = torch.nn.Linear(input_dim, d_model)
        layer = {
            "d_model": d_model,
            "nhead": n_heads,
            "dim_feedforward": dim_feedforward,
            "dropout": 0.0,
            "batch_first": True,
            "norm_first": True,
        }
        self.encoder = torch.nn.TransformerEncoder(
            torch.nn.TransformerEncoderLayer(**layer),
            n_layers,
            norm=torch.nn.LayerNorm(d_model),
            enable_nested_tensor=False,
        )
        self.decoder = torch.nn.TransformerDecoder(
            torch.nn.TransformerDecoderLayer(**layer), n_layers, norm=torch.nn.LayerNorm(d_model)
        )
        self.head = torch.nn.Linear(d_model, output_dim)

    def forward(self, ex_x: torch.Tensor, ex_y: torch.Tensor, q_x: torch.Tensor) -> torch.Tensor:
        """Predictions (f, q, m) at q_x (f, q, n) from examples ex_x (f, e, n), ex_y (f, e, m)."""
        if ex_x.shape[:2] != ex_y.shape[:2] or q_x.shape[0] != ex_x.shape[0]:
            raise ValueError(
                "expected ex_x (f, e, n), ex_y (f, e, m) and q_x (f, q, n) with the same f and e, got "
                f"{tuple(ex_x.shape)}, {tuple(ex_y.shape)} and {tuple(q_x.shape)}"
            )
        memory = self.encoder(self.pair_embedding(torch.cat([ex_x, ex_y], dim=-1)))
        queries = self.query_embedding(q_x)
        out = []
        for chunk in queries.split(self.query_chunk, dim=1):
            q = chunk.shape[1]
            mask = torch.full((q, q), float("-inf"), device=q_x.device).fill_diagonal_(0.0)
            out.append(self.decoder(chunk, memory, tgt_mask=mask))
        return self.head(torch.cat(out, dim=1))
