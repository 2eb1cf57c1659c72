"""``fe-envs train-encoder ENV_ID``: trains the function encoder shipped for an environment.

Each recipe (one per family, in ``fe_envs.catalog``) collects a multi-function dataset from the environment
(``fe_envs.collect``), trains an encoder on its training functions, measures held-out MSE (normalised
units) on functions it never saw and the basis's orthonormality gap, and writes ``<name>.pt`` with a
``<name>.json`` card beside it into the folder it is given (``./encoders`` from the command line). The
shipped encoders in ``fe_envs/assets/encoders`` are replaced only when asked (``--replace-shipped``).

Both files are locked and their folder checked before the work starts (a read-only folder, or another run
writing the same encoder, fails in the first second); they are written to temporary files, the encoder is
loaded back to validate it, and both are renamed into place together. The card records the SHA-256 of the
``.pt`` it describes (``encoder_sha256``), that of its weights alone (``weights_sha256``), and what it
encodes (``encodes``: the family, its ids, the function and its dims), which the file carries too.

``python -m fe_envs.train_encoder --refresh-shipped`` re-saves the shipped encoders with what they encode
recorded and rewrites their cards' ``encodes``, ``weights_sha256`` and ``encoder_sha256``, without
retraining: it refuses to install a file whose weights are not bit-identical to the old one's.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import shlex
import sys
import time
import warnings
from dataclasses import asdict
from typing import Any

import numpy as np
import torch

from fe_envs.atomic import atomic_paths, output_lock
from fe_envs.catalog import FAMILIES, Family, Recipe, family_of
from fe_envs.collect import collect
from fe_envs.encoder import FunctionEncoder, persistence
from fe_envs.encoder.persistence import EncodedFunction
from fe_envs.wrappers.pretrained import ENCODER_DIR, PRETRAINED

# What a family's encoder encodes: the reset's example data (the same function as info["function_sample"]).
FUNCTION = 'info["function_data"]'

# Id -> its family's recipe (the catalog's; tests may patch an entry). Not for a family's OOD id: its
# encoder is the family's, trained on the training tasks.
RECIPES: dict[str, Recipe] = {
    env_id: family.recipe for family in FAMILIES for env_id in family.ids if env_id != family.ood_id
}


def train(
    env_id: str,
    out_dir: str | os.PathLike[str],
    *,
    seed: int = 0,
    scale: float = 1.0,
    progress: bool = True,
    command: str | None = None,
    replace_shipped: bool = False,
) -> dict[str, Any]:
    """Trains the shipped encoder's recipe for ``env_id`` and writes it, returning the card.

    Args:
        env_id: an id with a recipe (see ``RECIPES``).
        out_dir: where ``<name>.pt`` and ``<name>.json`` go.
        seed: seeds data and initialisation.
        scale: multiplies steps and functions (0.01 makes a smoke test).
        progress: show progress bars.
        command: the command line to record on the card.
        replace_shipped: allow ``out_dir`` to be the package's ``assets/encoders`` (``ENCODER_DIR``).

    Raises (all before any work starts):
        ValueError: an unknown ``env_id``, a bad ``seed`` or ``scale``, or ``out_dir`` is the shipped
            encoders' folder without ``replace_shipped``.
        PermissionError: ``out_dir`` cannot be written.
        fe_envs.atomic.OutputLockedError: another process is writing the same encoder.
    """
    if env_id not in RECIPES:
        raise ValueError(f"no encoder recipe for {env_id!r}; recipes exist for {sorted(RECIPES)}")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if not (isinstance(scale, int | float) and math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a finite number > 0, got {scale!r}")
    out_dir = os.fspath(out_dir)
    shipped = os.path.realpath(ENCODER_DIR)
    if os.path.realpath(out_dir) == shipped and not replace_shipped:
        raise ValueError(
            f"{out_dir!r} holds the encoders shipped with fe_envs; pass replace_shipped=True "
            "(--replace-shipped) to overwrite them, or write elsewhere"
        )
    name = PRETRAINED[env_id]
    paths = (os.path.join(out_dir, f"{name}.pt"), os.path.join(out_dir, f"{name}.json"))
    with output_lock(*paths):
        encoder, card = _train(env_id, seed, scale, progress, command)
        with atomic_paths(*paths) as (tmp_encoder, tmp_card):
            _write_pair(encoder, card, tmp_encoder, tmp_card)
    return card


# The stock Gymnasium env a family perturbs, where its transition function is the family's at the
# nominal parameters: the family's encoder applies to it through FunctionSpec.transition(obs, action).
STOCK_IDS: dict[str, tuple[str, ...]] = {
    "half_cheetah_hip": ("HalfCheetah-v5",),
    "pendulum_hip": ("Pendulum-v1",),
}


def encoded_function(family: Family) -> EncodedFunction:
    """What the encoder of ``family`` encodes (recorded in its file and card): its ids and stock ones."""
    return EncodedFunction(
        family.name, (*family.ids, *STOCK_IDS.get(family.name, ())), FUNCTION, family.n, family.m
    )


def _write_pair(
    encoder: FunctionEncoder, card: dict[str, Any], tmp_encoder: str, tmp_card: str
) -> FunctionEncoder:
    """Writes the encoder and its card to the temporary files; returns the encoder loaded back from them."""
    persistence.serialize(encoder, tmp_encoder)
    written = FunctionEncoder.load(tmp_encoder)  # the file we are about to install must load
    card["encodes"] = None if written.encodes is None else written.encodes.to_dict()
    card["weights_sha256"] = persistence.weights_sha256(written)
    with open(tmp_encoder, "rb") as file:
        card["encoder_sha256"] = hashlib.sha256(file.read()).hexdigest()
    with open(tmp_card, "w") as out:
        json.dump(card, out, indent=2)
        out.write("\n")
    return written


def refresh_shipped(folder: str | os.PathLike[str] = ENCODER_DIR) -> list[str]:
    """Records what each shipped encoder in ``folder`` encodes, in its file and card, without retraining.

    Each ``<family>.pt`` is loaded, given its family's ``encoded_function`` and re-saved; its card gets
    ``encodes``, ``weights_sha256`` and the new ``encoder_sha256`` (every other entry is kept). Both are
    written atomically under their locks, after checking that the new file's weights, configuration and
    training method are bit-identical to the old one's. Running it again changes nothing.

    Returns:
        The encoder files refreshed.

    Raises:
        RuntimeError: if a re-saved file's weights differ from the old one's (nothing is installed).
    """
    done = []
    for family in FAMILIES:
        paths = (os.path.join(folder, f"{family.name}.pt"), os.path.join(folder, f"{family.name}.json"))
        if not os.path.exists(paths[0]):
            continue
        with output_lock(*paths):
            with warnings.catch_warnings():  # the metadata an old file lacks is what this adds
                warnings.filterwarnings("ignore", "(?s).*before encoder files recorded", UserWarning)
                encoder = FunctionEncoder.load(paths[0])
            before = (persistence.weights_sha256(encoder), encoder.config, encoder.trained_method)
            encoder.encodes = encoded_function(family)
            with open(paths[1]) as f:
                card = json.load(f)
            with atomic_paths(*paths) as (tmp_encoder, tmp_card):
                written = _write_pair(encoder, card, tmp_encoder, tmp_card)
                after = (persistence.weights_sha256(written), written.config, written.trained_method)
                if after != before:
                    raise RuntimeError(f"re-saving {paths[0]} changed its weights or configuration")
        done.append(paths[0])
    return done


def _train(
    env_id: str, seed: int, scale: float, progress: bool, command: str | None
) -> tuple[FunctionEncoder, dict[str, Any]]:
    recipe = RECIPES[env_id]
    n_functions = max(4, int(recipe.n_functions * scale))
    n_steps = max(2, int(recipe.n_steps * scale))
    start = time.perf_counter()
    n_test = max(2, int(recipe.n_test_functions * scale))
    data = collect(
        env_id,
        n_functions,
        recipe.n_points,
        None,
        test_fraction=0.0,
        seed=seed,
        progress=progress,
        env_kwargs=recipe.env_kwargs,
    )
    # Held-out functions come from a separate collection with another seed: new tasks and, where
    # the env draws them, new inputs, so the MSE measures generalisation in both (functions that
    # share the training inputs would flatter a basis that memorised those inputs).
    held_out = collect(
        env_id,
        n_test,
        recipe.n_points,
        None,
        test_fraction=1.0,
        n_ood_functions=n_test if recipe.ood else 0,
        seed=seed + 1,
        progress=progress,
        env_kwargs=recipe.test_env_kwargs or recipe.env_kwargs,
    )
    collect_s = time.perf_counter() - start
    train_x, train_y = _functions(data["x"], data["y"])
    test_x, test_y = _functions(held_out["x"], held_out["y"])
    torch.manual_seed(seed)
    encoder = FunctionEncoder(**recipe.encoder)
    encoder.encodes = encoded_function(family_of(env_id))
    start = time.perf_counter()
    history = encoder.fit(
        train_x,
        train_y,
        n_steps=n_steps,
        functions_per_step=recipe.functions_per_step,
        n_examples=recipe.n_examples,
        n_queries=recipe.n_queries,
        lr=recipe.lr,
        seed=seed,
        progress=progress,
    )
    train_s = time.perf_counter() - start
    n_examples = recipe.n_examples or recipe.n_points // 2
    card: dict[str, Any] = {
        "env_id": env_id,
        "command": command or f"fe-envs train-encoder {env_id} --seed {seed}",
        "encoder": encoder.config,
        "recipe": asdict(recipe),
        "data": {
            "train_functions": int(len(train_x)),
            "test_functions": int(len(test_x)),
            "points_per_function": int(recipe.n_points),
        },
        "n_steps": n_steps,
        "final_train_loss": float(np.mean(history[-20:])),
        "held_out_mse": encoder.evaluate(test_x, test_y, n_examples=n_examples, seed=seed)["mse"],
        "held_out_examples_per_function": n_examples,
        "orthonormality_gap": encoder.orthonormality_gap(train_x[0][:2000]),
        "collect_seconds": round(collect_s, 1),
        "train_seconds": round(train_s, 1),
        "torch_threads": torch.get_num_threads(),
    }
    if "y_ood" in held_out:
        ood_x, ood_y = _functions(held_out["x"], held_out["y_ood"])
        card["ood_mse"] = encoder.evaluate(ood_x, ood_y, n_examples=n_examples, seed=seed)["mse"]
    return encoder, card


def _functions(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, D, n) inputs for (F, D, m) outputs, repeating shared (D, n) inputs without copying."""
    if x.ndim == 2:
        x = np.broadcast_to(x, (y.shape[0], *x.shape))
    return x, y


def main(env_id: str, out_dir: str, seed: int, scale: float, replace_shipped: bool = False) -> dict[str, Any]:
    """Runs ``train`` and prints the card's summary and where the files went."""
    command = "fe-envs " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:] else None
    card = train(env_id, out_dir, seed=seed, scale=scale, command=command, replace_shipped=replace_shipped)
    path = os.path.join(out_dir, f"{PRETRAINED[env_id]}.pt")
    print(
        f"{env_id}: held-out MSE {card['held_out_mse']:.4f} (normalised, "
        f"{card['held_out_examples_per_function']} examples per function)"
        + (f", OOD MSE {card['ood_mse']:.4f}" if "ood_mse" in card else "")
        + f", orthonormality gap {card['orthonormality_gap']:.4f}, "
        f"trained in {card['train_seconds']:.0f} s on {card['data']['train_functions']} functions"
    )
    print(f"wrote {path} and its card; use it with FunctionEncodingWrapper(env, encoder={path!r})")
    return card


if __name__ == "__main__":
    parser = argparse.ArgumentParser(
        prog="python -m fe_envs.train_encoder",
        description="Re-record the shipped encoders' metadata and cards, weights unchanged (training is "
        "`fe-envs train-encoder ENV_ID`).",
    )
    parser.add_argument("--refresh-shipped", action="store_true", required=True, help="do it")
    parser.parse_args()
    for path in refresh_shipped():
        print(f"refreshed {os.path.relpath(path)} and its card")
