"""Saving and loading function encoders: one file with weights, configuration and statistics.

The file is a ``torch.save`` of plain data (a header, the constructor configuration, the method the basis
was trained with, and the state dict, which carries the normalisation and coefficient statistics). It is
read with ``weights_only=True``: loading never executes pickled code. It is written atomically
(``fe_envs.atomic``): an interrupted save leaves the previous file in place.

``load`` validates everything before it allocates the model: every field present, the configuration
within bounds, every tensor of the shape the configuration implies (checked on a skeleton model on the
``meta`` device, which allocates nothing), finite, and the statistics positive. A damaged or hostile file
fails with a ValueError naming the field, never inside torch or by exhausting memory.
"""

from __future__ import annotations

import math
import os
from typing import IO, TYPE_CHECKING, Any

import torch

from fe_envs.atomic import atomic_path

if TYPE_CHECKING:
    from fe_envs.encoder.model import FunctionEncoder

FORMAT_NAME = "fe_envs.FunctionEncoder"
FORMAT_VERSION = 1
FIELDS = ("config", "trained_method", "state_dict")

# Bounds on the configuration, far above any encoder trained here and far below what exhausts memory: a
# corrupted value fails here, with its name, before the skeleton model is even built.
_MAX_WIDTH = 1 << 16
_MAX_LAYERS = 64
_INTEGERS = {
    "input_dim": (1, _MAX_WIDTH),
    "output_dim": (1, _MAX_WIDTH),
    "n_basis": (1, _MAX_WIDTH),
    "hidden_size": (1, _MAX_WIDTH),
    "n_layers": (0, _MAX_LAYERS),
    "average_hidden_size": (1, _MAX_WIDTH),
    "average_n_layers": (0, _MAX_LAYERS),
}
_REALS = ("regularization", "gram_penalty")
_STRINGS = ("method", "layout", "activation")
# Statistics that divide or scale, so must be positive.
_POSITIVE = ("x_std", "y_scale", "coefficient_std")


def serialize(model: FunctionEncoder, file: str | os.PathLike[str] | IO[bytes]) -> None:
    """Writes ``model`` to ``file`` as it is (not atomically: ``save`` is the atomic writer)."""
    payload = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "config": dict(model.config),
        "trained_method": model.trained_method,
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
    }
    torch.save(payload, file)


def save(model: FunctionEncoder, path: str | os.PathLike[str]) -> None:
    """Writes ``model`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        serialize(model, tmp)


def load(
    cls: type[FunctionEncoder], path: str | os.PathLike[str], map_location: str = "cpu"
) -> FunctionEncoder:
    """Reads a file written by ``save``, validating it first (see the module docstring).

    Raises:
        ValueError: if the file is not a saved FunctionEncoder, was saved in another format version, or
            any field is missing, out of bounds, of the wrong shape, not finite or not positive.
    """
    try:
        payload = torch.load(os.fspath(path), map_location=map_location, weights_only=True)
    except Exception as error:  # torch raises several types for a file that is not its format
        raise ValueError(f"{path} is not a saved FunctionEncoder: {error}") from error
    if not isinstance(payload, dict) or payload.get("format") != FORMAT_NAME:
        raise ValueError(f"{path} is not a saved FunctionEncoder (no {FORMAT_NAME!r} header)")
    if payload.get("version") != FORMAT_VERSION:
        raise ValueError(
            f"{path} was saved in FunctionEncoder format version {payload.get('version')!r}; "
            f"this version of fe_envs reads version {FORMAT_VERSION}"
        )
    missing = [name for name in FIELDS if name not in payload]
    if missing:
        raise ValueError(f"{path} is a damaged FunctionEncoder file: it lacks the field(s) {missing}")
    config = _checked_config(payload["config"], path)
    from fe_envs.encoder import solvers

    trained_method = payload["trained_method"]
    if trained_method is not None and trained_method not in solvers.METHODS:
        raise ValueError(
            f"{path}: trained_method must be None or one of {solvers.METHODS}, got {trained_method!r}"
        )
    state = payload["state_dict"]
    try:
        with torch.device("meta"):
            skeleton = cls(**config)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{path}: config is invalid: {error}") from error
    _check_state(state, skeleton.state_dict(), config, path)
    model = cls(**config)
    model.load_state_dict(state)
    model.trained_method = trained_method
    return model


def _checked_config(config: Any, path: Any) -> dict[str, Any]:
    if not isinstance(config, dict):
        raise ValueError(f"{path}: config must be a dict, got {type(config).__name__}")
    known = (*_INTEGERS, *_REALS, *_STRINGS, "residual")
    missing = [name for name in known if name not in config]
    if missing:
        raise ValueError(f"{path}: config lacks the field(s) {missing}")
    unknown = sorted(set(config) - set(known))
    if unknown:
        raise ValueError(f"{path}: config has unknown field(s) {unknown}")
    for name, (low, high) in _INTEGERS.items():
        value = config[name]
        if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
            raise ValueError(f"{path}: config[{name!r}] must be an integer in [{low}, {high}], got {value!r}")
    for name in _REALS:
        value = config[name]
        if (
            not isinstance(value, int | float)
            or isinstance(value, bool)
            or not math.isfinite(value)
            or value < 0
        ):
            raise ValueError(f"{path}: config[{name!r}] must be a finite number >= 0, got {value!r}")
    for name in _STRINGS:
        if not isinstance(config[name], str):
            raise ValueError(f"{path}: config[{name!r}] must be a string, got {config[name]!r}")
    if not isinstance(config["residual"], bool):
        raise ValueError(f"{path}: config['residual'] must be True or False, got {config['residual']!r}")
    return config


def _check_state(state: Any, expected: dict[str, torch.Tensor], config: dict[str, Any], path: Any) -> None:
    if not isinstance(state, dict):
        raise ValueError(f"{path}: state_dict must be a dict, got {type(state).__name__}")
    missing = sorted(set(expected) - set(state))
    unknown = sorted(set(state) - set(expected))
    if missing or unknown:
        raise ValueError(
            f"{path}: state_dict does not match the config: missing {missing}, unexpected {unknown}"
        )
    for name, skeleton in expected.items():
        tensor = state[name]
        if not isinstance(tensor, torch.Tensor) or not tensor.is_floating_point():
            raise ValueError(
                f"{path}: state_dict[{name!r}] must be a floating-point tensor, got {tensor!r:.80}"
            )
        if tensor.shape != skeleton.shape:
            raise ValueError(
                f"{path}: state_dict[{name!r}] has shape {tuple(tensor.shape)}, but the config "
                f"({_summary(config)}) implies {tuple(skeleton.shape)}"
            )
        bad = ~torch.isfinite(tensor)
        if bool(bad.any()):
            raise ValueError(
                f"{path}: state_dict[{name!r}] must be finite, but {int(bad.sum())} of {tensor.numel()} "
                "entries are NaN or inf"
            )
        if name in _POSITIVE and bool((tensor <= 0).any()):
            raise ValueError(
                f"{path}: state_dict[{name!r}] must be positive everywhere, got minimum {float(tensor.min())}"
            )


def _summary(config: dict[str, Any]) -> str:
    names = ("input_dim", "output_dim", "n_basis", "layout", "hidden_size", "n_layers", "residual")
    return ", ".join(f"{name}={config[name]!r}" for name in names)
