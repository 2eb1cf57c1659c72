"""Input validation shared by the encoder's public methods.

Every public entry point checks shapes and values up front, so a user sees which argument is wrong and
what was expected instead of a broadcast error deep inside torch (or, worse, a silent broadcast).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch


def as_tensor(value: Any, name: str, *, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """Converts numpy arrays, tensors and nested sequences to a floating tensor on ``device``."""
    if isinstance(value, torch.Tensor):
        tensor = value
    elif isinstance(value, np.ndarray | list | tuple):
        array = np.asarray(value)
        # torch cannot share memory with a read-only array (e.g. from np.broadcast_to): copy it.
        tensor = torch.as_tensor(array if array.flags.writeable else array.copy())
    else:
        raise TypeError(f"{name} must be a numpy array or a torch tensor, got {type(value).__name__}")
    if not (tensor.is_floating_point() or tensor.dtype in (torch.int32, torch.int64, torch.uint8)):
        raise TypeError(f"{name} must hold real numbers, got dtype {tensor.dtype}")
    return tensor.to(device=device, dtype=dtype)


def check_finite(tensor: torch.Tensor, name: str) -> None:
    """Raises if ``tensor`` holds NaN or inf, saying how many entries are bad and where the first is."""
    bad = ~torch.isfinite(tensor)
    if bad.any():
        first = tuple(int(i) for i in bad.nonzero()[0])
        raise ValueError(
            f"{name} must be finite, but {int(bad.sum())} of {tensor.numel()} entries are NaN or inf "
            f"(first at index {first})"
        )


def check_points(tensor: torch.Tensor, name: str, last_dim: int, *, ranks: tuple[int, ...] = (2, 3)) -> None:
    """Checks a (d, dim) or (f, d, dim) array of points against the model's dimension."""
    shapes = {2: "(d, {0})", 3: "(f, d, {0})", 1: "({0},)"}
    expected = " or ".join(shapes[r].format(last_dim) for r in ranks)
    if tensor.dim() not in ranks or tensor.shape[-1] != last_dim:
        raise ValueError(f"{name} must have shape {expected}, got {tuple(tensor.shape)}")
    if tensor.dim() >= 2 and tensor.shape[-2] == 0:
        raise ValueError(f"{name} holds zero data points (shape {tuple(tensor.shape)}); need at least 1")


def check_pair(xs: torch.Tensor, ys: torch.Tensor, x_name: str = "xs", y_name: str = "ys") -> None:
    """Checks that inputs and outputs describe the same functions and the same number of points."""
    if xs.dim() != ys.dim() or xs.shape[:-1] != ys.shape[:-1]:
        raise ValueError(
            f"{x_name} and {y_name} must agree in every dimension but the last: "
            f"{x_name} has shape {tuple(xs.shape)}, {y_name} has shape {tuple(ys.shape)}"
        )
