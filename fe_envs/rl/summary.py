"""The end of a run: the trained model's file and the JSON summary, both written atomically."""

from __future__ import annotations

import json
import os

import torch

from fe_envs.atomic import atomic_path
from fe_envs.rl.run_folder import CHECKPOINT_NAME
from fe_envs.rl.tracking import RunLog


def save_model(run_dir: str, exp_name: str, model: torch.nn.Module) -> str:
    """Writes the trained model's state dict to ``<run_dir>/<exp_name>.cleanrl_model`` atomically."""
    path = os.path.join(run_dir, f"{exp_name}.cleanrl_model")
    with atomic_path(path) as tmp:
        torch.save(model.state_dict(), tmp)
    print(f"model and checkpoint saved to {path}, {os.path.join(run_dir, CHECKPOINT_NAME)}")
    return path


def write_summary(
    path: str | os.PathLike,
    *,
    args: dict,
    run_name: str,
    global_step: int,
    start_step: int,
    wall_time: float,
    final_eval: dict | None,
    log: RunLog,
    encoder: dict | None,
    resumed_from: str | None,
    eval_time: float = 0.0,
    extra: dict | None = None,
) -> None:
    """Writes the run's JSON summary atomically.

    ``global_step`` is the env steps the run actually took, resumed parts included (the budget may have
    been rounded down to whole iterations). ``wall_time_s`` is the whole run's: this process's
    ``process_wall_time_s`` plus, for a resumed run, the earlier processes' time up to the checkpoint
    resumed from (their time after it is lost with them); ``sps`` is this process's, over the
    ``global_step - start_step`` steps it took. ``eval_wall_time_s`` is the part of ``wall_time_s`` the
    evaluations took (those run through ``Run.evaluate``), and ``train_sps`` this process's speed without
    its ``eval_time`` seconds of evaluation. ``extra``: the agent's own keys (e.g. DQN's
    ``paper_deviations``), added as they are.
    """
    summary = {
        "args": args,
        "run_name": run_name,
        "global_step": global_step,
        "resumed_from": None
        if resumed_from is None
        else {"path": os.path.abspath(resumed_from), "global_step": start_step},
        "wall_time_s": log.earlier_wall_time_s + wall_time,
        "process_wall_time_s": wall_time,
        "sps": (global_step - start_step) / wall_time,
        "eval_wall_time_s": log.eval_wall_time_s,
        "train_sps": (global_step - start_step) / max(wall_time - eval_time, 1e-9),
        "eval": final_eval,
        "eval_history": log.eval_history,
        "encoder": encoder,
        "episodes": log.episodes,
        **(extra or {}),
    }
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        json.dump(summary, f, indent=2)
    print(f"summary written to {path}")
