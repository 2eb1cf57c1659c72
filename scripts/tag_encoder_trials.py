"""Train a variant of the fe/TagPO-v1 encoder recipe and measure it as the shipped encoder's card is measured.

For one recipe change (``--n-basis``, ``--regularization``, ``--n-functions``, ``--n-steps``) this trains
an encoder with ``fe_envs.train_encoder.train`` and the shipped recipe's data seeds (seed 0: training
collection seed 0, held-out collection seed 1), then reports, as one JSON line:

- ``held_out_mse``: the card's figure, MSE (normalised units, 200 examples per function) on 48 functions
  of the league's 24 held-out runners;
- ``training_runners_mse``: the same on 48 fresh functions of the training runners
  (``scripts/tag_encoder_split_mse.training_runners_mse``);
- ``held_out_over_training``: their ratio, and the training seconds.

``--baseline`` measures the shipped encoder instead of training one. ``--pca`` trains nothing either: it
reports the error of the best k-dimensional linear span of the training runners' own action functions
(their top-k principal directions, uncentred, in the shipped encoder's normalised units, on 4000 uniform
positions) on the training and on the held-out runners, the floor that any k-basis encoder whose span
lies in the training runners' would meet. Each result is appended to
``OUT/results.json`` and each trained encoder is written under ``OUT/<name>/`` (default ``OUT``:
``/tmp/enc_trials``); nothing is written into the repository.

Usage::

    OMP_NUM_THREADS=1 nice -n 10 python scripts/tag_encoder_trials.py --n-basis 128
    OMP_NUM_THREADS=1 python scripts/tag_encoder_trials.py --baseline
    python scripts/tag_encoder_trials.py --pca
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import importlib.util
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fe_envs import train_encoder
from fe_envs.catalog import Recipe
from fe_envs.encoder import FunctionEncoder
from fe_envs.envs.tag_league import load_league
from fe_envs.wrappers.pretrained import PRETRAINED, pretrained_path

ENV_ID = "fe/TagPO-v1"


def _split_mse_module() -> Any:
    """``scripts/tag_encoder_split_mse.py`` (scripts/ is not a package), for its measure."""
    path = Path(__file__).with_name("tag_encoder_split_mse.py")
    spec = importlib.util.spec_from_file_location("tag_encoder_split_mse", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def variant(recipe: Recipe, changes: dict[str, Any]) -> Recipe:
    """``recipe`` with ``changes``: ``n_basis`` and ``regularization`` to its encoder, the rest to its fields.

    Raises:
        ValueError: a change names neither an encoder argument we vary nor a ``Recipe`` field.
    """
    encoder_keys = {"n_basis", "regularization"}
    fields = {f.name for f in dataclasses.fields(Recipe)}
    unknown = set(changes) - encoder_keys - fields
    if unknown:
        raise ValueError(
            f"expected changes among {sorted(encoder_keys | fields)}, received {sorted(unknown)}"
        )
    encoder = {**recipe.encoder, **{k: v for k, v in changes.items() if k in encoder_keys}}
    return dataclasses.replace(recipe, encoder=encoder, **{k: v for k, v in changes.items() if k in fields})


@contextlib.contextmanager
def patched_recipe(env_id: str, recipe: Recipe) -> Iterator[None]:
    """Makes ``train_encoder`` use ``recipe`` for ``env_id`` inside the block, then restores the shipped."""
    shipped = train_encoder.RECIPES[env_id]
    train_encoder.RECIPES[env_id] = recipe
    try:
        yield
    finally:
        train_encoder.RECIPES[env_id] = shipped


def measure(encoder: FunctionEncoder, card: dict[str, Any]) -> dict[str, float]:
    """The card's held-out MSE, the training runners' MSE on as many functions, and their ratio."""
    training = _split_mse_module().training_runners_mse(ENV_ID, encoder, card)
    return {
        "held_out_mse": card["held_out_mse"],
        "training_runners_mse": training,
        "held_out_over_training": card["held_out_mse"] / training,
    }


def run_trial(changes: dict[str, Any], out: Path, name: str, scale: float = 1.0) -> dict[str, Any]:
    """Trains the shipped recipe with ``changes`` (seed 0) into ``out/name`` and measures it.

    ``scale`` multiplies steps and functions, as in ``train_encoder.train`` (0.01: a smoke test).
    """
    recipe = variant(train_encoder.RECIPES[ENV_ID], changes)
    with patched_recipe(ENV_ID, recipe):
        card = train_encoder.train(
            ENV_ID, out / name, seed=0, scale=scale, progress=False, command=f"trial {name}"
        )
    encoder = FunctionEncoder.load(out / name / f"{PRETRAINED[ENV_ID]}.pt")
    return {
        "name": name,
        "changes": changes,
        "scale": scale,
        **measure(encoder, card),
        "final_train_loss": card["final_train_loss"],
        "train_seconds": card["train_seconds"],
        "torch_threads": card["torch_threads"],
    }


def run_baseline() -> dict[str, Any]:
    """Measures the shipped encoder (no training); its training seconds come from its card."""
    path = Path(pretrained_path(ENV_ID))
    card = json.loads(path.with_suffix(".json").read_text())
    return {
        "name": "shipped",
        "changes": {},
        **measure(FunctionEncoder.load(path), card),
        "final_train_loss": card["final_train_loss"],
        "train_seconds": card["train_seconds"],
        "torch_threads": card["torch_threads"],
    }


def _residual_mse(functions: np.ndarray, span: np.ndarray) -> float:
    """Mean square of ``functions`` (f, d·m) off the span of the orthonormal rows of ``span`` (k, d·m)."""
    return float(np.mean((functions - functions @ span.T @ span) ** 2))


def pca_floor(ks: tuple[int, ...] = (32, 48, 64, 96, 121), n_points: int = 4000) -> dict[str, Any]:
    """Mean squared error of the runners' actions (normalised) outside the training runners' top-k span.

    Each runner i's action function on ``n_points`` uniform positions of [-1, 1]^2, divided by the shipped
    encoder's ``y_scale``, is one vector of length 5 · ``n_points``; the top-k right singular vectors of the
    121 training runners' vectors span the best k-dimensional subspace for them (Eckart–Young).
    """
    league = load_league("v1")
    y_scale = FunctionEncoder.load(pretrained_path(ENV_ID)).y_scale.numpy()
    x = np.random.default_rng(0).uniform(-1.0, 1.0, (n_points, 2)).astype(np.float32)

    def functions(ids: tuple[int, ...]) -> np.ndarray:  # (f, d·m)
        return np.stack([league.actions(i, x) / y_scale for i in ids]).reshape(len(ids), -1)

    train, test = functions(league.train_ids), functions(league.test_ids)
    _, _, directions = np.linalg.svd(train, full_matrices=False)
    rows = {
        str(k): {
            "training_runners": _residual_mse(train, directions[:k]),
            "held_out": _residual_mse(test, directions[:k]),
        }
        for k in ks
    }
    return {"name": "pca_floor", "n_points": n_points, "by_k": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--baseline", action="store_true", help="measure the shipped encoder, train nothing")
    parser.add_argument(
        "--pca", action="store_true", help="the training runners' top-k span's error, train nothing"
    )
    parser.add_argument("--n-basis", type=int, default=None)
    parser.add_argument("--regularization", type=float, default=None)
    parser.add_argument("--n-functions", type=int, default=None)
    parser.add_argument("--n-steps", type=int, default=None)
    parser.add_argument(
        "--scale", type=float, default=1.0, help="steps and functions x this (0.01: smoke test)"
    )
    parser.add_argument("--out", type=Path, default=Path("/tmp/enc_trials"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    changes = {
        key: value
        for key, value in (
            ("n_basis", args.n_basis),
            ("regularization", args.regularization),
            ("n_functions", args.n_functions),
            ("n_steps", args.n_steps),
        )
        if value is not None
    }
    if args.baseline + args.pca + bool(changes) != 1:
        parser.error("give --baseline, --pca or recipe changes (one of the three)")
    args.out.mkdir(parents=True, exist_ok=True)
    name = "_".join(f"{k}{v}" for k, v in changes.items()) + (
        "" if args.scale == 1.0 else f"_scale{args.scale}"
    )
    if args.pca:
        result = pca_floor()
    elif args.baseline:
        result = run_baseline()
    else:
        result = run_trial(changes, args.out, name, args.scale)
    print(json.dumps(result))
    results_path = args.out / "results.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else []
    results = [r for r in results if r["name"] != result["name"]] + [result]
    results_path.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
