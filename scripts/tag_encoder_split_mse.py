"""Measure a tag encoder on fresh functions of the training runners, as its card measures the held-out ones.

``fe-envs train-encoder`` records ``held_out_mse``: the MSE on functions of the held-out runners (collect
seed 1, ``n_examples`` examples per function). This script measures the same on as many functions of the
*training* runners (same seed, so the same input positions), which tells memorising the training runners
apart from learning the space of runners, and with ``--write`` records it on the card as
``training_runners_mse`` and ``held_out_over_training``.

Usage::

    OMP_NUM_THREADS=1 python scripts/tag_encoder_split_mse.py fe/TagPO-v1 --write
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from fe_envs.collect import collect
from fe_envs.encoder import FunctionEncoder
from fe_envs.train_encoder import RECIPES
from fe_envs.wrappers.pretrained import pretrained_path


def training_runners_mse(env_id: str, encoder: FunctionEncoder, card: dict) -> float:
    """MSE (normalised units) on ``card``'s number of held-out functions, drawn from the training runners."""
    recipe = RECIPES[env_id]
    data = collect(
        env_id,
        card["data"]["test_functions"],
        recipe.n_points,
        None,
        test_fraction=1.0,
        seed=1,  # the held-out collection's seed (train_encoder: seed + 1 for the shipped seed 0)
        progress=False,
        env_kwargs={**recipe.env_kwargs, "adversary_set": "train"},
    )
    x, y = data["x"], data["y"]
    if x.ndim == 2:  # inputs shared by every function
        x = np.broadcast_to(x, (y.shape[0], *x.shape))
    return encoder.evaluate(x, y, n_examples=card["held_out_examples_per_function"], seed=0)["mse"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("env_id", choices=["fe/TagPO-v0", "fe/TagPO-v1", "fe/TagPO-v2"])
    parser.add_argument("--encoder", type=Path, default=None, help="a .pt with its card (default: shipped)")
    parser.add_argument("--write", action="store_true", help="record the figures on the card")
    args = parser.parse_args()
    torch.set_num_threads(1)
    path = args.encoder or Path(pretrained_path(args.env_id))
    card_path = path.with_suffix(".json")
    card = json.loads(card_path.read_text())
    mse = training_runners_mse(args.env_id, FunctionEncoder.load(path), card)
    figures = {"training_runners_mse": mse, "held_out_over_training": card["held_out_mse"] / mse}
    print(json.dumps({"held_out_mse": card["held_out_mse"], **figures}))
    if args.write:
        card.update(figures)
        card_path.write_text(json.dumps(card, indent=2) + "\n")


if __name__ == "__main__":
    main()
