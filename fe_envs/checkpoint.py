"""Run plumbing the agents in ``agents/`` share: the step budget, checkpoints, the episode log, the summary.

The algorithms stay in the agents (cleanrl-style single files); this module holds what both need around
them and that is easy to get subtly wrong: a budget that silently rounds, a checkpoint half written when the
job is killed, a resumed run that restarts its step count or its random streams, a checkpoint loaded with
``pickle`` (which can execute code). A checkpoint is one ``torch.save`` file, written atomically and loaded
with ``weights_only=True``: tensors, numbers, strings, lists and dicts only.

Runs never share a folder: each fresh run creates its own (``os.mkdir``, which fails if the folder exists;
a run started in the same second as another gets a suffix), and holds its outputs (the checkpoint, the
model, the summary) with ``fe_envs.atomic.output_lock`` while the process lives. A second run aimed at
them, such as a second ``--resume`` of a checkpoint a live run is resuming, fails in its first second.
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
import torch

from fe_envs.atomic import OutputLockedError, atomic_path, output_lock
from fe_envs.encoder import FunctionEncoder
from fe_envs.wrappers.pretrained import pretrained_path

CHECKPOINT_FORMAT = "fe_envs.agent_checkpoint/1"
CHECKPOINT_NAME = "checkpoint.pt"
# Arguments a resumed run may change: the budget and what only affects logging, evaluation and saving.
# Everything else (env, context, network, optimiser, schedules' other inputs) must match the checkpoint.
MAY_CHANGE_ON_RESUME = frozenset(
    {"total_timesteps", "num_iterations", "resume", "save_model", "checkpoint_every", "summary_path"}
    | {"runs_dir", "eval_every", "eval_episodes", "torch_threads", "cuda", "exp_name"}
    | {"capture_video", "track", "wandb_project_name", "wandb_entity", "eval_rounds"}
)


class Stateful(Protocol):
    def state_dict(self) -> dict: ...

    def load_state_dict(self, state_dict: dict) -> Any: ...


def plan_iterations(total_timesteps: int, steps_per_iteration: int, unit: str, done: int = 0) -> int:
    """The number of iterations of ``steps_per_iteration`` env steps that fit in ``total_timesteps``.

    Rounds down, and prints a notice when it does, so that the steps actually run are never a surprise.

    Args:
        total_timesteps: the budget in env steps (all environments together).
        steps_per_iteration: env steps per iteration (PPO: one rollout, ``num_envs * num_steps``).
        unit: what an iteration is, for the messages (``"update (2 envs x 10 steps)"``).
        done: iterations a resumed run has already completed; at least one more must fit.

    Raises:
        ValueError: the budget holds no whole iteration, or none beyond ``done``.
    """
    if steps_per_iteration < 1:
        raise ValueError(f"one {unit} must take at least 1 env step, got {steps_per_iteration}")
    n = total_timesteps // steps_per_iteration
    if n < 1:
        raise ValueError(
            f"--total-timesteps {total_timesteps} is smaller than one {unit} ="
            f" {steps_per_iteration} env steps: give at least {steps_per_iteration}"
        )
    if n <= done:
        raise ValueError(
            f"--total-timesteps {total_timesteps} holds {n} x {unit}, and the checkpoint has done {done}"
            f" ({done * steps_per_iteration} env steps): nothing is left to run; give at least"
            f" {(done + 1) * steps_per_iteration}"
        )
    if n * steps_per_iteration != total_timesteps:
        print(
            f"note: --total-timesteps {total_timesteps} is not a multiple of one {unit} ="
            f" {steps_per_iteration} env steps: running {n} x {unit} = {n * steps_per_iteration} env steps"
        )
    return n


def resume_seed(seed: int, global_step: int) -> int:
    """The seed a resumed run without an ``ActionHistory`` resets its environments with: new episodes,
    not a replay of the first ones."""
    return int(np.random.SeedSequence([seed, global_step]).generate_state(1)[0])


class ActionHistory:
    """Every action a run has sent to its vector env since its first reset, so that a resumed run
    continues exactly.

    The environments are deterministic given their reset seed and the actions, so replaying the actions
    from that reset puts them back in the state they had at the checkpoint, mid-episode, and hands the
    agent every transition again (a DQN refills its replay buffer from them): a checkpoint of a few bytes
    per step instead of the environments' and the buffer's state (frames: 5.6 GB). Replaying costs the
    environments' time alone, no learning, but every step since the first reset: minutes at 1M steps.

    ``seed`` is the seed of the reset the actions start from: the run's ``--seed``, or, for a run resumed
    from a checkpoint without a history, that resume's new-episode seed (``resume_seed``). The vector
    action space's random stream (uniform warm-up actions, epsilon draws) travels with the actions.

    Args:
        action_space: the vector env's ``action_space``.
        seed: the seed the envs were (or are about to be) reset with.
    """

    def __init__(self, action_space: gym.spaces.Space, seed: int) -> None:
        self.action_space, self.seed = action_space, seed
        self._actions = np.zeros((1024, *action_space.shape), action_space.dtype)
        self._n = 0

    @property
    def actions(self) -> np.ndarray:
        """(steps, *action_space.shape): every vector step's actions, in order (a view)."""
        return self._actions[: self._n]

    def append(self, actions: np.ndarray) -> None:
        """Records one vector step's actions (copied; the storage doubles when full)."""
        if self._n == len(self._actions):
            self._actions = np.concatenate([self._actions, np.zeros_like(self._actions)])
        self._actions[self._n] = actions
        self._n += 1

    def __len__(self) -> int:
        return self._n

    def state_dict(self) -> dict:
        return {
            "actions": torch.from_numpy(self.actions.copy()),
            "seed": self.seed,
            "space_rng": self.action_space.np_random.bit_generator.state,
        }

    def load_state_dict(self, state: dict) -> None:
        actions = state["actions"].cpu().numpy()
        self._actions = np.zeros((max(1024, 2 * len(actions)), *actions.shape[1:]), actions.dtype)
        self._actions[: len(actions)] = actions
        self._n = len(actions)
        self.seed = int(state["seed"])
        self.action_space.np_random.bit_generator.state = state["space_rng"]

    def replay(
        self,
        envs: gym.vector.VectorEnv,
        on_step: Callable[..., Any],
        on_reset: Callable[[Any, dict], Any] | None = None,
    ) -> Any:
        """Resets ``envs`` with ``seed`` and steps them through every recorded action.

        ``on_reset(obs, infos)`` is called after the reset and ``on_step(obs, actions, next_obs, rewards,
        terminations, truncations, infos)`` after each vector step, as the run's own loop saw them.
        Returns the last observation: the run's at the checkpoint. Does not touch the action space's
        random stream.
        """
        obs, infos = envs.reset(seed=self.seed)
        if on_reset is not None:
            on_reset(obs, infos)
        for actions in self.actions:
            next_obs, rewards, terminations, truncations, infos = envs.step(actions)
            on_step(obs, actions, next_obs, rewards, terminations, truncations, infos)
            obs = next_obs
        return obs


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


def load_run_encoder(args) -> tuple[FunctionEncoder | None, dict | None]:
    """With ``--context fe``, one FunctionEncoder (``--encoder-path``, or the one shipped for ``--env-id``)
    and a record of which file it was, for the summary; otherwise ``(None, None)``."""
    regularization = getattr(args, "encoder_regularization", None)
    if args.context != "fe":
        if regularization is not None:
            raise ValueError(
                f"--encoder-regularization is the FE coefficients' λ; received --context {args.context}"
            )
        return None, None
    path = args.encoder_path or pretrained_path(args.env_id)
    with open(path, "rb") as f:
        record = {"path": path, "sha256": hashlib.sha256(f.read()).hexdigest()}
    encoder = FunctionEncoder.load(path)
    if regularization is not None:
        if not (math.isfinite(regularization) and regularization > 0):
            raise ValueError(f"expected --encoder-regularization > 0, received {regularization!r}")
        if encoder.config["method"] != "least_squares":
            raise ValueError(
                f"--encoder-regularization sets a least-squares λ; the encoder {path} uses "
                f"{encoder.config['method']!r}"
            )
        encoder.config["regularization"] = float(regularization)
        record["regularization"] = float(regularization)
    return encoder, record


def save_checkpoint(
    path: str | os.PathLike,
    *,
    args: dict,
    run_name: str,
    global_step: int,
    iteration: int,
    objects: dict[str, Stateful],
    rng: np.random.Generator,
    log: RunLog,
    wall_time: float = 0.0,
) -> None:
    """Writes everything a run needs to continue to ``path``, atomically (a kill never leaves half a file).

    Args:
        path: the checkpoint file.
        args: the run's arguments (``dataclasses.asdict``), checked against the resuming command.
        run_name: the TensorBoard run, continued on resume.
        global_step: env steps taken so far (all environments).
        iteration: loop iterations completed (PPO updates, DQN vector steps).
        objects: name -> anything with ``state_dict`` (networks, optimisers, running statistics).
        rng: the run's numpy generator; torch's CPU (and CUDA) generator states are saved too.
        log: the episodes and evaluations so far, so that the final summary covers the whole run.
        wall_time: seconds the run has taken so far, over all its processes.
    """
    rng_state = {"numpy": rng.bit_generator.state, "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        rng_state["cuda"] = torch.cuda.get_rng_state_all()
    state = {
        "format": CHECKPOINT_FORMAT,
        "args": args,
        "run_name": run_name,
        "global_step": global_step,
        "iteration": iteration,
        "state_dicts": {name: obj.state_dict() for name, obj in objects.items()},
        "rng": rng_state,
        "episodes": log.episodes,
        "eval_history": log.eval_history,
        "wall_time_s": float(wall_time),
    }
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


_NO_DEFAULT = object()


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def load_checkpoint(
    path: str | os.PathLike, args: dict, device: torch.device | str = "cpu", defaults: dict | None = None
) -> dict:
    """Reads a checkpoint safely (``weights_only=True``: no pickled code runs) and checks it fits ``args``.

    An argument the checkpoint does not know (added to the agent after it was written) fits if it has
    its default in ``defaults``: the default is what the old code did.

    Raises:
        FileNotFoundError: no file at ``path``.
        ValueError: not an agent checkpoint (empty, truncated, another kind of file, or lacking a field),
            or made with arguments (other than those in ``MAY_CHANGE_ON_RESUME``) that differ from ``args``.
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"--resume {path}: no such file")
    if os.path.getsize(path) == 0:
        raise ValueError(f"--resume {path}: the file is empty, not a checkpoint")
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except Exception as error:  # torch raises several types for a damaged or foreign file
        raise ValueError(
            f"--resume {path}: not a readable checkpoint (truncated, damaged or another kind of file):"
            f" {type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}"
        ) from error
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        found = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise ValueError(f"--resume {path}: expected a checkpoint {CHECKPOINT_FORMAT!r}, got {found!r}")
    _check_fields(state, path)
    differ = [
        f"{_flag(key)} {state['args'].get(key)!r} (checkpoint) vs {value!r} (now)"
        for key, value in args.items()
        if key not in MAY_CHANGE_ON_RESUME
        and state["args"].get(key) != value
        and not (
            key not in state["args"] and defaults is not None and defaults.get(key, _NO_DEFAULT) == value
        )
    ]
    if differ:
        raise ValueError(
            f"--resume {path}: the run was made with other arguments: {'; '.join(differ)}. Only"
            f" {', '.join(_flag(k) for k in sorted(MAY_CHANGE_ON_RESUME - {'num_iterations'}))} may change"
            " when resuming"
        )
    return state


# What ``save_checkpoint`` writes, and the type each field must have.
_FIELDS: dict[str, type] = {
    "args": dict,
    "run_name": str,
    "global_step": int,
    "iteration": int,
    "state_dicts": dict,
    "rng": dict,
    "episodes": dict,
    "eval_history": list,
}


def _check_fields(state: dict, path: str | os.PathLike) -> None:
    """Raises ValueError naming the file and the field when a checkpoint lacks one or has the wrong type."""
    missing = [name for name in _FIELDS if name not in state]
    if missing:
        raise ValueError(f"--resume {path}: a damaged checkpoint: it lacks the field(s) {missing}")
    for name, kind in _FIELDS.items():
        value = state[name]
        if not isinstance(value, kind) or isinstance(value, bool):
            raise ValueError(
                f"--resume {path}: a damaged checkpoint: {name!r} must be of type {kind.__name__},"
                f" got {type(value).__name__}"
            )
        if kind is int and value < 0:
            raise ValueError(f"--resume {path}: a damaged checkpoint: {name!r} must be >= 0, got {value}")
    rng_missing = [name for name in ("numpy", "torch") if name not in state["rng"]]
    if rng_missing:
        raise ValueError(f"--resume {path}: a damaged checkpoint: 'rng' lacks {rng_missing}")
    episode_missing = [name for name in RunLog().episodes if name not in state["episodes"]]
    if episode_missing:
        raise ValueError(f"--resume {path}: a damaged checkpoint: 'episodes' lacks {episode_missing}")


def restore(checkpoint: dict, objects: dict[str, Stateful], rng: np.random.Generator) -> RunLog:
    """Loads every object's state (strictly: same keys and shapes) and the random streams; returns the log."""
    missing = set(objects) ^ set(checkpoint["state_dicts"])
    if missing:
        raise ValueError(f"checkpoint holds {sorted(checkpoint['state_dicts'])}, expected {sorted(objects)}")
    for name, obj in objects.items():
        obj.load_state_dict(checkpoint["state_dicts"][name])
    rng.bit_generator.state = checkpoint["rng"]["numpy"]
    torch.set_rng_state(checkpoint["rng"]["torch"].cpu())
    if "cuda" in checkpoint["rng"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([s.cpu() for s in checkpoint["rng"]["cuda"]])
    # Checkpoints written before wall time was recorded count their processes' time as 0.
    return RunLog(
        checkpoint["episodes"], checkpoint["eval_history"], float(checkpoint.get("wall_time_s", 0.0))
    )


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
) -> None:
    """Writes the run's JSON summary atomically.

    ``global_step`` is the env steps the run actually took, resumed parts included (the budget may have
    been rounded down to whole iterations). ``wall_time_s`` is the whole run's: this process's
    ``process_wall_time_s`` plus, for a resumed run, the earlier processes' time up to the checkpoint
    resumed from (their time after it is lost with them); ``sps`` is this process's, over the
    ``global_step - start_step`` steps it took.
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
        "eval": final_eval,
        "eval_history": log.eval_history,
        "encoder": encoder,
        "episodes": log.episodes,
    }
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        json.dump(summary, f, indent=2)
    print(f"summary written to {path}")
