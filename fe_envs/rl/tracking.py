"""What a run logs while it trains: TensorBoard (and W&B with ``--track``), the episodes and evaluations.

``RunLog`` keeps every training episode and evaluation so far; it travels in the checkpoint, so that the
summary of a resumed run covers the whole run.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np

from fe_envs.atomic import OutputLockedError
from fe_envs.rl.run_folder import hold_run, make_run_dir

HEADLINE_METRICS = ("return", "success_rate", "final_distance")


def eval_line(result: dict[str, dict[str, float]]) -> str:
    """One short line of an evaluation: each split's headline metrics; the rest (tag's per-runner returns
    and references: hundreds of numbers) is in TensorBoard and the summary."""
    parts = []
    for split, metrics in result.items():
        shown = [f"{key} {metrics[key]:.3f}" for key in HEADLINE_METRICS if key in metrics]
        parts.append(f"{split} " + ", ".join(shown) if shown else split)
    total = sum(len(metrics) for metrics in result.values())
    return "; ".join(parts) + f" ({total} metrics in TensorBoard and the summary)"


@dataclass
class RunLog:
    """What a run has logged so far, carried across resumes: every training episode and every evaluation."""

    episodes: dict[str, list] = field(default_factory=lambda: {"global_step": [], "return": [], "length": []})
    eval_history: list[dict] = field(default_factory=list)
    # Seconds the earlier processes of a resumed run had run when they wrote the checkpoint resumed from.
    earlier_wall_time_s: float = 0.0
    # Seconds of the run's evaluations so far, over all its processes (part of the wall time, not training).
    eval_wall_time_s: float = 0.0

    def record_episodes(self, writer, infos: dict, global_step: int) -> np.ndarray:
        """Logs the episodes that ended in a SAME_STEP vector step; returns their sub-env indices."""
        final = infos.get("final_info", {})
        ended = np.flatnonzero(final.get("_episode", []))
        for i in ended:
            r, length = float(final["episode"]["r"][i]), int(final["episode"]["l"][i])
            for key, value in (("global_step", global_step), ("return", r), ("length", length)):
                self.episodes[key].append(value)
            writer.add_scalar("charts/episodic_return", r, global_step)
            writer.add_scalar("charts/episodic_length", length, global_step)
        return ended

    def record_eval(self, writer, result: dict[str, dict[str, float]], global_step: int) -> dict:
        """Logs one evaluation (split -> metric -> value) as ``eval/<split>/<metric>``; returns it."""
        for name, metrics in result.items():
            for key, value in metrics.items():
                writer.add_scalar(f"eval/{name}/{key}", value, global_step)
        self.eval_history.append({"global_step": global_step, **result})
        print(f"global_step={global_step}, eval: {eval_line(result)}")
        return result


def open_run(args, checkpoint: dict | None):
    """``(run_dir, run_name, writer)``: a TensorBoard run in a fresh ``<runs_dir>/<run_name>``, or the
    resumed checkpoint's own folder and run.

    A resumed run goes on writing events and checkpoints where its checkpoint lies, so that one
    TensorBoard run holds the whole curve; events the stopped run logged after its checkpoint are hidden
    (``purge_step``), since the resumed run logs those steps again. Those of the checkpoint's own step
    stay: it is saved after everything of that step was logged.

    The run's checkpoint, model and summary are held against other processes until this one exits (see
    ``hold_run``).

    Raises:
        OutputLockedError: another live run holds the resumed checkpoint's folder, or the summary path.
    """
    from torch.utils.tensorboard import SummaryWriter  # the agents' dependency, not the library's

    if checkpoint is not None:
        run_dir = os.path.dirname(os.path.abspath(args.resume))
        try:
            hold_run(run_dir, args)
        except OutputLockedError as error:
            raise OutputLockedError(
                f"--resume {args.resume}: another live run is resuming or writing this checkpoint ({error})"
            ) from None
        writer = SummaryWriter(run_dir, purge_step=checkpoint["global_step"] + 1)
        return run_dir, checkpoint["run_name"], writer
    env_name = args.env_id.replace("/", "_")
    run_name = f"{env_name}__{args.exp_name}__{args.context}__{args.seed}__{int(time.time())}"
    run_dir, run_name = make_run_dir(args.runs_dir, run_name)
    hold_run(run_dir, args)
    if getattr(args, "track", False):
        _start_wandb(args, run_name)  # before the SummaryWriter, whose events it syncs
    writer = SummaryWriter(run_dir)
    table = "\n".join(f"|{key}|{value}|" for key, value in vars(args).items())
    writer.add_text("hyperparameters", "|param|value|\n|-|-|\n" + table)
    return run_dir, run_name, writer


def _start_wandb(args, run_name: str) -> None:
    """cleanrl's ``--track``: a Weights & Biases run that mirrors the TensorBoard run."""
    try:
        import wandb
    except ImportError as error:
        message = "--track logs to Weights & Biases, which is not installed: pip install wandb"
        raise SystemExit(message) from error
    wandb.init(
        project=args.wandb_project_name,
        entity=args.wandb_entity,
        sync_tensorboard=True,
        config=vars(args),
        name=run_name,
        save_code=True,
    )
