"""Built-in function families: small, exactly known data sets for tests, examples and the quickstart."""

from __future__ import annotations

import numpy as np


def quadratics(
    n_functions: int,
    n_points: int,
    *,
    seed: int = 0,
    coefficient_range: tuple[float, float] = (-3.0, 3.0),
    x_range: tuple[float, float] = (-1.0, 1.0),
    mean_function: bool = False,
    noise: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Functions f(x) = a·x² + b·x + c with a, b, c uniform in ``coefficient_range``.

    Every function is sampled at its own uniform inputs. With ``mean_function`` every member is shifted
    by the same nonlinear function 3 + 2·sin(4x), a family whose mean is far from zero and outside the
    span of the quadratics: the case the residual (FE + MLP) variant is for.

    Args:
        n_functions: F.
        n_points: D, points per function.
        seed: seeds a private generator (no global RNG).
        coefficient_range: the range of a, b and c.
        x_range: the input interval.
        mean_function: add the shared nonlinear mean function.
        noise: standard deviation of Gaussian noise added to the outputs.

    Returns:
        xs (F, D, 1), ys (F, D, 1) as float32, and the parameters (F, 3) = (a, b, c).
    """
    rng = np.random.default_rng(seed)
    params = rng.uniform(*coefficient_range, size=(n_functions, 3))
    xs = rng.uniform(*x_range, size=(n_functions, n_points, 1))
    a, b, c = (params[:, i, None, None] for i in range(3))
    ys = a * xs**2 + b * xs + c
    if mean_function:
        ys = ys + 3.0 + 2.0 * np.sin(4.0 * xs)
    if noise > 0:
        ys = ys + rng.normal(0.0, noise, size=ys.shape)
    return xs.astype(np.float32), ys.astype(np.float32), params.astype(np.float32)
