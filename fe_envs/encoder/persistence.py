"""Saving and loading function encoders: one file with weights, configuration and statistics.

The file is a ``torch.save`` of plain data (a header, the constructor configuration, the method the basis
was trained with, what the encoder encodes (``EncodedFunction``: the env family and ids it was trained for,
the function and its dims), and the state dict, which carries the normalisation and coefficient
statistics). It is
read with ``weights_only=True``: loading never executes pickled code. It is written atomically
(``fe_envs.atomic``): an interrupted save leaves the previous file in place.

``load`` validates everything before it allocates the model: every field present, the configuration
within bounds, every tensor of the shape the configuration implies (checked on a skeleton model on the
``meta`` device, which allocates nothing), finite, and the statistics positive. A damaged or hostile file
fails with a ValueError naming the field, never inside torch or by exhausting memory.

Files saved before encoders recorded what they encode (no ``encodes`` field) still load, with a warning
that their env family and function are unknown: a wrapper can then check only their dims.
"""

from __future__ import annotations

import hashlib
import io
import math
import os
import warnings
from dataclasses import asdict, dataclass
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
# Bounds on the metadata's strings and ids: names, not documents.
_MAX_NAME = 200
_MAX_IDS = 64


@dataclass(frozen=True)
class EncodedFunction:
    """What an encoder encodes: the environments it was trained for and the function's dims.

    Saved in the encoder's file and checked by ``FunctionEncodingWrapper``: an encoder used on an env
    outside ``env_ids``, or on a function of other dims, is refused at construction, naming both sides.

    Args:
        family: the ``fe_envs.catalog`` family it was trained on (None: not an fe_envs family, or unknown).
        env_ids: the Gymnasium ids whose function it encodes (empty: unknown, not checked).
        function: what the function reads, e.g. ``'info["function_data"]'`` or a ``FunctionSpec``'s name
            (None: unknown).
        input_dim: n, the dimension of the function's input.
        output_dim: m, the dimension of its output.
    """

    family: str | None
    env_ids: tuple[str, ...]
    function: str | None
    input_dim: int
    output_dim: int

    def describe(self) -> str:
        """A short description for error messages, e.g. ``family 'tag_po' for fe/TagPO-v0``."""
        family = "family unknown" if self.family is None else f"family {self.family!r}"
        return f"{family} for {', '.join(self.env_ids)}" if self.env_ids else family

    def to_dict(self) -> dict[str, Any]:
        """Plain data, as saved in the file and on the card (the ids as a list)."""
        return {**asdict(self), "env_ids": list(self.env_ids)}


def serialize(model: FunctionEncoder, file: str | os.PathLike[str] | IO[bytes]) -> None:
    """Writes ``model`` to ``file`` as it is (not atomically: ``save`` is the atomic writer).

    The bytes depend on the model alone, not on the file's name.

    Raises:
        ValueError: if ``model.encodes`` describes other dims than the model's (before anything is written).
    """
    encodes = model.encodes
    if encodes is not None and (encodes.input_dim, encodes.output_dim) != (model.input_dim, model.output_dim):
        raise ValueError(
            f"encoder.encodes describes a function {encodes.input_dim} -> {encodes.output_dim}, but the "
            f"encoder maps {model.input_dim} -> {model.output_dim}"
        )
    payload = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "config": dict(model.config),
        "trained_method": model.trained_method,
        "encodes": None if model.encodes is None else model.encodes.to_dict(),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
    }
    if isinstance(file, str | os.PathLike):
        # Through memory: torch names the archive inside a file after the file, so the same model saved
        # to two names (an atomic writer's random temporaries) would differ in bytes and in SHA-256.
        buffer = io.BytesIO()
        torch.save(payload, buffer)
        with open(file, "wb") as out:
            out.write(buffer.getvalue())
    else:
        torch.save(payload, file)


def weights_sha256(model: FunctionEncoder) -> str:
    """The SHA-256 of the model's state dict (names, dtypes, shapes and bytes, in name order).

    Unlike the file's SHA-256 it depends on the weights and statistics alone, not on the metadata saved
    beside them: equal digests mean bit-identical tensors.
    """
    digest = hashlib.sha256()
    for name, tensor in sorted(model.state_dict().items()):
        tensor = tensor.detach().cpu().contiguous()
        digest.update(f"{name}:{tensor.dtype}:{tuple(tensor.shape)}:".encode())
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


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
    if "encodes" in payload:
        encodes = _checked_encodes(payload["encodes"], config, path)
    else:
        encodes = None
        warnings.warn(
            f"{path} was saved before encoder files recorded what they encode: the env family, its ids "
            f"and the function are unknown, so a wrapper checks only its dims "
            f"({config['input_dim']} -> {config['output_dim']}); set encoder.encodes and save it to "
            "record them",
            UserWarning,
            stacklevel=3,
        )
    model = cls(**config)
    model.load_state_dict(state)
    model.trained_method = trained_method
    model.encodes = encodes
    return model


def _checked_encodes(value: Any, config: dict[str, Any], path: Any) -> EncodedFunction | None:
    if value is None:  # saved by a version that records it, for an encoder that had nothing to record
        return None
    fields = {"family", "env_ids", "function", "input_dim", "output_dim"}
    if not isinstance(value, dict) or set(value) != fields:
        got = sorted(value) if isinstance(value, dict) else type(value).__name__
        raise ValueError(f"{path}: encodes must be a dict with the fields {sorted(fields)}, got {got}")
    for name in ("family", "function"):
        text = value[name]
        if text is not None and (not isinstance(text, str) or not 0 < len(text) <= _MAX_NAME):
            raise ValueError(
                f"{path}: encodes[{name!r}] must be None or a string of 1 to {_MAX_NAME} characters, "
                f"got {text!r:.80}"
            )
    ids = value["env_ids"]
    if (
        not isinstance(ids, list | tuple)
        or len(ids) > _MAX_IDS
        or not all(isinstance(i, str) and 0 < len(i) <= _MAX_NAME for i in ids)
    ):
        raise ValueError(
            f"{path}: encodes['env_ids'] must be a list of at most {_MAX_IDS} ids, got {ids!r:.80}"
        )
    for name in ("input_dim", "output_dim"):
        if value[name] != config[name] or isinstance(value[name], bool):
            raise ValueError(
                f"{path}: encodes[{name!r}] is {value[name]!r}, but the config's {name} is {config[name]}: "
                "the file describes another function than the one its weights encode"
            )
    return EncodedFunction(
        family=value["family"],
        env_ids=tuple(ids),
        function=value["function"],
        input_dim=config["input_dim"],
        output_dim=config["output_dim"],
    )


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
