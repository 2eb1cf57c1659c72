"""A run's folder and the files in it, held against other processes while the run lives.

Runs never share a folder: each fresh run creates its own (``os.mkdir``, which fails if the folder exists;
a run started in the same second as another gets a suffix), and holds its outputs (the checkpoint, the
model, the summary) with ``fe_envs.atomic.output_lock`` while the process lives. A second run aimed at
them, such as a second ``--resume`` of a checkpoint a live run is resuming, fails in its first second.
"""

from __future__ import annotations

import atexit
import contextlib
import os

from fe_envs.atomic import output_lock

CHECKPOINT_NAME = "checkpoint.pt"


def make_run_dir(runs_dir: str | os.PathLike, run_name: str) -> tuple[str, str]:
    """``(run_dir, run_name)``: a new, empty folder ``<runs_dir>/<run_name>``, created by this call.

    The name ends in the start second, which two runs can share; ``os.mkdir`` fails for the second, which
    then takes ``<run_name>-2`` (``-3``, ...), so two runs never write into one folder.
    """
    os.makedirs(runs_dir, exist_ok=True)
    name, n = run_name, 1
    while True:
        run_dir = os.path.join(runs_dir, name)
        try:
            os.mkdir(run_dir)
        except FileExistsError:
            n += 1
            name = f"{run_name}-{n}"
            continue
        return run_dir, name


# The output locks of this process's runs, released (and their lock files removed) when it exits; the
# kernel drops them if it is killed.
_run_locks = contextlib.ExitStack()


atexit.register(_run_locks.close)


def hold_run(run_dir: str, args) -> None:
    """Holds the run's checkpoint, model and summary files against other processes until this one exits.

    Saving them later reuses the held locks (``fe_envs.atomic.output_lock``).

    Raises:
        OutputLockedError: another process holds one of them.
    """
    summary = getattr(args, "summary_path", None) or os.path.join(run_dir, "summary.json")
    outputs = [os.path.join(run_dir, CHECKPOINT_NAME), summary]
    if getattr(args, "exp_name", None):
        outputs.append(os.path.join(run_dir, f"{args.exp_name}.cleanrl_model"))
    _run_locks.enter_context(output_lock(*outputs))
