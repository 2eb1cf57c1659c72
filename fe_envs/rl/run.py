"""One process's part of a run (``Run``): its TensorBoard run, random streams, encoder, log and clock.

``Run`` ties the other modules of ``fe_envs.rl`` together, so that an agent's main block reads as the
algorithm: ``load_resumed``, ``Run.start``, ``restore``, the loop with ``report`` and ``save``, ``finish``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable
from dataclasses import MISSING, asdict, dataclass, field, fields
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from fe_envs.encoder import FunctionEncoder
from fe_envs.rl.checkpoint import Stateful, load_checkpoint, restore, resume_seed, save_checkpoint
from fe_envs.rl.environments import load_run_encoder
from fe_envs.rl.run_folder import CHECKPOINT_NAME
from fe_envs.rl.summary import save_model, write_summary
from fe_envs.rl.tracking import RunLog, open_run


def load_resumed(args: Any) -> tuple[torch.device, dict | None, int]:
    """``(device, checkpoint, iterations done)``: the checkpoint of ``--resume`` (checked against
    ``args``), or None and 0 for a fresh run."""
    device = torch.device("cuda" if torch.cuda.is_available() and args.cuda else "cpu")
    defaults = {f.name: f.default for f in fields(args) if f.default is not MISSING}
    resumed = load_checkpoint(args.resume, asdict(args), device, defaults) if args.resume else None
    return device, resumed, resumed["iteration"] if resumed else 0


@dataclass
class Run:
    """One process's part of a run: its TensorBoard run, random streams, encoder, log and clock.

    ``start`` opens it (a new TensorBoard run, or the resumed checkpoint's), ``restore`` continues the
    checkpoint's state, ``save`` writes a checkpoint, ``finish`` the model and the JSON summary.
    """

    args: Any
    device: torch.device
    resumed: dict | None
    run_dir: str
    run_name: str
    writer: Any
    rng: np.random.Generator
    encoder: FunctionEncoder | None
    encoder_record: dict | None
    log: RunLog = field(default_factory=RunLog)
    start_step: int = 0
    start_time: float = 0.0
    process_eval_s: float = 0.0  # this process's evaluations, in seconds

    @classmethod
    def start(cls, args: Any, device: torch.device, resumed: dict | None) -> Run:
        """Opens the TensorBoard run, seeds numpy (``rng``) and torch, sets torch's threads and loads
        the encoder (one instance, shared by every env, training and evaluation)."""
        run_dir, run_name, writer = open_run(args, resumed)
        rng = np.random.default_rng(args.seed)
        torch.manual_seed(args.seed)
        torch.set_num_threads(args.torch_threads)
        encoder, record = load_run_encoder(args)
        return cls(args, device, resumed, run_dir, run_name, writer, rng, encoder, record)

    def restore(self, objects: dict[str, Stateful]) -> tuple[int, int]:
        """Continues the checkpoint's objects, random streams and log (if resuming) and starts the clock.

        Returns:
            ``(global_step, env_seed)``: the steps already taken, and the seed to reset the envs with.
            An agent whose checkpoint holds an ``ActionHistory`` replays it instead (the envs continue
            mid-episode); for a checkpoint without one, ``env_seed`` starts new episodes from a seed of
            their own (the interrupted episodes are lost).
        """
        if self.resumed is not None:
            self.log = restore(self.resumed, objects, self.rng)
            self.start_step = self.resumed["global_step"]
        self.start_time = time.time()
        seed = self.args.seed
        return self.start_step, resume_seed(seed, self.start_step) if self.resumed else seed

    def evaluate(self, evaluation: Callable[[], dict], global_step: int) -> dict:
        """Runs ``evaluation()`` (split -> metric -> value), logs it (``eval/*``) and returns it; its
        time is kept apart from training's (the summary's ``eval_wall_time_s`` and ``train_sps``)."""
        started = time.time()
        result = evaluation()
        seconds = time.time() - started
        self.process_eval_s += seconds
        self.log.eval_wall_time_s += seconds
        return self.log.record_eval(self.writer, result, global_step)

    def sps(self, global_step: int) -> int:
        """Env steps per second this process has run."""
        return int((global_step - self.start_step) / (time.time() - self.start_time))

    def report(self, global_step: int, total_steps: int) -> None:
        """Logs ``charts/SPS`` and prints a progress line: steps done of the total, speed, the mean
        episodic return of the last 10 episodes, and the time left at this speed."""
        sps = self.sps(global_step)
        self.writer.add_scalar("charts/SPS", sps, global_step)
        returns = self.log.episodes["return"][-10:]
        recent = f"{np.mean(returns):.3f}" if returns else "n/a"
        left = (total_steps - global_step) / sps if sps > 0 else float("nan")
        minutes, seconds = divmod(int(left), 60) if np.isfinite(left) else (0, 0)
        print(
            f"step {global_step:,}/{total_steps:,} ({100 * global_step / total_steps:.0f} %) | {sps:,} SPS | "
            f"episodic return (last 10) {recent} | {minutes}m{seconds:02d}s left",
            flush=True,
        )

    def save(self, global_step: int, iteration: int, objects: dict[str, Stateful]) -> None:
        """Writes ``<run_dir>/checkpoint.pt`` (see ``fe_envs.rl.checkpoint.save_checkpoint``)."""
        save_checkpoint(
            os.path.join(self.run_dir, CHECKPOINT_NAME), args=asdict(self.args), run_name=self.run_name,
            global_step=global_step, iteration=iteration, objects=objects, rng=self.rng, log=self.log,
            wall_time=self.log.earlier_wall_time_s + time.time() - self.start_time,
        )  # fmt: skip

    def finish(
        self,
        model: torch.nn.Module,
        global_step: int,
        final_eval: dict | None,
        envs: Iterable[gym.vector.VectorEnv],
        extra: dict | None = None,
    ) -> None:
        """Saves the model (``--save-model``), writes the JSON summary (with the agent's ``extra`` keys) and
        closes ``envs`` and the logs."""
        wall_time = time.time() - self.start_time
        self.writer.add_scalar("charts/SPS", int((global_step - self.start_step) / wall_time), global_step)
        if self.args.save_model:
            save_model(self.run_dir, self.args.exp_name, model)
        write_summary(
            self.args.summary_path or os.path.join(self.run_dir, "summary.json"), args=asdict(self.args),
            run_name=self.run_name, global_step=global_step, start_step=self.start_step, wall_time=wall_time,
            eval_time=self.process_eval_s, final_eval=final_eval, log=self.log, encoder=self.encoder_record,
            resumed_from=self.args.resume, extra=extra,
        )  # fmt: skip
        for vector_env in envs:
            vector_env.close()
        self.writer.close()
