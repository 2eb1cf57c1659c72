"""RLlib environment creators for the fe_envs families, configured entirely through ``env_config``.

RLlib builds every EnvRunner's environments itself, in other processes (on a cluster, other machines),
from a creator and a plain ``env_config`` dict. Three things follow, and the creators handle them:

- A bare ``"fe/..."`` id fails on a remote runner, where nothing has imported ``fe_envs``. Ray ships a
  registered creator to the runners by reference to this module, so unpickling it there imports
  ``fe_envs`` and registers the ids. ``register_envs`` registers one per family under the family's id.
- RLlib never passes ``reset(options=...)`` (and seeds only the first reset), so evaluation splits such
  as held-out Tag runners or Pac-Man goals are chosen when the environment is built, by ``split``.
- The encoder travels as a path (``encoder``), loaded once per runner, not as a pickled model inside
  every config; torch runs on ``torch_threads`` (default 1) threads per runner, since each runner is
  meant to use one core and several torch pools on one machine slow each other down.

``env_config`` keys (all optional):

| key | default | meaning |
|---|---|---|
| ``context`` | ``"fe"`` | ``"none"``, ``"fe"`` or ``"oracle"`` (``fe_envs.wrappers.with_context``) |
| ``encoder`` | None | path to a saved ``FunctionEncoder``; None: the one shipped for the id (``"fe"``) |
| ``split`` | the env's own | the tasks ``reset`` draws, see ``SPLITS`` (``"test"``: held-out ones) |
| ``observation`` | ``"auto"`` | ``"auto"``, ``"concat"`` or ``"dict"``, as in ``with_context`` |
| ``fe_kwargs`` | ``{}`` | more ``FunctionEncodingWrapper`` arguments (``source``, ``normalize``; ``"fe"``) |
| ``env_kwargs`` | ``{}`` | more ``gym.make`` arguments for the environment |
| ``torch_threads`` | 1 | torch threads in the process building the env; None leaves torch alone |
| ``keep_function_data`` | False | keep ``info["function_data"]`` (else dropped once the context is made) |

Without the encoder (``"none"``, ``"oracle"``) no example data is generated (``n_example_points=0``
unless ``env_kwargs`` says otherwise): it is drawn from a stream of its own, so the tasks are the same.
``info["function_data"]`` is dropped by default because RLlib keeps every info in its episodes, and the
examples (10,000 points for Tag) would travel with every episode to the learner.

Example:
    >>> from fe_envs.integrations.ray import tag_po_env
    >>> env = tag_po_env({"context": "oracle", "split": "test", "torch_threads": None})
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["adversary_id"] in env.unwrapped.league.test_ids, "function_data" in info
    ((18,), True, False)

With RLlib (``ray.rllib.algorithms.ppo.PPOConfig``), after ``ray.init()``::

    register_envs()  # RLlib takes a creator only by a registered name
    config = PPOConfig().environment("fe/TagPO-v0", env_config={"context": "fe"})
    config.evaluation(evaluation_config={"env_config": {"context": "fe", "split": "test"}})
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from numbers import Integral
from typing import Any

import gymnasium as gym
import numpy as np

import fe_envs  # noqa: F401  (registers the ids on every runner that unpickles a creator)
from fe_envs.wrappers import with_context
from fe_envs.wrappers.context import CONTEXTS

# Per family: the constructor argument that picks the task split, and each split's value of it.
SPLITS: dict[str, tuple[str, dict[str, Any]]] = {
    "fe/HalfCheetahHiP-v0": ("ranges", {"train": "train", "ood": "ood"}),
    "fe/TagPO-v0": ("adversary_set", {"train": "train", "test": "test", "all": "all"}),
    "fe/TagPO-v1": ("adversary_set", {"train": "train", "test": "test", "all": "all"}),
    "fe/MsPacmanGoal-v0": ("goal_set", {"train": "train", "test": "test", "all": "all"}),
    "fe/MsPacmanGoal-v1": ("goal_set", {"train": "train", "test": "test", "all": "all"}),
}
ENV_CONFIG_KEYS = (
    "context",
    "encoder",
    "split",
    "observation",
    "fe_kwargs",
    "env_kwargs",
    "torch_threads",
    "keep_function_data",
)


class _DropFunctionData(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Removes ``info["function_data"]`` from reset infos (RLlib would carry it with every episode)."""

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        info.pop("function_data", None)
        return obs, info


def make_env(env_id: str, env_config: Mapping[str, Any] | None = None) -> gym.Env:
    """Builds ``env_id`` with the context wrapper and split that ``env_config`` names (module docstring).

    Args:
        env_id: one of the ids in ``SPLITS``.
        env_config: RLlib's ``env_config`` (an ``EnvContext``, whose runner index is not a key, or a dict).

    Returns:
        The wrapped environment (its own ``TimeLimit`` included).

    Raises:
        ValueError, TypeError: a bad ``env_config`` (see ``check_env_config``).
    """
    config = check_env_config(env_id, env_config)
    context, encoder, fe_kwargs = config["context"], config["encoder"], config["fe_kwargs"]
    env_kwargs = config["env_kwargs"]
    split = config["split"]
    if split is not None:
        argument, values = SPLITS[env_id]
        env_kwargs[argument] = values[split]
    if context != "fe":
        env_kwargs.setdefault("n_example_points", 0)
    if config["torch_threads"] is not None:
        import torch

        torch.set_num_threads(config["torch_threads"])
    env = gym.make(env_id, **env_kwargs)
    env = with_context(env, context, observation=config["observation"], encoder=encoder, **fe_kwargs)
    return env if config["keep_function_data"] else _DropFunctionData(env)


MAX_TORCH_THREADS = 1024


def check_env_config(env_id: str, env_config: Mapping[str, Any] | None) -> dict[str, Any]:
    """``env_config`` checked key by key, with every default filled in (the table in the module docstring).

    Checked here, in full, before anything is built: RLlib builds the env in a remote runner, where
    Python's own error for a wrong type (``dict("no")``, an unhashable split) or a silent conversion
    (``int(2.7)``, ``bool("no")``) would be far from the config that caused it.

    Raises:
        ValueError: an unknown id, key, context or split, or ``encoder``/``fe_kwargs`` without ``"fe"``,
            or a number out of range.
        TypeError: a value of the wrong type (the message names the key, the expected type and the value),
            including an ``encoder`` that is not a path (a model would be pickled into every runner's config).
    """
    if env_id not in SPLITS:
        raise ValueError(f"expected env_id in {sorted(SPLITS)}, received {env_id!r}")
    if env_config is None:
        env_config = {}
    if not isinstance(env_config, Mapping):
        raise TypeError(f"expected env_config to be a dict or None, received {_typed(env_config)}")
    config = dict(env_config)
    unknown = sorted(set(config) - set(ENV_CONFIG_KEYS), key=str)
    if unknown:
        raise ValueError(f"unknown env_config key(s) {unknown}; accepted: {list(ENV_CONFIG_KEYS)}")
    context = config.get("context", "fe")
    if not isinstance(context, str) or context not in CONTEXTS:
        raise ValueError(f"expected env_config['context'] in {CONTEXTS}, received {context!r}")
    encoder = config.get("encoder")
    if encoder is not None and not isinstance(encoder, str | os.PathLike):
        raise TypeError(
            f"expected env_config['encoder'] to be a path to a saved FunctionEncoder (encoder.save(path)), "
            f"received {type(encoder).__name__}: every runner loads it from the path"
        )
    fe_kwargs = _mapping(config, "fe_kwargs")
    if context != "fe" and (encoder is not None or fe_kwargs):
        raise ValueError(f"env_config['encoder'] and ['fe_kwargs'] need context 'fe', received {context!r}")
    split = config.get("split")
    values = SPLITS[env_id][1]
    if split is not None and (not isinstance(split, str) or split not in values):
        raise ValueError(f"expected env_config['split'] in {list(values)} for {env_id}, received {split!r}")
    observation = config.get("observation", "auto")
    if not isinstance(observation, str):
        raise TypeError(f"expected env_config['observation'] to be a str, received {_typed(observation)}")
    threads = config.get("torch_threads", 1)
    if threads is not None:
        if isinstance(threads, bool) or not isinstance(threads, Integral):
            raise TypeError(
                f"expected env_config['torch_threads'] to be None or an int, received {_typed(threads)}"
            )
        if not 1 <= threads <= MAX_TORCH_THREADS:
            raise ValueError(
                f"expected env_config['torch_threads'] in [1, {MAX_TORCH_THREADS}] or None,"
                f" received {threads!r}"
            )
        threads = int(threads)
    keep = config.get("keep_function_data", False)
    if not isinstance(keep, bool | np.bool_):
        raise TypeError(
            f"expected env_config['keep_function_data'] to be True or False, received {_typed(keep)}"
        )
    env_kwargs = _mapping(config, "env_kwargs")
    if split is not None and SPLITS[env_id][0] in env_kwargs:
        raise ValueError(f"env_config sets both 'split' and env_kwargs[{SPLITS[env_id][0]!r}]; give one")
    return {
        "context": context,
        "encoder": encoder,
        "split": split,
        "observation": observation,
        "fe_kwargs": fe_kwargs,
        "env_kwargs": env_kwargs,
        "torch_threads": threads,
        "keep_function_data": bool(keep),
    }


def _mapping(config: dict[str, Any], key: str) -> dict[str, Any]:
    """``config[key]`` as a new dict ({} when absent or None); anything but a str-keyed mapping is refused."""
    value = config.get(key)
    if value is None:
        return {}
    if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
        raise TypeError(
            f"expected env_config[{key!r}] to be a dict of keyword arguments (str keys),"
            f" received {_typed(value)}"
        )
    return dict(value)


def _typed(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"


def half_cheetah_hip_env(env_config: Mapping[str, Any] | None = None) -> gym.Env:
    """RLlib env creator for fe/HalfCheetahHiP-v0 (``split``: ``"train"`` or ``"ood"``); see ``make_env``."""
    return make_env("fe/HalfCheetahHiP-v0", env_config)


def tag_po_env(env_config: Mapping[str, Any] | None = None) -> gym.Env:
    """RLlib env creator for fe/TagPO-v0 (``split``: ``"train"``, ``"test"``, ``"all"``); see ``make_env``."""
    return make_env("fe/TagPO-v0", env_config)


def ms_pacman_goal_env(env_config: Mapping[str, Any] | None = None) -> gym.Env:
    """RLlib env creator for fe/MsPacmanGoal-v0 (``split``: ``"train"``, ``"test"``, ``"all"``); see
    ``make_env``."""
    return make_env("fe/MsPacmanGoal-v0", env_config)


def tag_po_v1_env(env_config: Mapping[str, Any] | None = None) -> gym.Env:
    """RLlib env creator for fe/TagPO-v1 (league v1; ``split`` as ``tag_po_env``)."""
    return make_env("fe/TagPO-v1", env_config)


def ms_pacman_goal_v1_env(env_config: Mapping[str, Any] | None = None) -> gym.Env:
    """RLlib env creator for fe/MsPacmanGoal-v1 (capture never pays; ``split`` as ``ms_pacman_goal_env``)."""
    return make_env("fe/MsPacmanGoal-v1", env_config)


CREATORS: dict[str, Callable[[Mapping[str, Any] | None], gym.Env]] = {
    "fe/HalfCheetahHiP-v0": half_cheetah_hip_env,
    "fe/TagPO-v0": tag_po_env,
    "fe/TagPO-v1": tag_po_v1_env,
    "fe/MsPacmanGoal-v0": ms_pacman_goal_env,
    "fe/MsPacmanGoal-v1": ms_pacman_goal_v1_env,
}


def register_envs() -> None:
    """Registers each creator with Ray Tune under its id, so ``config.environment("fe/TagPO-v0")`` works.

    RLlib refuses a bare function as ``config.environment(env=...)``; a registered name is looked up in
    Ray's registry (which takes precedence over Gymnasium's) on every runner. Call it after ``ray.init``.
    """
    from ray.tune.registry import register_env

    for env_id, creator in CREATORS.items():
        register_env(env_id, creator)
