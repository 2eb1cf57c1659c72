"""What function a wrapper encodes: how to read (x, y) pairs from an environment's transitions, and the
checks that an encoder encodes that function and that its data is of the kind it was trained on."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

# The largest |x'| and |y'| accepted in example data and online samples, in the encoder's normalised
# units (x' = (x − μ_x)/σ_x, y' = y/σ_y). The data of every shipped family, training, held-out and OOD
# tasks alike, stays within 14 of them (the cheetah's OOD outputs; at most 9.6 elsewhere), so 10⁴ refuses
# no task of the kind an encoder was trained on. Values beyond it (a unit error, y × 10³⁰) are no sample
# of a function the basis can represent: the coefficients would grow with them (y × 10³⁰ gave
# coefficients of 10³⁰), and the agent would read numbers of that size in its observation.
MAX_NORMALIZED = 1e4

Reader = Callable[[np.ndarray, np.ndarray, np.ndarray, float, dict[str, Any]], np.ndarray]


@dataclass(frozen=True)
class FunctionSpec:
    """Reads one sample (x, y) of the perturbing function from a transition.

    Both readers are called as ``read(obs, action, next_obs, reward, info)`` after every step.

    Args:
        x: returns the function's input, shape (n,).
        y: returns the function's output there, shape (m,).
        input_dim: n.
        output_dim: m.
        name: a short description for error messages.
        obs_dim: the number of observation values the readers take (None: not declared); the wrapper
            checks it against the env's observation space at construction.
        action_dim: the number of action values the readers take (None: not declared; 0: none).
    """

    x: Reader
    y: Reader
    input_dim: int
    output_dim: int
    name: str = "custom"
    obs_dim: int | None = None
    action_dim: int | None = None

    def __call__(self, obs: Any, action: Any, next_obs: Any, reward: float, info: dict[str, Any]):
        """The sample (x, y) of this transition, as float32 arrays.

        Raises:
            ValueError: if a reader returns other than ``input_dim`` (``output_dim``) real numbers.
        """
        return (
            self._read(self.x(obs, action, next_obs, reward, info), "x", self.input_dim),
            self._read(self.y(obs, action, next_obs, reward, info), "y", self.output_dim),
        )

    def _read(self, value: Any, which: str, dim: int) -> np.ndarray:
        array = np.asarray(value)
        # float32() of complex data drops the imaginary part with only a warning.
        if array.dtype.kind not in "biuf":
            raise ValueError(f"{self.name} read {which} of dtype {array.dtype}; expected real numbers")
        if array.size != dim:
            raise ValueError(f"{self.name} read {which} of shape {array.shape}; expected {dim} numbers")
        return array.astype(np.float32).reshape(dim)

    def check_spaces(self, observation_space: gym.Space, action_space: gym.Space) -> None:
        """Checks the dims this spec declares (``obs_dim``, ``action_dim``) against an env's spaces.

        Raises:
            ValueError: naming the declared dim and the space, when they differ.
        """
        for what, declared, space in (
            ("observations", self.obs_dim, observation_space),
            ("actions", self.action_dim, action_space),
        ):
            if not declared:
                continue
            size = _flat_size(space)
            if size != declared:
                holds = "is not an array" if size is None else f"holds {size} numbers"
                raise ValueError(
                    f"function_spec {self.name!r} reads {what} of {declared} numbers, but the env's space "
                    f"{space} {holds}"
                )

    # The built-in readers are module-level functions, not lambdas, so wrapped envs pickle.

    @classmethod
    def from_info(cls, input_dim: int, output_dim: int) -> FunctionSpec:
        """The sample an fe_envs environment puts in ``info["function_sample"]``."""
        return cls(
            x=_sample_x,
            y=_sample_y,
            input_dim=input_dim,
            output_dim=output_dim,
            name='info["function_sample"]',
        )

    @classmethod
    def transition(cls, obs_dim: int, action_dim: int) -> FunctionSpec:
        """The transition function, x = (obs, action), y = next_obs − obs (fe/HalfCheetahHiP's layout)."""
        return cls(
            x=_obs_action,
            y=_delta_obs,
            input_dim=obs_dim + action_dim,
            output_dim=obs_dim,
            name="transition (obs, action) -> next_obs - obs",
            obs_dim=obs_dim,
            action_dim=action_dim,
        )

    @classmethod
    def reward(cls, obs_dim: int, action_dim: int = 0) -> FunctionSpec:
        """The reward function, x = (obs, action) (or obs alone with ``action_dim=0``), y = reward."""
        return cls(
            x=_obs_action if action_dim else _obs,
            y=_reward,
            input_dim=obs_dim + action_dim,
            output_dim=1,
            name="reward",
            obs_dim=obs_dim,
            action_dim=action_dim,
        )


def _flat_size(space: gym.Space) -> int | None:
    """How many numbers ``np.ravel`` of a point of ``space`` holds (None: not an array space)."""
    if isinstance(space, spaces.Discrete):
        return 1
    if isinstance(space, spaces.Box | spaces.MultiBinary | spaces.MultiDiscrete):
        return int(np.prod(space.shape))
    return None


def _sample_x(obs: Any, action: Any, next_obs: Any, reward: float, info: dict[str, Any]) -> np.ndarray:
    return info["function_sample"]["x"]


def _sample_y(obs: Any, action: Any, next_obs: Any, reward: float, info: dict[str, Any]) -> np.ndarray:
    return info["function_sample"]["y"]


def _obs_action(obs: Any, action: Any, next_obs: Any, reward: float, info: dict[str, Any]) -> np.ndarray:
    return np.concatenate([np.ravel(obs), np.ravel(action)])


def _obs(obs: Any, action: Any, next_obs: Any, reward: float, info: dict[str, Any]) -> np.ndarray:
    return np.ravel(obs)


def _delta_obs(obs: Any, action: Any, next_obs: Any, reward: float, info: dict[str, Any]) -> np.ndarray:
    return np.ravel(next_obs) - np.ravel(obs)


def _reward(obs: Any, action: Any, next_obs: Any, reward: float, info: dict[str, Any]) -> np.ndarray:
    return np.array([reward])


def check_encoder_fits(
    encoder: Any,
    env_id: str | None,
    observation_space: gym.Space,
    action_space: gym.Space,
    function_spec: FunctionSpec | None,
    *,
    allow_other_env: bool = False,
) -> None:
    """Refuses, before the first reset, an encoder that encodes another function than the env's.

    Checks whatever is known of both sides: an fe_envs id's family against the family the encoder's file
    names (``encoder.encodes``), any other id against the ids it names (neither unless
    ``allow_other_env``); with a ``function_spec``, its dims against the
    encoder's and the observation and action dims it declares against the env's spaces; without one, an
    fe_envs id's function dims (``fe_envs.catalog``) against the encoder's.

    Raises:
        ValueError: naming both sides of the first mismatch found.
    """
    from fe_envs.catalog import family_of

    n, m = encoder.input_dim, encoder.output_dim
    encodes = encoder.encodes
    ours = f"the encoder ({encodes.describe() if encodes is not None else 'family unknown'})"
    try:
        family = family_of(env_id) if env_id is not None else None
    except ValueError:  # not an fe_envs id
        family = None
    theirs = f"{env_id} (family {family.name!r})" if family else f"{env_id}"
    if encodes is not None and env_id is not None and not allow_other_env:
        # An fe_envs id is checked by family, so that an id added to a family later (a new -vN) takes the
        # family's encoder; any other id must be one the file names.
        if family is not None and encodes.family is not None:
            other = family.name != encodes.family
        else:
            other = bool(encodes.env_ids) and env_id not in encodes.env_ids
        if other:
            raise ValueError(
                f"{ours}, {n} -> {m}, was trained for other environments than {theirs}; pass the encoder "
                f"trained for {env_id} (encoder=None takes the one shipped for an fe_envs id), or "
                "allow_other_env=True if this env's function is the one the encoder was trained on"
            )
    if function_spec is not None:
        if (function_spec.input_dim, function_spec.output_dim) != (n, m):
            raise ValueError(
                f"function_spec {function_spec.name!r} reads x of dim {function_spec.input_dim} and y of dim "
                f"{function_spec.output_dim}, but {ours} maps {n} -> {m}"
            )
        function_spec.check_spaces(observation_space, action_space)
    elif family is not None and (family.n, family.m) != (n, m):
        raise ValueError(f"{theirs} gives function data {family.n} -> {family.m}, but {ours} maps {n} -> {m}")


class DataCheck:
    """Refuses function data that is not real, finite and within ``MAX_NORMALIZED`` of an encoder's data.

    Args:
        encoder: the encoder whose normalisation statistics define the units.
    """

    def __init__(self, encoder: Any) -> None:
        self._x_mean = encoder.x_mean.detach().cpu().numpy().astype(np.float64)
        self._x_std = encoder.x_std.detach().cpu().numpy().astype(np.float64)
        self._y_scale = encoder.y_scale.detach().cpu().numpy().astype(np.float64)

    def __call__(self, x: Any, y: Any, where: str) -> tuple[np.ndarray, np.ndarray]:
        """``x`` and ``y`` as arrays, checked; ``where`` names them in errors (``info['function_data']``).

        Raises:
            ValueError: on complex or non-numeric data, NaN or inf, or a value beyond ``MAX_NORMALIZED``.
        """
        x, y = np.asarray(x), np.asarray(y)
        for name, array, shift, scale in (("x", x, self._x_mean, self._x_std), ("y", y, 0.0, self._y_scale)):
            if array.dtype.kind not in "biuf":
                raise ValueError(f"{where}['{name}'] must hold real numbers, got dtype {array.dtype}")
            if array.size == 0 or array.shape[-1] != scale.shape[0]:
                continue  # the caller's shape check names it
            largest = np.abs((array - shift) / scale).max()
            if largest <= MAX_NORMALIZED:  # False for NaN and inf too: one pass on the common path
                continue
            bad = ~np.isfinite(array)
            if bad.any():
                raise ValueError(
                    f"{where}['{name}'] must be finite, but {int(bad.sum())} of {array.size} entries are NaN "
                    "or inf"
                )
            raise ValueError(
                f"{where}['{name}'] reaches {largest:.3g} in the encoder's normalised units "
                f"((x - mean)/std, y/std of its training data; at most {MAX_NORMALIZED:g} accepted, the "
                "shipped families' tasks stay within 14): it is not data of the kind the encoder was "
                "trained on; rescale it, or train an encoder on data of this size"
            )
        return x, y
