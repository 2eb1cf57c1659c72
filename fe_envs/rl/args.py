"""The arguments every agent shares (``RunArgs``), and the one-line report of a setup mistake.

An agent's ``Args`` dataclass subclasses ``RunArgs`` and adds its algorithm's flags; tyro turns it into the
command line.
"""

from __future__ import annotations

import atexit
import os
import sys
from dataclasses import dataclass
from typing import Any, Literal


@dataclass
class RunArgs:
    """The arguments every agent takes (its ``Args`` subclasses this and adds the algorithm's)."""

    seed: int = 1
    """seed of the experiment (torch, numpy, random, environments, action spaces)"""
    torch_threads: int = 1
    """torch CPU threads (1: the machine is shared, and small networks gain nothing from more)"""
    cuda: bool = False
    """use CUDA when it is available"""
    runs_dir: str = "runs"
    """TensorBoard logs go to `<runs-dir>/<run_name>`"""
    summary_path: str | None = None
    """where the JSON summary is written (default `<runs-dir>/<run_name>/summary.json`)"""
    save_model: bool = False
    """checkpoint every `--checkpoint-every` and at the end; save the final network's state_dict too"""
    resume: str | None = None
    """continue the run in this checkpoint (same arguments; the budget may grow) in its TensorBoard run"""
    context: Literal["none", "fe", "oracle", "transformer"] = "fe"
    """task information in the observation: none, function-encoder coefficients, the true task, or
    a transformer over the reset's examples trained with the RL loss (fe_envs.rl.learned_context; PPO on tag,
    DQN on goal envs)"""
    context_source: Literal["examples", "online"] = "examples"
    """fe only: coefficients from the reset's example data, or accumulated online during the episode"""
    encoder_path: str | None = None
    """fe only: a saved FunctionEncoder (default: the encoder shipped for --env-id)"""
    encoder_regularization: float | None = None
    """fe only, least-squares encoders: the λ of the coefficients' solve (G + λI)c = b instead of the
    encoder's own (1e-3 as trained); a larger λ damps the directions the examples pin down least"""
    max_episode_steps: int | None = None
    """override the registered time limit (default: the registered one)"""
    eval_episodes: int = 10
    """episodes per split and evaluation (one per evaluation environment); tag and Pac-Man: the envs
    stepped together (every runner or goal is played)"""
    eval_rounds: int = 1
    """tag: episodes per runner of each split and evaluation (each its own reset seed)"""
    eval_splits: tuple[str, ...] | None = None
    """the evaluation splits played (default: every split of the env's family); a run that makes a choice
    names `train validation`, so it never plays the held-out tasks (fe/TagPO-v2)"""
    capture_video: bool = False
    """record the first training env's episodes into `<run_dir>/videos` (needs moviepy)"""
    track: bool = False
    """log to Weights & Biases too, syncing the TensorBoard run (needs wandb)"""
    wandb_project_name: str = "fe-envs"
    """the Weights & Biases project"""
    wandb_entity: str | None = None
    """the Weights & Biases team (default: your own)"""


class _SetupErrors:
    """While an agent sets up (flags, ids, budgets, envs), a ValueError or TypeError is the user's
    mistake: it prints as one line, ``agents/x.py: error: ...``, and exits with status 2 (argparse's),
    instead of a traceback. Training errors keep their tracebacks (``done()`` restores the hook), and so
    does everything with ``FE_ENVS_TRACEBACK=1``."""

    def __init__(self) -> None:
        self._previous = sys.excepthook

    def _hook(self, kind: type[BaseException], error: BaseException, traceback: Any) -> None:
        if issubclass(kind, ValueError | TypeError) and not os.environ.get("FE_ENVS_TRACEBACK"):
            print(f"{sys.argv[0]}: error: {error}", file=sys.stderr)
            sys.stderr.flush()
            # argparse's status for a bad flag. An excepthook cannot set the exit status, so the exit
            # handlers (the run folder's locks, open logs) run here, then the process ends with 2.
            atexit._run_exitfuncs()
            os._exit(2)
        self._previous(kind, error, traceback)

    def start(self) -> _SetupErrors:
        sys.excepthook = self._hook
        return self

    def done(self) -> None:
        sys.excepthook = self._previous


def setup_errors_in_one_line() -> _SetupErrors:
    """Installs the one-line report of setup mistakes (see ``_SetupErrors``); call ``.done()`` before
    the training loop."""
    return _SetupErrors().start()
