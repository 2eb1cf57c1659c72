"""How a tag policy sees the runners: can a new runner be read from its FE coefficients?

For every runner of fe/TagPO-v1 (training and held-out), ``--episodes`` resets give the coefficients the
agents see (FunctionEncodingWrapper with the shipped encoder, standardised). The script reports:

- a linear probe (ridge regression on the training runners' coefficients) predicting the runner's anchor
  (the 2-D point it circles), R² on training and on held-out runners, for several ridge strengths;
- for each held-out runner, the nearest training runner in coefficient space against the nearest in
  anchor space (the distance of the first's anchor over the second's: 1 means coefficient space puts
  similar runners next to each other);
- the spread of the coefficients between runners and within a runner (new example draws), and the share
  of variance the leading principal components of the training runners' mean coefficients hold;
- the same probe on training runners only (fitted on four fifths, scored on the fifth: a validation
  split), and how well one reset's coefficients predict the runner's actions at another reset's
  example positions (reconstruction MSE), so that ``--regularization`` can be chosen without the
  held-out runners.

Usage (about 3 min on one core; the committed result was made so)::

    OMP_NUM_THREADS=1 python scripts/tag_coefficient_probe.py \
        --out benchmarks/results/tag_coefficient_probe.json
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np

import fe_envs  # noqa: F401  (registers the environments)
from fe_envs.atomic import atomic_path
from fe_envs.encoder import FunctionEncoder
from fe_envs.envs.tag_league import league_path
from fe_envs.wrappers.function_encoding import FunctionEncodingWrapper
from fe_envs.wrappers.pretrained import pretrained_path

RIDGES = (0.01, 1.0, 10.0, 100.0, 1000.0)
COMPONENTS = (2, 4, 8, 16, 32, 64)


def coefficients(
    n_example_points: int, episodes: int, regularization: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Runner ids (R·episodes,), the standardised coefficients the agent sees (R·episodes, k), with the
    shipped encoder's least-squares λ replaced by ``regularization`` if given, and the reconstruction
    error (R·episodes,): each reset's coefficients predicting the runner's actions at the next reset's
    example positions (a new draw; the last reset's predict the first's)."""
    encoder = FunctionEncoder.load(pretrained_path("fe/TagPO-v1"))
    if regularization is not None:
        encoder.config["regularization"] = float(regularization)
    env = FunctionEncodingWrapper(
        gym.make("fe/TagPO-v1", adversary_set="all", n_example_points=n_example_points), encoder
    )
    size = env.observation_space.shape[0] - env.unwrapped.observation_space.shape[0]
    ids, rows, errors = [], [], []
    for runner in env.unwrapped.adversary_ids:
        data = []
        for episode in range(episodes):
            obs, info = env.reset(seed=1000 * int(runner) + episode, options={"adversary": int(runner)})
            ids.append(int(runner))
            rows.append(obs[-size:].copy())
            data.append((info["function_data"]["x"], info["function_data"]["y"]))
        for (x, y), (x_next, y_next) in zip(data, data[1:] + data[:1], strict=True):
            predicted = encoder.predict(x_next, encoder.compute_coefficients(x, y))
            errors.append(float(np.mean((np.asarray(predicted) - y_next) ** 2)))
    env.close()
    return np.array(ids), np.stack(rows), np.array(errors)


def ridge_r2(x: np.ndarray, y: np.ndarray, train: np.ndarray, test: np.ndarray, ridge: float) -> dict:
    """R² of a ridge regression fitted on rows ``train``, on ``train`` and on ``test``."""
    design = np.c_[x, np.ones(len(x))]
    fit = design[train]
    weights = np.linalg.solve(fit.T @ fit + ridge * np.eye(fit.shape[1]), fit.T @ y[train])
    mean = y[train].mean(0)

    def r2(rows: np.ndarray) -> float:
        residual = ((design[rows] @ weights - y[rows]) ** 2).sum()
        return float(1 - residual / ((y[rows] - mean) ** 2).sum())

    return {"train_r2": r2(train), "test_r2": r2(test)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-example-points", type=int, default=200, help="per reset (the tag study's 200)")
    parser.add_argument("--episodes", type=int, default=2, help="resets per runner")
    parser.add_argument("--regularization", type=float, default=None,
                        help="the coefficients' least-squares λ (default: the encoder's, 1e-3)")  # fmt: skip
    parser.add_argument("--out", default=None, help="write the result here as JSON")
    args = parser.parse_args()
    start = time.time()
    league = np.load(league_path("v1"))
    train_ids, test_ids, anchors = league["train_ids"], league["test_ids"], league["anchors"]
    ids, coef, errors = coefficients(args.n_example_points, args.episodes, args.regularization)
    train, test = np.isin(ids, train_ids), np.isin(ids, test_ids)
    # Standardised over the training rows (the wrapper's statistics are the encoder's training functions').
    z = (coef - coef[train].mean(0)) / (coef[train].std(0) + 1e-8)
    probe = {str(r): ridge_r2(z, anchors[ids], train, test, r) for r in RIDGES}
    # The same probe on training runners only: fitted on four fifths, scored on every fifth (24 of 121),
    # so that a choice made with it never looks at the held-out runners.
    validation_ids = train_ids[::5]
    fit, validation = np.isin(ids, np.setdiff1d(train_ids, validation_ids)), np.isin(ids, validation_ids)
    z_fit = (coef - coef[fit].mean(0)) / (coef[fit].std(0) + 1e-8)
    validation_probe = {str(r): ridge_r2(z_fit, anchors[ids], fit, validation, r)["test_r2"] for r in RIDGES}

    means = np.stack([z[ids == r].mean(0) for r in range(len(anchors))])
    ratios = []
    for runner in test_ids:
        by_coefficients = train_ids[np.linalg.norm(means[train_ids] - means[runner], axis=1).argmin()]
        by_anchor = np.linalg.norm(anchors[train_ids] - anchors[runner], axis=1).min()
        ratios.append(float(np.linalg.norm(anchors[by_coefficients] - anchors[runner]) / by_anchor))
    centred = means[train_ids] - means[train_ids].mean(0)
    variance = np.linalg.svd(centred, compute_uv=False) ** 2
    result = {
        "command": "python scripts/tag_coefficient_probe.py "
        f"--n-example-points {args.n_example_points} --episodes {args.episodes}"
        + ("" if args.regularization is None else f" --regularization {args.regularization:g}"),
        "coefficients": int(coef.shape[1]),
        "anchor_probe_r2_by_ridge": probe,
        "anchor_probe_validation_r2_by_ridge": validation_probe,
        "reconstruction_mse": {"train": float(errors[train].mean()), "test": float(errors[test].mean())},
        "nearest_in_coefficients_anchor_distance_over_nearest_in_anchors": {
            "median": float(np.median(ratios)),
            "max": float(np.max(ratios)),
        },
        "std_between_runners": float(means[train_ids].std(0).mean()),
        "std_within_runner": float(np.mean([z[ids == r].std(0).mean() for r in range(len(anchors))])),
        "variance_share_of_leading_components": {
            str(k): float(variance[:k].sum() / variance.sum()) for k in COMPONENTS
        },
        "wall_s": round(time.time() - start, 1),
    }
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        with atomic_path(args.out, suffix=".json") as tmp, open(tmp, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
