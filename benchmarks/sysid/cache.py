"""Trained models of finished runs, kept so that a run resumes and later analyses need no retraining.

One entry per (scale, inputs, model, seed, steps), ``<scale>_<D>points_<model>_seed<seed>_<steps>steps.pt``
with D the shared inputs per function, holds the module's ``state_dict`` and the training record
(per-step times, the learning curve, the final MSE).
A seed's unfinished lockstep run keeps a checkpoint beside them (``..._lockstep-<models>_seed<seed>_<steps>
steps.ckpt``), from which it resumes; it is removed once its models are cached.
The key names no code revision: clear the folder after changing a model or the training loop.
"""

from __future__ import annotations

import os
from typing import Any

import torch

from fe_envs.atomic import atomic_path


class RunCache:
    """A folder of trained models; ``folder`` None keeps nothing (every run trains from scratch)."""

    def __init__(self, folder: str | None, scale: str) -> None:
        self.folder, self.scale = folder, scale

    def path(self, name: str, seed: int, n_steps: int) -> str:
        if self.folder is None:
            raise ValueError("this cache keeps nothing (folder None)")
        return os.path.join(self.folder, f"{self.scale}_{name}_seed{seed}_{n_steps}steps.pt")

    def checkpoint_path(self, names: list[str], seed: int, n_steps: int) -> str | None:
        """Where a seed's unfinished lockstep run of ``names`` checkpoints itself; None keeps none."""
        if self.folder is None:
            return None
        return os.path.join(
            self.folder, f"{self.scale}_lockstep-{'-'.join(names)}_seed{seed}_{n_steps}steps.ckpt"
        )

    def load(self, name: str, seed: int, n_steps: int, module: torch.nn.Module) -> dict[str, Any] | None:
        """The record of a finished run, its weights loaded into ``module``; None if there is none."""
        if self.folder is None or not os.path.exists(self.path(name, seed, n_steps)):
            return None
        entry = torch.load(self.path(name, seed, n_steps), map_location="cpu", weights_only=False)
        module.load_state_dict(entry["state_dict"])
        return entry["record"]

    def save(
        self, name: str, seed: int, n_steps: int, module: torch.nn.Module, record: dict[str, Any]
    ) -> None:
        if self.folder is None:
            return
        os.makedirs(self.folder, exist_ok=True)
        state = {k: v.detach().cpu() for k, v in module.state_dict().items()}
        with atomic_path(self.path(name, seed, n_steps), suffix=".pt") as tmp:
            torch.save({"state_dict": state, "record": record}, tmp)
