"""An agent's environments from the catalog: the whole wrapper stack, the evaluation splits, the encoder.

Which kwargs an id trains with, its evaluation splits and which of the agent's arguments the env takes are
the catalog's (``fe_envs.catalog``), so no agent branches on an env id.
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from fe_envs.catalog import family_of
from fe_envs.encoder import FunctionEncoder
from fe_envs.rl.learned_context import TRANSFORMER_EXAMPLES
from fe_envs.wrappers import with_context
from fe_envs.wrappers.pretrained import pretrained_path

STATISTICS_SEEDS = 5_000_000
"""``--encoder-regularization`` refits the coefficient statistics on training tasks reset with seeds from
here on (apart from every run's and every evaluation split's seeds)."""
STATISTICS_FUNCTIONS, STATISTICS_POINTS = 256, 1000
"""Training tasks and example points per task of that refit (the recipe's: up to 1000 of each)."""
EVAL_SEED_OFFSET = 1_000_003
"""Evaluation episodes are reset with ``seed + EVAL_SEED_OFFSET``: they never reuse a training seed."""


def env_kwargs(args: Any, env_id: str, kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The ``gym.make`` arguments of one of the agent's envs: ``kwargs``, then what ``args`` sets.

    Example data is only read at reset, by the encoder or the transformer, so it is turned off
    (``n_example_points=0``) unless the context is ``fe`` from examples or ``transformer`` (default
    ``fe_envs.rl.learned_context.TRANSFORMER_EXAMPLES`` points, rounded down to a square where the family
    needs one: 196 on Ms. Pac-Man's grid; for ``fe``: the family's ``agent_example_points`` where it sets one,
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


def chosen_splits(args: Any, splits: Mapping[str, Any]) -> dict[str, Any]:
    """The evaluation splits ``args.eval_splits`` names (all of ``splits`` when it is None), in their order.

    Raises:
        ValueError: if ``args.eval_splits`` names a split the env's family does not have.
    """
    names = getattr(args, "eval_splits", None)
    if names is None:
        return dict(splits)
    unknown = [name for name in names if name not in splits]
    if unknown or not names:
        raise ValueError(
            f"--eval-splits must name splits of {args.env_id}, one or more of {sorted(splits)}; "
            f"received {list(names)}"
        )
    return {name: entry for name, entry in splits.items() if name in names}


def make_run_envs(
    args: Any,
    encoder: Any,
    action_wrappers: Callable[[gym.Env], gym.Env] | None = None,
    with_eval: bool = True,
    run_dir: str | None = None,
) -> tuple[gym.vector.SyncVectorEnv, dict[str, gym.vector.SyncVectorEnv]]:
    """The training envs (``args.num_envs``, the family's ``train_kwargs``) and one vector env of
    ``args.eval_episodes`` envs per evaluation split of ``args.env_id`` (split name -> envs; none
    without ``with_eval``, for an agent that evaluates with ``fe_envs.rl.goals.goal_evaluations`` instead).
    With ``args.capture_video``, the first training env's episodes are recorded in ``<run_dir>/videos``."""
    family = family_of(args.env_id)
    video_dir = os.path.join(run_dir, "videos") if args.capture_video and run_dir else None
    envs = make_vec(
        args.env_id, args.num_envs, args, encoder, family.train_kwargs, action_wrappers, video_dir
    )
    splits = chosen_splits(args, family.eval_splits or {"train": (None, {})}) if with_eval else {}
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


def stack_observations(observations: list[Any]) -> Any:
    """Single-env observations as one batch, as a vector env gives them (a Dict: a dict of batches)."""
    if isinstance(observations[0], dict):
        return {key: np.stack([o[key] for o in observations]) for key in observations[0]}
    return np.stack(observations)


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
        refit_coefficient_statistics(encoder, args.env_id)
        record["regularization"] = float(regularization)
        record["coefficient_statistics"] = (
            f"refit at this λ on {STATISTICS_FUNCTIONS} training tasks of {STATISTICS_POINTS} examples"
        )
    return encoder, record


def refit_coefficient_statistics(encoder: FunctionEncoder, env_id: str) -> None:
    """Sets the encoder's coefficient mean and std (what the wrapper standardises with) from training tasks
    of ``env_id`` (the family's ``train_kwargs``), at the encoder's current settings: a λ other than the
    one it was trained with moves the coefficients, and the stored statistics would then be another λ's."""
    family = family_of(env_id)
    env = gym.make(env_id, **{**family.train_kwargs, "n_example_points": STATISTICS_POINTS})
    xs, ys = [], []
    for i in range(STATISTICS_FUNCTIONS):
        data = env.reset(seed=STATISTICS_SEEDS + i)[1]["function_data"]
        xs.append(data["x"])
        ys.append(data["y"])
    env.close()
    encoder.fit_coefficient_statistics(np.stack(xs), np.stack(ys))
