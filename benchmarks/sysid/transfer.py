"""The three transfer types of the authors' ICML 2025 protocol, on the comparison's trained models.

- held out: test functions of the training distribution (``evaluate(..., "test")``);
- linear combinations of held-out functions: y = a·y_i + b·y_j for random pairs of test functions and
  a, b uniform in [-1.5, 1.5]. The cheetah's Δobs is not linear in its hidden parameters, so no hidden
  parameters produce these functions: they test whether a model represents the span of the functions
  rather than the parameter manifold (the split is built from the functions themselves, as the protocol
  does). The oracle has no hidden parameters to be given and is left out;
- out of distribution: every ratio outside its training range (``evaluate(..., "ood")``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch

from benchmarks import _timing
from benchmarks.sysid.config import ALL_LABELS, Data, Scale
from benchmarks.sysid.models import Model

SPLIT = "linear_combination"
COEFFICIENT_RANGE = (-1.5, 1.5)


def add_linear_combinations(data: Data, n_functions: int, seed: int = 0) -> None:
    """Adds the split ``SPLIT`` to ``data``: ``n_functions`` combinations of two test functions each."""
    generator = torch.Generator().manual_seed(seed)
    test = data.y["test"]
    pairs = torch.stack([torch.randperm(test.shape[0], generator=generator)[:2] for _ in range(n_functions)])
    low, high = COEFFICIENT_RANGE
    weights = (low + (high - low) * torch.rand(n_functions, 2, generator=generator)).to(test)
    data.y[SPLIT] = torch.einsum("fp,fpdm->fdm", weights, test[pairs.to(test.device)])
    # No hidden parameters describe a combination; the oracle is not evaluated on it.
    data.task[SPLIT] = torch.full((n_functions, data.task["test"].shape[1]), float("nan"), device=test.device)


def transfer_table(
    trained: list[list[Model]],
    runs: dict[str, list[dict[str, Any]]],
    evaluate: Callable[[Model, str, Scale], float],
    scale: Scale,
) -> dict[str, Any]:
    """Held-out, linear-combination and OOD MSE per model ({median, min, max} over seeds).

    ``trained`` holds each seed's models and ``runs`` their records (with the final held-out and OOD
    MSE); ``evaluate`` is the comparison's held-out evaluation, applied here to ``SPLIT``.
    """
    combination: dict[str, list[float]] = {}
    for models in trained:
        for model in models:
            if model.kind != "oracle":
                combination.setdefault(model.name, []).append(evaluate(model, SPLIT, scale))
    table: dict[str, Any] = {}
    for name, seed_runs in runs.items():
        row = {
            "label": ALL_LABELS[name],
            "held_out": _timing.summary([r["final"]["test"] for r in seed_runs]),
            "ood": _timing.summary([r["final"]["ood"] for r in seed_runs]),
        }
        if name in combination:
            row[SPLIT] = _timing.summary(combination[name])
        table[name] = row

    def ratio(split: str) -> float | None:
        if not {"fe_least_squares", "fe_inner_product"} <= set(table):
            return None
        return table["fe_least_squares"][split]["median"] / table["fe_inner_product"][split]["median"]

    return {
        "coefficient_range": list(COEFFICIENT_RANGE),
        "linear_combination_functions": int(trained[0][0].data.y[SPLIT].shape[0]),
        "unit": "MSE in Δobs / training std units, {median, min, max} over seeds",
        "models": table,
        "least_squares_to_inner_product": {split: ratio(split) for split in ("held_out", SPLIT, "ood")},
    }
