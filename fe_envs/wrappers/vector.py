"""The vector version of FunctionEncodingWrapper: all sub-environments encoded in one batched pass."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import batch_space

from fe_envs.wrappers.function_encoding import coefficient_space, resolve_encoder
from fe_envs.wrappers.layout import concatenated_box, is_flat_box
from fe_envs.wrappers.spec import MAX_NORMALIZED, DataCheck, check_encoder_fits

if TYPE_CHECKING:
    import torch


class FunctionEncodingVectorWrapper(gym.vector.VectorWrapper):
    """Appends coefficients from each sub-environment's reset ``info["function_data"]`` to its observation.

    Where the per-environment ``FunctionEncodingWrapper`` runs one encoder forward pass per reset, this
    wrapper encodes every sub-environment that reset in a step (all of them at ``reset``) in one batched
    call. It works with either autoreset mode: a sub-environment's new coefficients are taken from the
    step whose info carries its ``function_data`` (masked by ``info["_function_data"]``); with
    ``AutoresetMode.SAME_STEP`` the ended episode's ``info["final_obs"]`` is encoded with that episode's
    coefficients, and ``info["final_info"]["coefficients"]`` holds them. ``info["coefficients"]`` holds
    every sub-environment's current (unnormalised) coefficients, as the per-environment wrapper's would
    in a vector env. For online (within-episode) coefficients use the per-environment wrapper inside the
    vector env.

    Device-resident mode: when the env's observations are torch tensors (numpy stays the default), the
    wrapper works on them where they are: ``info["function_data"]`` is read as tensors on the
    observations' device, the encoder is moved to that device, the coefficients stay there, and the
    observations come back as ``torch.cat`` of the env's and the coefficients (in the observations'
    dtype), with ``info["coefficients"]`` a tensor too; nothing crosses to the host except the one scalar
    of the data check. It supports ``AutoresetMode.NEXT_STEP`` (the Warp env's mode); the results equal
    the numpy path's (tested).

    Args:
        env: a vector env of fe_envs environments with 1-D Box observations.
        encoder: a ``FunctionEncoder``, a path, or None for the encoder shipped for the env's id.
        normalize: standardise the coefficients with the encoder's training statistics.
        allow_other_env: use the encoder on an env other than those its file names (see
            ``FunctionEncodingWrapper``); only the dims are then checked.

    Raises:
        ValueError: at construction, on observations that are not a 1-D Box or an encoder that encodes
            another function than the env id's (``FunctionEncodingWrapper`` lists the checks); at reset and
            step, on missing function data, or data that is complex, not finite or absurdly large.

    Example:
        >>> import gymnasium as gym, torch
        >>> import fe_envs
        >>> from fe_envs.encoder import FunctionEncoder
        >>> from fe_envs.wrappers.vector import FunctionEncodingVectorWrapper
        >>> _ = torch.manual_seed(0)
        >>> encoder = FunctionEncoder(23, 17, n_basis=8, hidden_size=16, n_layers=1)
        >>> envs = gym.make_vec("fe/HalfCheetahHiP-v0", num_envs=2, n_example_points=20)
        >>> envs = FunctionEncodingVectorWrapper(envs, encoder)
        >>> obs, info = envs.reset(seed=0)
        >>> obs.shape
        (2, 25)
    """

    def __init__(
        self,
        env: gym.vector.VectorEnv,
        encoder: Any = None,
        *,
        normalize: bool = True,
        allow_other_env: bool = False,
    ) -> None:
        super().__init__(env)
        base = env.single_observation_space
        if not is_flat_box(base):
            raise ValueError(f"FunctionEncodingVectorWrapper needs 1-D Box observations, got {base}")
        from fe_envs.encoder.fixed_inputs import ExampleCoefficients, declares_fixed_inputs

        self.encoder = resolve_encoder(encoder, env).eval()
        # An env whose examples are at the same inputs every reset: the basis there is kept (fixed_inputs.py).
        self._examples = ExampleCoefficients(self.encoder, declares_fixed_inputs(env))
        env_id = env.spec.id if env.spec is not None else None
        check_encoder_fits(
            self.encoder, env_id, base, env.single_action_space, None, allow_other_env=allow_other_env
        )
        self._check_data = DataCheck(self.encoder)
        self.normalize = normalize
        c_space = coefficient_space(self.encoder)
        self.single_observation_space = concatenated_box(base, c_space)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._mean = self.encoder.coefficient_mean.detach().cpu().numpy().astype(np.float32)
        self._std = self.encoder.coefficient_std.detach().cpu().numpy().astype(np.float32)
        self._coefficients: Any = np.repeat(self._mean[None], self.num_envs, axis=0)
        self._tensors = False  # device-resident mode, set by the first reset's observations

    @property
    def coefficients(self) -> Any:
        """The current coefficients of every sub-environment, (num_envs, *coefficient_shape).

        A numpy array, or a tensor on the observations' device in device-resident mode (a copy either way).
        """
        return self._coefficients.clone() if self._tensors else self._coefficients.copy()

    def reset(self, *, seed: Any = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._set_mode(obs)
        self._update(info, required=True)
        return self._observe(obs), self._with_coefficients(info)

    def step(self, actions: Any):
        obs, rewards, terminations, truncations, info = self.env.step(actions)
        if "final_obs" in info:  # SAME_STEP: the ended episodes, before their successors' coefficients
            if self._tensors:
                raise ValueError(
                    "FunctionEncodingVectorWrapper's device-resident mode (tensor observations) supports "
                    "AutoresetMode.NEXT_STEP; the env gave info['final_obs'] (SAME_STEP)"
                )
            self._encode_final(info)
        self._update(info, required=False)
        return self._observe(obs), rewards, terminations, truncations, self._with_coefficients(info)

    def _set_mode(self, obs: Any) -> None:
        # torch is imported only where tensors can exist: a tensor's module is loaded already.
        torch = sys.modules.get("torch")
        tensors = torch is not None and isinstance(obs, torch.Tensor)
        if tensors == self._tensors and (not tensors or self._coefficients.device == obs.device):
            return
        self._tensors = tensors
        if not tensors:
            self._coefficients = self._coefficients.cpu().numpy()
            return
        # The encoder and every coefficient on the observations' device: no host round trip per reset.
        self.encoder.to(obs.device)
        self._coefficients = torch.as_tensor(self._coefficients, device=obs.device)
        self._mean_t, self._std_t = (torch.as_tensor(a, device=obs.device) for a in (self._mean, self._std))
        self._x_shift = self.encoder.x_mean.detach()
        self._x_scale, self._y_scale = self.encoder.x_std.detach(), self.encoder.y_scale.detach()

    def _encode_final(self, info: dict[str, Any]) -> None:
        ended = np.flatnonzero(info["_final_obs"])
        final_obs = info["final_obs"].copy()
        observed = self._observed()
        dtype = self.single_observation_space.dtype
        for i in ended:
            final_obs[i] = np.concatenate([final_obs[i], observed[i]]).astype(dtype, copy=False)
        info["final_obs"] = final_obs
        final_info = dict(info.get("final_info", {}))
        coefficients = np.zeros_like(self._coefficients)
        coefficients[ended] = self._coefficients[ended]
        final_info["coefficients"] = coefficients
        final_info["_coefficients"] = np.asarray(info["_final_obs"], bool).copy()
        info["final_info"] = final_info

    def _with_coefficients(self, info: dict[str, Any]) -> dict[str, Any]:
        info["coefficients"] = self.coefficients
        info["_coefficients"] = np.ones(self.num_envs, bool)
        return info

    def _check_tensors(self, x: torch.Tensor, y: torch.Tensor, where: str) -> None:
        """``DataCheck`` on the device: one scalar comes back (the largest normalised value)."""
        for name, array, shift, scale in (
            ("x", x, self._x_shift, self._x_scale),
            ("y", y, 0.0, self._y_scale),
        ):
            if array.is_complex():
                raise ValueError(f"{where}['{name}'] must hold real numbers, got dtype {array.dtype}")
            if array.numel() == 0 or array.shape[-1] != scale.shape[0]:
                continue  # the encoder's shape check names it
            largest = float(((array.to(scale.dtype) - shift) / scale).abs().max())
            if largest <= MAX_NORMALIZED:  # False for NaN and inf too: one pass on the common path
                continue
            bad = ~array.isfinite()
            if bad.any():
                raise ValueError(
                    f"{where}['{name}'] must be finite, but {int(bad.sum())} of {array.numel()} entries are "
                    "NaN or inf"
                )
            raise ValueError(
                f"{where}['{name}'] reaches {largest:.3g} in the encoder's normalised units (at most "
                f"{MAX_NORMALIZED:g} accepted): it is not data of the kind the encoder was trained on"
            )

    def _update(self, info: dict[str, Any], required: bool) -> None:
        data = info.get("function_data")
        if data is None:
            if required:
                raise ValueError(
                    "FunctionEncodingVectorWrapper needs info['function_data'] at reset; "
                    f"the sub-environments gave info keys {sorted(info)} (set n_example_points > 0)"
                )
            return
        mask = info.get("_function_data", np.ones(self.num_envs, bool))
        if self._tensors:
            import torch

            device = self._coefficients.device
            rows = torch.as_tensor(mask, dtype=torch.bool, device=device).nonzero().flatten()
            if rows.numel():
                x = torch.as_tensor(data["x"], device=device)[rows]
                y = torch.as_tensor(data["y"], device=device)[rows]
                self._check_tensors(x, y, "info['function_data']")
                with torch.no_grad():
                    c = self._examples.coefficients(x, y)
                self._coefficients[rows] = c.to(self._coefficients.dtype)
            return
        rows = np.flatnonzero(np.asarray(mask))
        if rows.size:
            # One batched solve for every sub-environment that started an episode.
            x, y = np.asarray(data["x"])[rows], np.asarray(data["y"])[rows]
            x, y = self._check_data(x, y, "info['function_data']")
            self._coefficients[rows] = self._examples.coefficients(x, y)

    def _observed(self) -> Any:
        """The coefficients as observed: normalised if asked, flattened, (num_envs, size)."""
        c = self._coefficients
        if self._tensors:
            if self.normalize:
                c = (c - self._mean_t) / self._std_t
            return c.reshape(self.num_envs, -1).float()
        if self.normalize:
            c = (c - self._mean) / self._std
        return c.reshape(self.num_envs, -1).astype(np.float32)

    def _observe(self, obs: Any) -> Any:
        if self._tensors:
            import torch

            return torch.cat([obs, self._observed().to(obs.dtype)], dim=1)
        return np.concatenate([obs, self._observed()], axis=1).astype(
            self.single_observation_space.dtype, copy=False
        )
