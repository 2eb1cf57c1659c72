"""The step budget, checkpoints, and resuming a run exactly where it stopped.

What is easy to get subtly wrong: a budget that silently rounds, a checkpoint half written when the job is
killed, a resumed run that restarts its step count or its random streams, a checkpoint loaded with
``pickle`` (which can execute code). A checkpoint is one ``torch.save`` file, written atomically and loaded
with ``weights_only=True``: tensors, numbers, strings, lists and dicts only.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
import torch

from fe_envs.atomic import atomic_path
from fe_envs.rl.tracking import RunLog

CHECKPOINT_FORMAT = "fe_envs.agent_checkpoint/1"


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
        "eval_wall_time_s": float(log.eval_wall_time_s),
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
    # Checkpoints written before wall time (or evaluation time) was recorded count it as 0.
    return RunLog(
        checkpoint["episodes"],
        checkpoint["eval_history"],
        float(checkpoint.get("wall_time_s", 0.0)),
        float(checkpoint.get("eval_wall_time_s", 0.0)),
    )
