"""Plumbing the agents in ``agents/`` share: their common arguments, env construction, evaluation, the run.

The algorithms stay in the agents (cleanrl-style single files). Their environments are built from the
catalog (``fe_envs.catalog``): the kwargs an id trains with, its evaluation splits, and which of the
agent's arguments the env takes, so no agent branches on an env id. Checkpoints, the budget and the
summary are ``fe_envs.checkpoint``'s; ``Run`` ties them together for one process's run. What only goal
families need (relabelling, every-goal evaluation) is in ``fe_envs.agent_goals``; what only tag needs
(every-runner evaluation, reference taggers) in ``fe_envs.agent_runners``.
"""

from __future__ import annotations

import atexit
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import MISSING, asdict, dataclass, field, fields
from typing import Any, Literal

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode

from fe_envs import checkpoint as ckpt
from fe_envs.catalog import family_of
from fe_envs.contexts import TRANSFORMER_EXAMPLES
from fe_envs.encoder import FunctionEncoder
from fe_envs.wrappers import with_context

EVAL_SEED_OFFSET = 1_000_003
"""Evaluation episodes are reset with ``seed + EVAL_SEED_OFFSET``: they never reuse a training seed."""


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
    a transformer over the reset's examples trained with the RL loss (fe_envs.contexts; PPO on tag,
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


def env_kwargs(args: Any, env_id: str, kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The ``gym.make`` arguments of one of the agent's envs: ``kwargs``, then what ``args`` sets.

    Example data is only read at reset, by the encoder or the transformer, so it is turned off
    (``n_example_points=0``) unless the context is ``fe`` from examples or ``transformer`` (default
    ``fe_envs.contexts.TRANSFORMER_EXAMPLES`` points, rounded down to a square where the family needs
    one: 196 on Ms. Pac-Man's grid; for ``fe``: the family's ``agent_example_points`` where it sets one,
    200 on tag, else the env's default); ``--n-example-points`` and ``--max-episode-steps`` apply where
    given, and the family's ``agent_options`` (e.g. ``obs_type``) are taken from ``args``.
    """
    family = family_of(env_id)
    out = dict(kwargs)
    out.update({name: getattr(args, name) for name in family.agent_options if hasattr(args, name)})
    if args.context == "transformer":
        default = math.isqrt(TRANSFORMER_EXAMPLES) ** 2 if family.square_examples else TRANSFORMER_EXAMPLES
        out["n_example_points"] = default if args.n_example_points is None else args.n_example_points
    elif not (args.context == "fe" and args.context_source == "examples"):
        out["n_example_points"] = 0
    elif args.n_example_points is not None:
        out["n_example_points"] = args.n_example_points
    elif family.agent_example_points is not None:
        out["n_example_points"] = family.agent_example_points
    if args.max_episode_steps is not None:
        out["max_episode_steps"] = args.max_episode_steps
    return out


def make_env(
    env_id: str,
    args: Any,
    encoder: Any,
    kwargs: Mapping[str, Any],
    action_wrappers: Callable[[gym.Env], gym.Env] | None = None,
    video_dir: str | None = None,
) -> Callable[[], gym.Env]:
    """A thunk making one environment with the whole wrapper stack, for ``SyncVectorEnv``.

    The stack: ``gym.make`` (with ``env_kwargs``), the context wrapper for ``args.context`` (appended to
    vector observations; beside image ones, which cannot take a vector appended, in a Dict),
    ``RecordEpisodeStatistics`` per env (robust to any vector autoreset mode), then ``action_wrappers``
    (PPO rescales its actions).

    Args:
        env_id: a catalog id.
        args: the agent's ``Args`` (``context``, ``context_source``, ``n_example_points``,
            ``max_episode_steps`` and the family's ``agent_options`` are read).
        encoder: the ``FunctionEncoder`` shared by every env (``--context fe``), else None.
        kwargs: ``gym.make`` arguments of this env (the training kwargs or a split's).
        action_wrappers: applied last, to the finished stack.
        video_dir: record this env's episodes there (``RecordVideo`` on the raw env; cleanrl's
            ``--capture-video``), or None.
    """

    def thunk() -> gym.Env:
        if video_dir is None:
            env = gym.make(env_id, **env_kwargs(args, env_id, kwargs))
        else:
            env = gym.make(env_id, render_mode="rgb_array", **env_kwargs(args, env_id, kwargs))
            env = gym.wrappers.RecordVideo(env, video_dir, disable_logger=True)
        fe_kwargs = {"encoder": encoder, "source": args.context_source} if args.context == "fe" else {}
        # The transformer reads the reset's examples from info: the observation stays the env's own.
        env = with_context(env, "none" if args.context == "transformer" else args.context, **fe_kwargs)
        env = gym.wrappers.RecordEpisodeStatistics(env)
        return action_wrappers(env) if action_wrappers is not None else env

    return thunk


def make_vec(
    env_id: str,
    n: int,
    args: Any,
    encoder: Any,
    kwargs: Mapping[str, Any],
    action_wrappers: Callable[[gym.Env], gym.Env] | None = None,
    video_dir: str | None = None,
) -> gym.vector.SyncVectorEnv:
    """``n`` copies of ``make_env``'s env in a SyncVectorEnv with SAME_STEP autoreset: a finished
    episode's last observation and info come in ``final_obs`` / ``final_info``. ``video_dir``: the
    first env's episodes are recorded there."""
    return gym.vector.SyncVectorEnv(
        [
            make_env(env_id, args, encoder, kwargs, action_wrappers, video_dir if i == 0 else None)
            for i in range(n)
        ],
        autoreset_mode=AutoresetMode.SAME_STEP,
    )


def make_run_envs(
    args: Any,
    encoder: Any,
    action_wrappers: Callable[[gym.Env], gym.Env] | None = None,
    with_eval: bool = True,
    run_dir: str | None = None,
) -> tuple[gym.vector.SyncVectorEnv, dict[str, gym.vector.SyncVectorEnv]]:
    """The training envs (``args.num_envs``, the family's ``train_kwargs``) and one vector env of
    ``args.eval_episodes`` envs per evaluation split of ``args.env_id`` (split name -> envs; none
    without ``with_eval``, for an agent that evaluates with ``agent_goals.goal_evaluations`` instead). With
    ``args.capture_video``, the first training env's episodes are recorded in ``<run_dir>/videos``."""
    family = family_of(args.env_id)
    video_dir = os.path.join(run_dir, "videos") if args.capture_video and run_dir else None
    envs = make_vec(
        args.env_id, args.num_envs, args, encoder, family.train_kwargs, action_wrappers, video_dir
    )
    splits = (family.eval_splits or {"train": (None, {})}) if with_eval else {}
    eval_envs = {
        name: make_vec(split_id or args.env_id, args.eval_episodes, args, encoder, kwargs, action_wrappers)
        for name, (split_id, kwargs) in splits.items()
    }
    return envs, eval_envs


def observation_layout(envs: gym.vector.VectorEnv) -> tuple[gym.spaces.Box, tuple[int, int]]:
    """``(base space, (base dim, context dim))`` of a vector env of ``make_env``'s stack: the env's own
    observation space and how many numbers of each observation are the env's and the context's."""
    base_space = envs.envs[0].unwrapped.observation_space
    space = envs.single_observation_space
    if isinstance(space, gym.spaces.Dict):
        ctx_dim = int(space["context"].shape[0])
    else:
        ctx_dim = int(space.shape[0]) - int(np.prod(base_space.shape)) if len(space.shape) == 1 else 0
    return base_space, (int(np.prod(base_space.shape)), ctx_dim)


def split_obs(obs: Any, base_dim: int, ctx_dim: int) -> tuple[np.ndarray, np.ndarray]:
    """A batch of observations as (base observation, context): a Dict, or the wrappers' concatenation."""
    if isinstance(obs, dict):
        return np.asarray(obs["observation"]), np.asarray(obs["context"], np.float32)
    obs = np.asarray(obs)
    if ctx_dim == 0:
        return obs, np.zeros((len(obs), 0), np.float32)
    return obs[:, :base_dim], obs[:, base_dim:].astype(np.float32)


def evaluate(envs: gym.vector.VectorEnv, seed: int, act: Callable[[Any], np.ndarray]) -> dict[str, float]:
    """One episode in every sub-env, reset with ``seed`` (the same tasks every time), acting with
    ``act(observations)``: mean and std of the returns, mean length, and, where the env reports
    ``is_success`` and ``distance``, the success rate and mean final distance."""
    obs, _ = envs.reset(seed=seed)
    n = envs.num_envs
    returns, lengths = np.full(n, np.nan), np.zeros(n)
    success, distance = np.full(n, np.nan), np.full(n, np.nan)
    while np.isnan(returns).any():
        obs, _, _, _, infos = envs.step(act(obs))
        final = infos.get("final_info", {})
        for i in np.flatnonzero(final.get("_episode", [])):
            if np.isnan(returns[i]):
                returns[i], lengths[i] = final["episode"]["r"][i], final["episode"]["l"][i]
                if "is_success" in final:
                    success[i], distance[i] = final["is_success"][i], final["distance"][i]
    result = {
        "return": float(returns.mean()),
        "return_std": float(returns.std()),
        "length": float(lengths.mean()),
    }
    if not np.isnan(success).any():
        result.update(success_rate=float(success.mean()), final_distance=float(distance.mean()))
    return result


def load_resumed(args: Any) -> tuple[torch.device, dict | None, int]:
    """``(device, checkpoint, iterations done)``: the checkpoint of ``--resume`` (checked against
    ``args``), or None and 0 for a fresh run."""
    device = torch.device("cuda" if torch.cuda.is_available() and args.cuda else "cpu")
    defaults = {f.name: f.default for f in fields(args) if f.default is not MISSING}
    resumed = ckpt.load_checkpoint(args.resume, asdict(args), device, defaults) if args.resume else None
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
    log: ckpt.RunLog = field(default_factory=ckpt.RunLog)
    start_step: int = 0
    start_time: float = 0.0

    @classmethod
    def start(cls, args: Any, device: torch.device, resumed: dict | None) -> Run:
        """Opens the TensorBoard run, seeds numpy (``rng``) and torch, sets torch's threads and loads
        the encoder (one instance, shared by every env, training and evaluation)."""
        run_dir, run_name, writer = ckpt.open_run(args, resumed)
        rng = np.random.default_rng(args.seed)
        torch.manual_seed(args.seed)
        torch.set_num_threads(args.torch_threads)
        encoder, record = ckpt.load_run_encoder(args)
        return cls(args, device, resumed, run_dir, run_name, writer, rng, encoder, record)

    def restore(self, objects: dict[str, ckpt.Stateful]) -> tuple[int, int]:
        """Continues the checkpoint's objects, random streams and log (if resuming) and starts the clock.

        Returns:
            ``(global_step, env_seed)``: the steps already taken, and the seed to reset the envs with.
            An agent whose checkpoint holds an ``ActionHistory`` replays it instead (the envs continue
            mid-episode); for a checkpoint without one, ``env_seed`` starts new episodes from a seed of
            their own (the interrupted episodes are lost).
        """
        if self.resumed is not None:
            self.log = ckpt.restore(self.resumed, objects, self.rng)
            self.start_step = self.resumed["global_step"]
        self.start_time = time.time()
        seed = self.args.seed
        return self.start_step, ckpt.resume_seed(seed, self.start_step) if self.resumed else seed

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

    def save(self, global_step: int, iteration: int, objects: dict[str, ckpt.Stateful]) -> None:
        """Writes ``<run_dir>/checkpoint.pt`` (see ``fe_envs.checkpoint.save_checkpoint``)."""
        ckpt.save_checkpoint(
            os.path.join(self.run_dir, ckpt.CHECKPOINT_NAME), args=asdict(self.args), run_name=self.run_name,
            global_step=global_step, iteration=iteration, objects=objects, rng=self.rng, log=self.log,
            wall_time=self.log.earlier_wall_time_s + time.time() - self.start_time,
        )  # fmt: skip

    def finish(
        self,
        model: torch.nn.Module,
        global_step: int,
        final_eval: dict | None,
        envs: Iterable[gym.vector.VectorEnv],
    ) -> None:
        """Saves the model (``--save-model``), writes the JSON summary and closes ``envs`` and the logs."""
        wall_time = time.time() - self.start_time
        self.writer.add_scalar("charts/SPS", int((global_step - self.start_step) / wall_time), global_step)
        if self.args.save_model:
            ckpt.save_model(self.run_dir, self.args.exp_name, model)
        ckpt.write_summary(
            self.args.summary_path or os.path.join(self.run_dir, "summary.json"), args=asdict(self.args),
            run_name=self.run_name, global_step=global_step, start_step=self.start_step, wall_time=wall_time,
            final_eval=final_eval, log=self.log, encoder=self.encoder_record, resumed_from=self.args.resume,
        )  # fmt: skip
        for vector_env in envs:
            vector_env.close()
        self.writer.close()


def stack_observations(observations: list[Any]) -> Any:
    """Single-env observations as one batch, as a vector env gives them (a Dict: a dict of batches)."""
    if isinstance(observations[0], dict):
        return {key: np.stack([o[key] for o in observations]) for key in observations[0]}
    return np.stack(observations)
