"""Saving and loading function encoders: one file with weights, configuration and statistics.

The file is a ``torch.save`` of plain data (a header, the constructor configuration, the method the basis
was trained with, and the state dict, which carries the normalisation and coefficient statistics). It is
read with ``weights_only=True``: loading never executes pickled code.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from fe_envs.encoder.model import FunctionEncoder

FORMAT_NAME = "fe_envs.FunctionEncoder"
FORMAT_VERSION = 1


def save(model: FunctionEncoder, path: str | os.PathLike[str]) -> None:
    """Writes ``model`` to ``path``."""
    payload = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "config": dict(model.config),
        "trained_method": model.trained_method,
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
    }
    torch.save(payload, os.fspath(path))


def load(
    cls: type[FunctionEncoder], path: str | os.PathLike[str], map_location: str = "cpu"
) -> FunctionEncoder:
    """Reads a file written by ``save``.

    Raises:
        ValueError: if the file is not a saved FunctionEncoder, or was saved in another format version.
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
    model = cls(**payload["config"])
    model.load_state_dict(payload["state_dict"])
    model.trained_method = payload["trained_method"]
    return model
