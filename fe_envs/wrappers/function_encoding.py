"""FunctionEncodingWrapper: the coefficients of this episode's perturbing function, in the observation."""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from fe_envs.wrappers.layout import ContextLayout
from fe_envs.wrappers.spec import DataCheck, FunctionSpec, check_encoder_fits

SOURCES = ("examples", "online")
BIG = float(np.finfo(np.float32).max)


def _one_torch_thread_after_fork() -> None:
    # A process forked after torch used its OpenMP thread pool deadlocks in its first parallel torch
    # operation (GNU OpenMP is not fork-safe); an async vector env of wrapped envs forks exactly so. One
    # thread per forked worker avoids the pool, as torch's own DataLoader workers do.
    import sys

    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


os.register_at_fork(after_in_child=_one_torch_thread_after_fork)


def resolve_encoder(encoder: Any, env: gym.Env) -> Any:
    """A FunctionEncoder from an instance, a path to a saved one, or None (the shipped one for env's id)."""
    from fe_envs.encoder import FunctionEncoder

    if isinstance(encoder, FunctionEncoder):
        return encoder
    if isinstance(encoder, str | os.PathLike):
        return FunctionEncoder.load(encoder)
    if encoder is None:
        from fe_envs.wrappers.pretrained import load_pretrained

        env_id = env.spec.id if env.spec is not None else None
        if env_id is None:
            raise ValueError(
                "encoder=None needs an env made with gym.make (to look up its id); pass encoder="
            )
        return load_pretrained(env_id)
    raise TypeError(f"encoder must be a FunctionEncoder, a path or None, got {type(encoder).__name__}")


def coefficient_space(encoder: Any) -> spaces.Box:
    """The Box that flattened coefficients lie in (finite float32 bounds)."""
    size = int(np.prod(encoder.coefficient_shape))
    return spaces.Box(-BIG, BIG, (size,), np.float32)


class FunctionEncodingWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Appends the function-encoder coefficients of the episode's perturbing function to observations.

    With them, any agent that reads a Box (or Dict) observation can act zero-shot on tasks it never
    trained on: the coefficients say which function (dynamics, reward, adversary) this episode has.

    - ``source="examples"`` (the paper's setting): at reset the coefficients are computed from the
      example data the environment puts in ``info["function_data"]``, and held for the episode.
    - ``source="online"``: the coefficients start at the training functions' mean coefficients (the
      encoder's ``coefficient_mean``); the agent's own transitions are accumulated in constant memory
      (``StreamingCoefficients``) and the coefficients are re-solved after every ``update_every`` new
      samples, so the agent adapts within the episode. Every step of the first ``dense_steps`` is a
      sample (a re-solve every ``update_every`` steps), when each one still moves the coefficients
      much; after them every ``sample_every``-th step is, since consecutive transitions are nearly the
      same point of the function. The work then follows what there is to learn: on fe/HalfCheetahHiP the
      defaults cost a third of using every step, with the same coefficients at 100 steps and a held-out
      error 2–4 % higher at 500–1000 (``benchmarks/wrapper_overhead.py`` measures both). Samples come
      from ``info["function_sample"]`` or, for an environment that is not ours, from ``function_spec``.

    The coefficients (flattened, and normalised by the training coefficients' mean and std when
    ``normalize``) are concatenated to the observation (``observation="concat"``; the observation
    space's dtype is the wider of the base dtype and float32) or given under the key ``"context"``
    (``observation="dict"``: ``{"observation": obs, "context": c}``, or a Dict observation's own keys plus
    ``"context"``). The default, ``"auto"``, concatenates to a 1-D Box and uses a Dict for anything else
    (e.g. Ms. Pac-Man's frames). ``info["coefficients"]`` holds the unnormalised coefficients, shape
    ``encoder.coefficient_shape``.

    Wrapped environments work in async vector envs with the default (fork) start method: a forked
    worker runs torch on one thread, because torch's thread pool does not survive a fork.

    Args:
        env: the environment; for ``source="examples"`` it must provide ``info["function_data"]``.
        encoder: a ``FunctionEncoder``, a path to one saved with ``save``, or None for the encoder shipped
            for ``env.spec.id``.
        source: ``"examples"`` or ``"online"``.
        function_spec: how to read (x, y) from each transition for ``source="online"`` (default:
            ``info["function_sample"]``). ``FunctionSpec.transition`` and ``FunctionSpec.reward`` cover
            stock environments.
        update_every: for ``source="online"``, new samples between re-solving the coefficients (1 =
            every sample).
        sample_every: for ``source="online"``, after ``dense_steps``, every ``sample_every``-th
            transition is a sample (1 = all).
        dense_steps: for ``source="online"``, how many first steps of an episode are all samples.
        normalize: standardise the coefficients with the encoder's training statistics.
        observation: ``"auto"``, ``"concat"`` or ``"dict"``.
        forgetting: for ``source="online"``, the forgetting factor β in (0, 1] of the stream (recursive
            least squares: a sample t samples old weighs β^t), so that the coefficients follow dynamics
            that change within an episode; 1 keeps every sample since reset.
        uncertainty: for ``source="online"`` with a least-squares encoder, report after each re-solve
            ``info["coefficient_standard_errors"]`` (shape ``encoder.coefficient_shape``, unnormalised)
            and ``info["fit_residual"]``, the fit's RMS error on the recent samples, large when they lie
            outside the basis's span (``StreamingCoefficients``).
        allow_other_env: use the encoder on an env other than those its file names (``encoder.encodes``;
            the shipped cheetah and pendulum encoders name the stock HalfCheetah-v5 and Pendulum-v1 too),
            e.g. a modified cheetah registered under its own id; only the dims are then checked.

    Raises:
        ValueError: at construction, on an unknown source or observation mode, an observation space that
            is not a 1-D Box for ``"concat"``, or an encoder that encodes another function: trained for
            another family than an fe_envs id's (for another env, ids other than its id), of dims other
            than the id's function data, or other than a function spec's (whose declared observation and
            action dims must match the env's spaces);
            at reset and step, on missing or malformed ``function_data`` or samples, and on data that is
            complex, not finite, or beyond ``fe_envs.wrappers.spec.MAX_NORMALIZED`` in the encoder's
            normalised units (the comment there says why).

    Example:
        >>> import gymnasium as gym, numpy as np, torch
        >>> import fe_envs
        >>> from fe_envs.encoder import FunctionEncoder
        >>> from fe_envs.wrappers import FunctionEncodingWrapper
        >>> _ = torch.manual_seed(0)
        >>> encoder = FunctionEncoder(23, 17, n_basis=8, hidden_size=16, n_layers=1)
        >>> env = FunctionEncodingWrapper(gym.make("fe/HalfCheetahHiP-v0", n_example_points=50), encoder)
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, info["coefficients"].shape
        ((25,), (8,))
        >>> env.observation_space.contains(obs)
        True
    """

    def __init__(
        self,
        env: gym.Env,
        encoder: Any = None,
        *,
        source: str = "examples",
        function_spec: FunctionSpec | None = None,
        update_every: int = 25,
        sample_every: int = 5,
        dense_steps: int = 100,
        normalize: bool = True,
        observation: str = "auto",
        forgetting: float = 1.0,
        uncertainty: bool = False,
        allow_other_env: bool = False,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self,
            allow_other_env=allow_other_env,
            forgetting=forgetting,
            uncertainty=uncertainty,
            encoder=encoder,
            source=source,
            function_spec=function_spec,
            update_every=update_every,
            sample_every=sample_every,
            dense_steps=dense_steps,
            normalize=normalize,
            observation=observation,
        )
        gym.Wrapper.__init__(self, env)
        if source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
        for name, value, least in (
            ("update_every", update_every, 1),
            ("sample_every", sample_every, 1),
            ("dense_steps", dense_steps, 0),
        ):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < least:
                raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
        from fe_envs.encoder.fixed_inputs import ExampleCoefficients, declares_fixed_inputs

        self.encoder = resolve_encoder(encoder, env).eval()
        # An env whose examples are at the same inputs every reset: the basis there is kept (fixed_inputs.py).
        self._examples = ExampleCoefficients(self.encoder, declares_fixed_inputs(env))
        self.source = source
        self.update_every = int(update_every)
        self.sample_every = int(sample_every)
        self.dense_steps = int(dense_steps)
        self.normalize = normalize
        env_id = env.spec.id if env.spec is not None else None
        check_encoder_fits(
            self.encoder,
            env_id,
            env.observation_space,
            env.action_space,
            function_spec,
            allow_other_env=allow_other_env,
        )
        self._check_data = DataCheck(self.encoder)
        self.function_spec = function_spec or FunctionSpec.from_info(
            self.encoder.input_dim, self.encoder.output_dim
        )
        self._layout = ContextLayout(
            env.observation_space, coefficient_space(self.encoder), observation, "FunctionEncodingWrapper"
        )
        self.observation_mode = self._layout.mode
        self.observation_space = self._layout.space
        mean = self.encoder.coefficient_mean.detach().cpu().numpy().astype(np.float32)
        self._mean, self._std = mean, self.encoder.coefficient_std.detach().cpu().numpy().astype(np.float32)
        self._set_coefficients(mean.copy())
        self._stream = None
        if source == "online":
            from fe_envs.encoder import StreamingCoefficients

            # The samples between two solves go through the encoder in one batch (at most 256 at a time,
            # so that a large update_every does not allocate a large buffer).
            self._stream = StreamingCoefficients(
                self.encoder, buffer_size=min(self.update_every, 256), forgetting=forgetting
            )
        elif forgetting != 1.0 or uncertainty:
            raise ValueError("forgetting and uncertainty apply to source='online' only")
        if uncertainty and self.encoder.config["method"] != "least_squares":
            method = self.encoder.config["method"]
            raise ValueError(f"uncertainty needs a least-squares encoder; this one computes by {method}")
        self.uncertainty = bool(uncertainty)
        self._uncertainty: dict[str, Any] = {}
        self._steps = 0
        self._last_obs: Any = None

    @property
    def coefficients(self) -> np.ndarray:
        """The current (unnormalised) coefficients, shape ``encoder.coefficient_shape``."""
        return self._coefficients.copy()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if self.source == "examples":
            self._set_coefficients(self._from_examples(info))
        else:
            self._stream.reset()
            self._set_coefficients(self._mean.copy())
            self._steps = 0
            self._uncertainty = {}
        self._last_obs = obs
        info["coefficients"] = self.coefficients
        return self._observe(obs), info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.source == "online":
            self._steps += 1
            if self._steps <= self.dense_steps or (self._steps - 1) % self.sample_every == 0:
                self._stream.update(*self._sample(action, obs, reward, info))
                if self._stream.count % self.update_every == 0:
                    self._set_coefficients(self._stream.coefficients)
                    if self.uncertainty:
                        self._uncertainty = {
                            "coefficient_standard_errors": self._stream.standard_errors,
                            "fit_residual": self._stream.residual,
                        }
        self._last_obs = obs
        info["coefficients"] = self.coefficients
        info.update(self._uncertainty)
        return self._observe(obs), reward, terminated, truncated, info

    def _sample(self, action: Any, obs: Any, reward: float, info: dict[str, Any]):
        """This transition's sample of the function, as (1, n) and (1, m) arrays."""
        try:
            x, y = self.function_spec(self._last_obs, action, obs, reward, info)
        except KeyError as error:
            raise ValueError(
                f"source='online' reads {self.function_spec.name}, which this step's info lacks "
                f"({error!r}); pass function_spec= for an environment that does not provide it"
            ) from error
        x, y = self._check_data(x, y, f"the sample read by {self.function_spec.name}")
        return x[None], y[None]

    def _from_examples(self, info: dict[str, Any]) -> np.ndarray:
        data = info.get("function_data")
        if not isinstance(data, dict) or "x" not in data or "y" not in data:
            raise ValueError(
                f"source='examples' needs info['function_data'] = {{'x': ..., 'y': ...}} at reset, but "
                f"{self.env.unwrapped} gave info keys {sorted(info)}; set n_example_points > 0, or use "
                "source='online'"
            )
        x, y = self._check_data(data["x"], data["y"], "info['function_data']")
        n, m = self.encoder.input_dim, self.encoder.output_dim
        if x.ndim != 2 or y.ndim != 2 or x.shape[1] != n or y.shape[1] != m:
            raise ValueError(
                f"function_data must be x of shape (N, {n}) and y of shape (N, {m}) for this encoder; "
                f"got x {x.shape} and y {y.shape}"
            )
        return self._examples.coefficients(x, y).astype(np.float32)

    def _set_coefficients(self, coefficients: np.ndarray) -> None:
        # The observed (normalised, flattened) vector is computed once per change, not once per step.
        c = (coefficients - self._mean) / self._std if self.normalize else coefficients
        flat = c.reshape(-1).astype(np.float32)
        if not np.isfinite(flat).all():
            raise FloatingPointError(f"the coefficients are not finite: {flat}")
        self._coefficients = coefficients
        self._observed = flat

    def _observe(self, obs: Any) -> Any:
        return self._layout.combine(obs, self._observed)
