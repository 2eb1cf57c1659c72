"""Plumbing the agents in ``agents/`` share: their common arguments, env construction, evaluation, the run.

The algorithms stay in the agents (cleanrl-style single files). Their environments are built from the
catalog (``fe_envs.catalog``): the kwargs an id trains with, its evaluation splits, and which of the
agent's arguments the env takes, so no agent branches on an env id. Checkpoints, the budget and the
summary are ``fe_envs.checkpoint``'s; ``Run`` ties them together for one process's run.
"""

from __future__ import annotations

import math
import os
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


def env_kwargs(args: Any, env_id: str, kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The ``gym.make`` arguments of one of the agent's envs: ``kwargs``, then what ``args`` sets.

    Example data is only read at reset, by the encoder or the transformer, so it is turned off
    (``n_example_points=0``) unless the context is ``fe`` from examples or ``transformer`` (default
    ``fe_envs.contexts.TRANSFORMER_EXAMPLES`` points, rounded down to a square where the family needs
    one: 196 on Ms. Pac-Man's grid); ``--n-example-points`` and ``--max-episode-steps`` apply where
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
    without ``with_eval``, for an agent that evaluates with ``goal_evaluations`` instead). With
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


# Goal families (fe/MsPacmanGoal): the goal sets, the step reward for other goals, every-goal evaluation.
def split_goals(env_id: str, kwargs: Mapping[str, Any]) -> np.ndarray | None:
    """The goals, (G, 2) pixels, that an env of ``env_id`` made with ``kwargs`` draws from; None for a
    family without a goal set (only Ms. Pac-Man has one)."""
    if family_of(env_id).name != "ms_pacman_goal":
        return None
    from fe_envs.envs._pacman_goals import load_goal_set

    return load_goal_set().select(kwargs.get("goal_set", "train"))


def evaluation_goals(env_id: str) -> dict[str, np.ndarray] | None:
    """Every goal of every evaluation split of ``env_id`` (split -> (G, 2) pixels), each evaluated once:
    the same goals for every variant, seed and evaluation. None for a family without a goal set."""
    family = family_of(env_id)
    if split_goals(env_id, {}) is None:
        return None
    return {name: split_goals(env_id, kwargs) for name, (_, kwargs) in family.eval_splits.items()}


def step_goal_info(infos: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """``(position (n, 2) pixels, caught (n,))`` after a vector step of a goal env: what relabelling
    stores. Under SAME_STEP autoreset an ended episode's step is in ``final_info`` (``infos`` holds the
    next episode's reset there)."""
    position = np.array(infos["position"], np.float32)
    caught = np.array(infos["caught"], bool)
    final = infos.get("final_info", {})
    for i in np.flatnonzero(infos.get("_final_info", [])):
        position[i], caught[i] = final["position"][i], final["caught"][i]
    return position, caught


class GoalRelabeller:
    """What stored transitions of fe/MsPacmanGoal would have been with other goals: the step's reward,
    its termination (success or capture) and the context the agent would have seen.

    The reward is the env's (``MsPacmanGoalEnv.step``; the tests replay the actions with the other goal
    and compare): with p the position after the step and g the goal, scaled by 1/170,
    r = -|p - g|_1 + 1[success] - 1[caught] (1 + capture_steps |p - g|_1), success = Chebyshev distance
    <= 6 px and not caught. A goal's context depends on the goal alone, so it is computed once per goal
    (``from_env``: the function-encoder coefficients of the env's own example data, or the oracle's
    scaled goal) and looked up. A learned context (``--context transformer``) is a function of the
    goal's example set instead, which ``examples`` keeps for the agent's network to read.

    Args:
        goals: (G, 2) goals in pixels.
        contexts: (G, C) the context of each goal (C = 0 for no context).
        capture_steps: the env's ``capture_steps``.
        device: where the returned tensors live.
        examples: None, or each goal's example set from a reset: x (G, e, n), y (G, e, m).
    """

    def __init__(
        self,
        goals: np.ndarray,
        contexts: np.ndarray,
        capture_steps: int,
        device: torch.device,
        examples: tuple[np.ndarray, np.ndarray] | None = None,
    ):
        from fe_envs.envs._pacman_goals import POSITION_SCALE

        if goals.ndim != 2 or goals.shape[1] != 2 or len(contexts) != len(goals):
            raise ValueError(
                f"expected goals (G, 2) and contexts (G, C); received {goals.shape} and {contexts.shape}"
            )
        if examples is not None and not (len(examples[0]) == len(examples[1]) == len(goals)):
            raise ValueError(
                f"expected one example set per goal ({len(goals)}); received {[len(e) for e in examples]}"
            )
        self.examples = (
            None
            if examples is None
            else tuple(torch.as_tensor(e, dtype=torch.float32, device=device) for e in examples)
        )
        self.goals = torch.as_tensor(goals, dtype=torch.float64, device=device)
        # The env's task: the goal scaled, in float32, as info["task"] holds it.
        self.tasks = torch.as_tensor((goals * POSITION_SCALE).astype(np.float32), device=device).double()
        self.contexts = torch.as_tensor(contexts, dtype=torch.float32, device=device)
        self.capture_steps = capture_steps

    @classmethod
    def from_env(
        cls, env: gym.Env, goals: np.ndarray, context_of: Callable[[Any], np.ndarray], device: torch.device
    ) -> GoalRelabeller:
        """Resets ``env`` (the agent's wrapper stack) once per goal and reads each goal's context from the
        first observation with ``context_of(obs) -> (C,)``, and its example set from the reset's info
        where it has one (``function_data``); the env is closed afterwards."""
        from fe_envs.contexts import examples_of

        contexts, examples = [], []
        for goal in goals:
            obs, info = env.reset(options={"goal": (float(goal[0]), float(goal[1]))})
            contexts.append(np.asarray(context_of(obs), np.float32))
            if "function_data" in info:
                examples.append(examples_of(info))
        capture_steps = int(env.unwrapped.capture_steps)
        env.close()
        sets = (np.stack([x for x, _ in examples]), np.stack([y for _, y in examples])) if examples else None
        return cls(np.asarray(goals, np.float64), np.stack(contexts), capture_steps, device, sets)

    def __len__(self) -> int:
        return len(self.goals)

    def __call__(
        self, position: torch.Tensor, caught: torch.Tensor, goal_index: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Every (transition, goal) pair of a batch.

        Args:
            position: (B, 2) pixels after each step.
            caught: (B,) whether she was caught on it.
            goal_index: (K,) indices into ``goals``.

        Returns:
            ``(reward (B, K), terminated (B, K), context (K, C))``, float32.
        """
        from fe_envs.envs._pacman_goals import POSITION_SCALE, SUCCESS_RADIUS, goal_reward
        from fe_envs.envs.ms_pacman_goal import DEATH_PENALTY, GOAL_BONUS

        p = position.double()[:, None, :]  # (B, 1, 2), against (K, 2) goals
        scaled = p * POSITION_SCALE
        task = self.tasks[goal_index]
        # The env stores the dense term as float32 (info["function_sample"]["y"]) and adds the rest.
        dense = goal_reward(scaled[..., 0], scaled[..., 1], task[:, 0], task[:, 1]).float().double()
        caught = caught.bool()[:, None]
        success = ((p - self.goals[goal_index]).abs().amax(-1) <= SUCCESS_RADIUS) & ~caught
        reward = dense + GOAL_BONUS * success + caught * (DEATH_PENALTY + self.capture_steps * dense)
        return reward.float(), (success | caught).float(), self.contexts[goal_index]


def stack_observations(observations: list[Any]) -> Any:
    """Single-env observations as one batch, as a vector env gives them (a Dict: a dict of batches)."""
    if isinstance(observations[0], dict):
        return {key: np.stack([o[key] for o in observations]) for key in observations[0]}
    return np.stack(observations)


class GoalEvaluation:
    """Every goal of one split, one episode each, in ``n_envs`` envs stepped together.

    The env is deterministic given the goal, so one episode per goal (per seed of the agent) measures
    the policy on it; ``episodes`` keeps the last evaluation's per-goal results, in goal order.

    Args:
        thunk: makes one env (``make_env``).
        goals: (G, 2) the goals in pixels.
        n_envs: envs stepped together (at most G).
    """

    def __init__(self, thunk: Callable[[], gym.Env], goals: np.ndarray, n_envs: int) -> None:
        if len(goals) == 0 or n_envs < 1:
            raise ValueError(f"expected goals and n_envs >= 1; received {len(goals)} goals, n_envs {n_envs}")
        self.goals = np.asarray(goals, np.float64)
        self.envs = [thunk() for _ in range(min(n_envs, len(goals)))]
        self.episodes: list[dict[str, Any]] = []

    def run(self, act: Callable[[Any, list[dict]], np.ndarray], seed: int) -> dict[str, float]:
        """One episode per goal, acting with ``act(batch of observations, the episodes' reset infos)``
        (the infos hold the example data a learned context reads); each env is first reset with
        ``seed + i`` (sticky actions, if any, draw from it).

        Returns:
            The mean and std of the returns, the mean length, the success rate and the mean final
            distance (Chebyshev, pixels) over the goals.
        """
        queue = iter(range(len(self.goals)))
        slots: list[list | None] = [None] * len(self.envs)
        obs: list[Any] = [None] * len(self.envs)
        reset_infos: list[dict] = [{}] * len(self.envs)
        done: dict[int, dict[str, Any]] = {}

        def start(j: int, reset_seed: int | None) -> None:
            i = next(queue, None)
            slots[j] = None if i is None else [i, 0.0, 0]
            if i is not None:
                goal = (float(self.goals[i, 0]), float(self.goals[i, 1]))
                obs[j], reset_infos[j] = self.envs[j].reset(seed=reset_seed, options={"goal": goal})

        for j in range(len(self.envs)):
            start(j, seed + j)
        while active := [j for j in range(len(self.envs)) if slots[j] is not None]:
            actions = act(stack_observations([obs[j] for j in active]), [reset_infos[j] for j in active])
            for action, j in zip(actions, active, strict=True):
                obs[j], reward, terminated, truncated, info = self.envs[j].step(int(action))
                slots[j][1] += float(reward)
                slots[j][2] += 1
                if terminated or truncated:
                    i, ret, length = slots[j]
                    done[i] = {
                        "goal": self.goals[i].tolist(), "return": ret, "length": length,
                        "success": bool(info["is_success"]), "distance": float(info["distance"]),
                    }  # fmt: skip
                    start(j, None)
        self.episodes = [done[i] for i in range(len(self.goals))]
        returns = np.array([e["return"] for e in self.episodes])
        return {
            "return": float(returns.mean()),
            "return_std": float(returns.std()),
            "length": float(np.mean([e["length"] for e in self.episodes])),
            "success_rate": float(np.mean([e["success"] for e in self.episodes])),
            "final_distance": float(np.mean([e["distance"] for e in self.episodes])),
        }

    def close(self) -> None:
        for env in self.envs:
            env.close()


def goal_evaluations(args: Any, encoder: Any) -> dict[str, GoalEvaluation] | None:
    """For a goal family: one ``GoalEvaluation`` per evaluation split over ``evaluation_goals``, with
    ``args.eval_episodes`` envs stepped together; None for any other family."""
    goals = evaluation_goals(args.env_id)
    if goals is None:
        return None
    splits = family_of(args.env_id).eval_splits
    return {
        name: GoalEvaluation(make_env(split_id or args.env_id, args, encoder, kwargs), goals[name],
                             args.eval_episodes)
        for name, (split_id, kwargs) in splits.items()
    }  # fmt: skip


def make_relabeller(
    args: Any, encoder: Any, context_of: Callable[[Any], np.ndarray], device: torch.device
) -> GoalRelabeller | None:
    """The ``GoalRelabeller`` over the training goals of ``args.env_id`` for ``--relabel-goals`` K > 1
    (None for K <= 1), with each goal's context read from a fresh env of the agent's wrapper stack.

    Raises:
        ValueError: for a family without goals, or ``--context-source online`` (its context changes
            within an episode, so it is no function of the goal).
    """
    if args.relabel_goals <= 1:
        return None
    family = family_of(args.env_id)
    goals = split_goals(args.env_id, family.train_kwargs)
    if goals is None:
        raise ValueError(
            f"--relabel-goals {args.relabel_goals} needs a goal env (fe/MsPacmanGoal-*); received "
            f"--env-id {args.env_id}: pass --relabel-goals 0"
        )
    if args.context == "fe" and args.context_source != "examples":
        raise ValueError(
            "--relabel-goals needs each goal's context, which --context-source online does not give "
            f"(it changes within the episode); received --context-source {args.context_source}"
        )
    env = make_env(args.env_id, args, encoder, family.train_kwargs)()
    return GoalRelabeller.from_env(env, goals, context_of, device)


# Runner families (fe/TagPO): every runner of a split, equally often, and the hand-made references on
# exactly those episodes.
def toward(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Tag's full-strength action (5,) in [0, 1] from ``position`` straight at ``target`` (both (2,))."""
    delta = np.asarray(target, np.float64) - np.asarray(position, np.float64)
    unit = delta / max(float(np.linalg.norm(delta)), 1e-9)
    return np.array([0.0, max(unit[0], 0), max(-unit[0], 0), max(unit[1], 0), max(-unit[1], 0)], np.float32)


def runner_path(env: gym.Env, runner: int, steps: int) -> np.ndarray:
    """The positions (steps, 2) of league runner ``runner`` after each step from the centre: the same in
    every episode, since runners never see the tagger (the env's own league and physics replayed)."""
    from fe_envs.envs._tag_physics import TagGame

    league, game, path = env.unwrapped.league, TagGame(), []
    for _ in range(steps):
        action = league.actions(runner, game.pos[1][None].astype(np.float32))[0]
        game.step(np.zeros(5), action.astype(np.float64))
        path.append(game.pos[1].copy())
    return np.array(path)


REFERENCES = ("stand_still", "region", "pursuer")
"""Tag's reference taggers (fe_envs/assets/tag/README.md): staying at the centre (knows nothing), heading
for the runner's mean position and hovering there (needs its identity), the pursuer that sees it."""


class RunnerEvaluation:
    """Every runner of one tag split, ``rounds`` episodes each, in ``n_envs`` envs stepped together.

    The episodes are fixed: runner ``runners[i]`` in round ``k`` is episode ``e = k * len(runners) + i``,
    reset with ``seed + e`` (which draws its example points) and ``options={"adversary": runners[i]}``,
    so every variant of a seed plays the same episodes whatever ``n_envs``. The reference taggers
    (``REFERENCES``) play the same episodes in ``raw`` (the bare env) and are stored beside the agent's
    results; ``episodes`` keeps the last evaluation's per-episode results, in episode order.

    Args:
        thunk: makes one env of the agent's stack (``make_env``).
        raw: makes the bare env of the split (no wrappers but the time limit), for the references.
        rounds: episodes per runner.
        n_envs: envs stepped together (at most the number of episodes).
    """

    def __init__(
        self, thunk: Callable[[], gym.Env], raw: Callable[[], gym.Env], rounds: int, n_envs: int
    ) -> None:
        if rounds < 1 or n_envs < 1:
            raise ValueError(f"expected rounds >= 1 and n_envs >= 1; received {rounds} and {n_envs}")
        self.raw = raw()
        self.runners = tuple(int(i) for i in self.raw.unwrapped.adversary_ids)
        self.plan = [runner for _ in range(rounds) for runner in self.runners]
        self.envs = [thunk() for _ in range(min(n_envs, len(self.plan)))]
        self.episodes: list[dict[str, Any]] = []
        self._references: dict[int, dict[str, float]] = {}

    def run(self, act: Callable[[Any, list[dict]], np.ndarray], seed: int) -> dict[str, float]:
        """Plays every episode, acting with ``act(batch of observations, the episodes' reset infos)``.

        Returns:
            Over the episodes: the mean and std of the returns and the mean length; each runner's mean
            return (``return/runner_<i>``); and each reference's mean return on the same episodes
            (``reference/<name>``).
        """
        queue = iter(range(len(self.plan)))
        slots: list[list | None] = [None] * len(self.envs)
        obs: list[Any] = [None] * len(self.envs)
        reset_infos: list[dict | None] = [None] * len(self.envs)
        done: dict[int, dict[str, Any]] = {}

        def start(j: int) -> None:
            e = next(queue, None)
            slots[j] = None if e is None else [e, 0.0, 0]
            if e is not None:
                obs[j], reset_infos[j] = self.envs[j].reset(
                    seed=seed + e, options={"adversary": self.plan[e]}
                )

        for j in range(len(self.envs)):
            start(j)
        while active := [j for j in range(len(self.envs)) if slots[j] is not None]:
            actions = act(stack_observations([obs[j] for j in active]), [reset_infos[j] for j in active])
            for action, j in zip(actions, active, strict=True):
                obs[j], reward, terminated, truncated, _ = self.envs[j].step(action)
                slots[j][1] += float(reward)
                slots[j][2] += 1
                if terminated or truncated:
                    e, ret, length = slots[j]
                    done[e] = {"runner": self.plan[e], "seed": seed + e, "return": ret, "length": length}
                    start(j)
        self.episodes = [done[e] for e in range(len(self.plan))]
        returns = np.array([e["return"] for e in self.episodes])
        result = {
            "return": float(returns.mean()),
            "return_std": float(returns.std()),
            "length": float(np.mean([e["length"] for e in self.episodes])),
        }
        for runner in self.runners:
            result[f"return/runner_{runner}"] = float(returns[np.array(self.plan) == runner].mean())
        if seed not in self._references:
            self._references[seed] = self.references(seed)
        return {**result, **{f"reference/{name}": v for name, v in self._references[seed].items()}}

    def references(self, seed: int) -> dict[str, float]:
        """Each reference tagger's mean return over this evaluation's episodes (same runners, same seeds)."""
        steps = self.raw.spec.max_episode_steps
        paths = {runner: runner_path(self.raw, runner, steps) for runner in self.runners}
        totals = dict.fromkeys(REFERENCES, 0.0)
        for e, runner in enumerate(self.plan):
            path = paths[runner]
            acting_from = np.concatenate([np.zeros((1, 2)), path[:-1]])  # where it is when the tagger acts
            region = path.mean(axis=0)
            for name in REFERENCES:
                pos, _ = self.raw.reset(seed=seed + e, options={"adversary": runner})
                for t in range(steps):
                    target = {"region": region, "pursuer": acting_from[t]}.get(name)
                    action = np.zeros(5, np.float32) if target is None else toward(pos, target)
                    pos, reward, terminated, truncated, _ = self.raw.step(action)
                    totals[name] += float(reward)
                    if terminated or truncated:
                        break
        return {name: total / len(self.plan) for name, total in totals.items()}

    def close(self) -> None:
        for env in [*self.envs, self.raw]:
            env.close()


def runner_evaluations(
    args: Any, encoder: Any, action_wrappers: Callable[[gym.Env], gym.Env] | None = None
) -> dict[str, RunnerEvaluation] | None:
    """For the tag family: one ``RunnerEvaluation`` per evaluation split, ``args.eval_rounds`` episodes
    per runner, ``args.eval_episodes`` envs stepped together; None for any other family."""
    family = family_of(args.env_id)
    if family.entry_point != "fe_envs.envs.tag:TagPOEnv":  # every league version
        return None
    out = {}
    for name, (split_id, kwargs) in family.eval_splits.items():
        env_id = split_id or args.env_id
        raw_kwargs = {**kwargs, "n_example_points": 0}
        if args.max_episode_steps is not None:
            raw_kwargs["max_episode_steps"] = args.max_episode_steps
        out[name] = RunnerEvaluation(
            make_env(env_id, args, encoder, kwargs, action_wrappers),
            lambda env_id=env_id, raw_kwargs=raw_kwargs: gym.make(env_id, **raw_kwargs),
            args.eval_rounds,
            args.eval_episodes,
        )
    return out
