"""Parameter counts, and the one way the benchmarks size an MLP to another model's parameter count."""

from __future__ import annotations

import math

from torch import nn


def n_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def macs_per_point(module: nn.Module) -> int:
    """Forward multiply-adds per input point of every linear layer in ``module``."""
    return sum(
        layer.in_features * layer.out_features for layer in module.modules() if isinstance(layer, nn.Linear)
    )


def mlp_parameters(width: int, n_in: int, n_out: int, n_layers: int) -> int:
    """Parameters of an n_in → width × n_layers → n_out MLP (``MLPRegressor``'s shape)."""
    return (n_in + 1) * width + (n_layers - 1) * (width + 1) * width + (width + 1) * n_out


def matched_mlp_width(target: int, n_in: int, n_out: int, n_layers: int, minimum: int = 8) -> int:
    """The hidden width (at least ``minimum``) whose MLP has the parameter count closest to ``target``.

    The count is a quadratic in the width w, a·w² + b·w + c = target; the answer is one of the integers
    next to its positive root (the smaller on a tie).
    """
    if n_layers < 2:
        raise ValueError(
            f"n_layers must be at least 2 (the count is then quadratic in the width), got {n_layers}"
        )
    a, b, c = n_layers - 1, n_in + 1 + (n_layers - 1) + n_out, n_out - target
    root = (-b + math.sqrt(max(0, b * b - 4 * a * c))) / (2 * a)
    candidates = range(max(minimum, math.floor(root) - 1), max(minimum, math.floor(root) + 2) + 1)
    return min(candidates, key=lambda w: abs(mlp_parameters(w, n_in, n_out, n_layers) - target))
