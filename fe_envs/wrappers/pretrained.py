"""The pretrained encoders shipped with the package, one per environment family of ``fe_envs.catalog``.

Each ``fe_envs/assets/encoders/<name>.pt`` has a ``<name>.json`` beside it recording the command that
trained it, the data size, the held-out MSE and the training time (see ``fe-envs train-encoder``).
"""

from __future__ import annotations

import os
from typing import Any

from fe_envs.catalog import FAMILIES

ENCODER_DIR = os.path.join(os.path.dirname(__file__), "..", "assets", "encoders")

# Environment id -> shipped encoder name: the family's name in the catalog (the -OOD id shares its
# family's encoder: the same dynamics, other ranges).
PRETRAINED: dict[str, str] = {env_id: family.name for family in FAMILIES for env_id in family.ids}


def pretrained_path(env_id: str) -> str:
    """The shipped encoder file for ``env_id``.

    Raises:
        ValueError: when no encoder is shipped for that id (or it has not been trained yet).
    """
    name = PRETRAINED.get(env_id)
    path = os.path.normpath(os.path.join(ENCODER_DIR, f"{name}.pt")) if name else None
    if path is None or not os.path.exists(path):
        available = sorted(
            k for k, v in PRETRAINED.items() if os.path.exists(os.path.join(ENCODER_DIR, f"{v}.pt"))
        )
        raise ValueError(
            f"no pretrained function encoder is shipped for {env_id!r}; pass encoder= (a FunctionEncoder "
            f"or a path), or train one with `fe-envs train-encoder ENV_ID` (it writes "
            f"./encoders/<name>.pt; pass that path as encoder=). Shipped for: {available}"
        )
    return path


def load_pretrained(env_id: str) -> Any:
    """Loads the shipped encoder for ``env_id`` (a ``FunctionEncoder``)."""
    from fe_envs.encoder import FunctionEncoder

    return FunctionEncoder.load(pretrained_path(env_id))
