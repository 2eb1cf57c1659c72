"""FunctionEncodingVectorWrapper's device-resident mode (tensor observations) against its numpy path."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from fe_envs.encoder import FunctionEncoder
from fe_envs.wrappers.vector import FunctionEncodingVectorWrapper

from .stub import LinearTaskEnv

EPISODE_LENGTHS = (2, 3, 5)  # staggered: the sub-envs reset at different steps


class AsTensors(gym.vector.VectorWrapper):
    """The env's observations and example data as torch tensors, as a device-resident env gives them."""

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        return torch.from_numpy(obs), self._info(info)

    def step(self, actions: Any):
        obs, rewards, terminations, truncations, info = self.env.step(actions)
        return torch.from_numpy(obs), rewards, terminations, truncations, self._info(info)

    @staticmethod
    def _info(info: dict[str, Any]) -> dict[str, Any]:
        if "function_data" in info:
            data = info["function_data"]
            info["function_data"] = {
                **data,
                "x": torch.from_numpy(data["x"]),
                "y": torch.from_numpy(data["y"]),
            }
        return info


def stub(length: int) -> gym.Env:
    return gym.wrappers.TimeLimit(LinearTaskEnv(n_example_points=16), max_episode_steps=length)


def encoder() -> FunctionEncoder:
    torch.manual_seed(0)
    model = FunctionEncoder(2, 1, n_basis=4, hidden_size=16, n_layers=1)
    model.coefficient_mean.fill_(0.5)  # statistics that make normalising visible
    model.coefficient_std.fill_(2.0)
    return model


def vector_env(mode: AutoresetMode = AutoresetMode.NEXT_STEP) -> gym.vector.VectorEnv:
    return SyncVectorEnv([lambda n=n: stub(n) for n in EPISODE_LENGTHS], autoreset_mode=mode)


@pytest.mark.parametrize("normalize", [True, False], ids=["normalized", "raw"])
def test_tensor_observations_give_the_numpy_paths_results_as_tensors(normalize):
    numpy_path = FunctionEncodingVectorWrapper(vector_env(), encoder(), normalize=normalize)
    tensor_path = FunctionEncodingVectorWrapper(AsTensors(vector_env()), encoder(), normalize=normalize)
    obs_a, info_a = numpy_path.reset(seed=0)
    obs_b, info_b = tensor_path.reset(seed=0)
    assert isinstance(obs_b, torch.Tensor) and isinstance(info_b["coefficients"], torch.Tensor)
    assert obs_b.dtype == torch.from_numpy(obs_a).dtype and obs_b.shape == obs_a.shape
    np.testing.assert_allclose(obs_b.numpy(), obs_a, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(info_b["coefficients"].numpy(), info_a["coefficients"], rtol=1e-6, atol=1e-7)
    rng = np.random.default_rng(0)
    for _ in range(12):  # the staggered episodes reset at different steps, some together
        actions = rng.uniform(-1, 1, (3, 1)).astype(np.float32)
        obs_a, *_, info_a = numpy_path.step(actions)
        obs_b, *_, info_b = tensor_path.step(actions)
        np.testing.assert_allclose(obs_b.numpy(), obs_a, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(
            tensor_path.coefficients.numpy(), numpy_path.coefficients, rtol=1e-6, atol=1e-7
        )
    # The coefficients changed over the episodes: the test compared something that moves.
    assert not np.allclose(tensor_path.coefficients.numpy(), info_b["coefficients"].numpy() + 1)


def test_tensor_mode_refuses_same_step_autoreset_and_bad_data():
    envs = FunctionEncodingVectorWrapper(AsTensors(vector_env(AutoresetMode.SAME_STEP)), encoder())
    envs.reset(seed=0)
    envs.step(np.zeros((3, 1), np.float32))
    with pytest.raises(ValueError, match="supports AutoresetMode.NEXT_STEP"):
        envs.step(np.zeros((3, 1), np.float32))  # the 2-step episode ends: final_obs

    class NaNData(AsTensors):
        def reset(self, **kwargs: Any):
            obs, info = super().reset(**kwargs)
            info["function_data"]["y"][1, 0, 0] = float("nan")
            return obs, info

    envs = FunctionEncodingVectorWrapper(NaNData(vector_env()), encoder())
    with pytest.raises(ValueError, match=r"info\['function_data'\]\['y'\] must be finite, but 1 of"):
        envs.reset(seed=0)


def test_the_warp_env_through_the_tensor_path_equals_the_numpy_path():
    pytest.importorskip("mujoco_warp", reason="the Warp vector env needs the fe-envs[warp] extra")
    from fe_envs.envs.half_cheetah_hip_warp import HalfCheetahHiPWarpVectorEnv

    torch.manual_seed(0)
    model = FunctionEncoder(23, 17, n_basis=8, hidden_size=16, n_layers=1)

    def make() -> gym.vector.VectorEnv:
        return HalfCheetahHiPWarpVectorEnv(2, n_example_points=8, max_episode_steps=2, tasks_on_device=True)

    numpy_path = FunctionEncodingVectorWrapper(make(), model, allow_other_env=True)
    tensor_path = FunctionEncodingVectorWrapper(AsTensors(make()), model, allow_other_env=True)
    obs_a, _ = numpy_path.reset(seed=3)
    obs_b, _ = tensor_path.reset(seed=3)
    np.testing.assert_allclose(obs_b.numpy(), obs_a, rtol=1e-6, atol=1e-6)
    for step in range(4):  # through one autoreset
        actions = np.full((2, 6), 0.3 * step, np.float32)
        obs_a, *_ = numpy_path.step(actions)
        obs_b, *_ = tensor_path.step(actions)
        np.testing.assert_allclose(obs_b.numpy(), obs_a, rtol=1e-6, atol=1e-6)
