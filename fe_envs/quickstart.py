"""The main job on a built-in family: train a function encoder and show what example data buys.

Run with ``fe-envs quickstart``. Trains, on the same data and for the same number of steps, a function
encoder (least squares), the residual FE + MLP, and a plain MLP that cannot use example data, on shifted
quadratics f(x) = a·x² + b·x + c + 3 + 2·sin(4x), then reports their held-out MSE on new functions.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from fe_envs.encoder import FunctionEncoder
from fe_envs.encoder.baselines import MLPRegressor
from fe_envs.encoder.families import quadratics


@dataclass
class QuickstartResult:
    """Held-out MSE (normalised units) and training seconds of each model."""

    mse: dict[str, float]
    seconds: dict[str, float]


def run(
    n_steps: int = 1000,
    n_examples: int = 20,
    seed: int = 0,
    progress: bool = True,
    threads: int = 1,
) -> QuickstartResult:
    """Trains the three models and evaluates them on 200 held-out functions.

    Args:
        n_steps: gradient steps for each model.
        n_examples: example points the encoders get from each held-out function.
        seed: seeds data and initialisation.
        progress: show progress bars.
        threads: torch threads while training (these networks are small: one thread is faster than two
            fighting over a busy machine).
    """
    from fe_envs.encoder.training import check_steps

    check_steps(n_steps)
    if n_examples < 1 or n_examples >= 100:
        raise ValueError(f"n_examples must be in [1, 99] (each function has 100 points), got {n_examples!r}")
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        return _run(n_steps, n_examples, seed, progress)
    finally:
        torch.set_num_threads(before)


def _run(n_steps: int, n_examples: int, seed: int, progress: bool) -> QuickstartResult:
    train_x, train_y, _ = quadratics(1000, 100, seed=seed, mean_function=True)
    test_x, test_y, _ = quadratics(200, 100, seed=seed + 1, mean_function=True)
    mse: dict[str, float] = {}
    seconds: dict[str, float] = {}
    for name, residual in (("FE", False), ("FE + MLP", True)):
        torch.manual_seed(seed)
        encoder = FunctionEncoder(1, 1, n_basis=11, hidden_size=64, n_layers=3, residual=residual)
        start = time.perf_counter()
        encoder.fit(train_x, train_y, n_steps=n_steps, seed=seed, progress=progress)
        seconds[name] = time.perf_counter() - start
        mse[name] = encoder.evaluate(test_x, test_y, n_examples=n_examples, seed=seed)["mse"]
    torch.manual_seed(seed)
    baseline = MLPRegressor(1, 1, hidden_size=64, n_layers=3)
    start = time.perf_counter()
    baseline.fit(train_x, train_y, n_steps=n_steps, seed=seed, progress=progress)
    seconds["MLP"] = time.perf_counter() - start
    mse["MLP"] = baseline.evaluate(test_x, test_y)["mse"]
    return QuickstartResult(mse, seconds)


@torch.no_grad()
def cheetah_identification(n_tasks: int = 4, seed: int = 100) -> np.ndarray | None:
    """Encodes unseen fe/HalfCheetahHiP-v0 dynamics with the pretrained encoder and cross-predicts.

    Returns the matrix M[i, j]: normalised MSE of predicting dynamics i's transitions with dynamics j's
    coefficients (None when no pretrained encoder is shipped).
    """
    from fe_envs.envs.half_cheetah_hip import HalfCheetahHiPEnv
    from fe_envs.wrappers.pretrained import load_pretrained

    try:
        encoder = load_pretrained("fe/HalfCheetahHiP-v0")
    except ValueError:
        return None
    env = HalfCheetahHiPEnv(n_example_points=200)
    rng = np.random.default_rng(seed)
    coefficients, queries = [], []
    for i in range(n_tasks):
        _, info = env.reset(seed=seed + i)  # seeds the tests never train on
        data = info["function_data"]
        coefficients.append(encoder.compute_coefficients(data["x"], data["y"]))
        held_out = env.example_transitions(1000, rng)  # other states and actions, same dynamics
        queries.append((held_out["x"], held_out["y"]))
    scale = encoder.y_scale.numpy()
    errors = np.empty((n_tasks, n_tasks))
    for i, (x, y) in enumerate(queries):
        for j, c in enumerate(coefficients):
            errors[i, j] = np.mean(((encoder.predict(x, c) - y) / scale) ** 2)
    return errors


def main(n_steps: int = 1000, seed: int = 0, threads: int = 1) -> QuickstartResult:
    """Runs the quickstart and prints a table."""
    print("fe-envs quickstart: functions f(x) = a x^2 + b x + c + 3 + 2 sin(4x), a, b, c ~ U(-3, 3)")
    print("Each model trains on 1000 functions; the encoders see 20 example points of each new one.")
    result = run(n_steps=n_steps, seed=seed, threads=threads)
    print(f"\n{'model':<10} {'held-out MSE':>13} {'train s':>8}")
    for name in ("MLP", "FE", "FE + MLP"):
        print(f"{name:<10} {result.mse[name]:>13.5f} {result.seconds[name]:>8.1f}")
    print(
        f"\nThe MLP cannot tell functions apart and learns their mean; from 20 examples the function "
        f"encoder cuts its error {result.mse['MLP'] / result.mse['FE']:.0f}-fold."
    )
    errors = cheetah_identification()
    if errors is None:
        print(
            "\n(no pretrained fe/HalfCheetahHiP-v0 encoder shipped: run "
            "`fe-envs train-encoder fe/HalfCheetahHiP-v0 --replace-shipped`)"
        )
        return result
    print(
        "\nThe pretrained fe/HalfCheetahHiP-v0 encoder on 4 unseen dynamics: coefficients from 200 example "
        "transitions\nof dynamics j predict 1000 other transitions of dynamics i with normalised MSE:"
    )
    print("      " + "".join(f"  coeffs {j}" for j in range(len(errors))))
    for i, row in enumerate(errors):
        print(f"dyn {i}" + "".join(f"{e:>10.4f}" for e in row))
    right = np.diag(errors).mean()
    wrong = errors[~np.eye(len(errors), dtype=bool)].mean()
    print(
        f"Right episode's coefficients: MSE {right:.4f}; a wrong episode's: {wrong:.4f} "
        f"({wrong / right:.1f}x worse). The coefficients identify the dynamics."
    )
    return result
