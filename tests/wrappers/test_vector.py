"""FunctionEncodingVectorWrapper against per-env FunctionEncodingWrappers, on the stub env."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from fe_envs.encoder import FunctionEncoder
from fe_envs.wrappers import FunctionEncodingWrapper
from fe_envs.wrappers.vector import FunctionEncodingVectorWrapper

from .stub import LinearTaskEnv

EPISODE_LENGTHS = (2, 3, 5)  # staggered: the sub-envs reset at different steps


def stub(length: int) -> gym.Env:
    return gym.wrappers.TimeLimit(LinearTaskEnv(n_example_points=16), max_episode_steps=length)


@pytest.mark.parametrize("normalize", [True, False], ids=["normalized", "raw"])
@pytest.mark.parametrize("autoreset", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP], ids=str)
def test_staggered_resets_re_encode_only_the_envs_that_reset(autoreset, normalize):
    torch.manual_seed(0)
    encoder = FunctionEncoder(2, 1, n_basis=4, hidden_size=16, n_layers=1)
    # Training statistics that make normalising visible (an untrained encoder's are 0 and 1).
    encoder.coefficient_mean.fill_(0.5)
    encoder.coefficient_std.fill_(2.0)
    batched = FunctionEncodingVectorWrapper(
        SyncVectorEnv([lambda n=n: stub(n) for n in EPISODE_LENGTHS], autoreset_mode=autoreset),
        encoder,
        normalize=normalize,
    )
    per_env = SyncVectorEnv(
        [lambda n=n: FunctionEncodingWrapper(stub(n), encoder, normalize=normalize) for n in EPISODE_LENGTHS],
        autoreset_mode=autoreset,
    )
    obs_a, info_a = batched.reset(seed=0)
    obs_b, info_b = per_env.reset(seed=0)
    np.testing.assert_allclose(obs_a, obs_b, rtol=1e-5, atol=1e-6)
    partial_resets = 0
    for _ in range(12):
        action = np.zeros((len(EPISODE_LENGTHS), 1), np.float32)
        obs_a, *_, info_a = batched.step(action)
        obs_b, *_, info_b = per_env.step(action)
        # The coefficients each sub-env has now, and (SAME_STEP) those its ended episode had.
        np.testing.assert_allclose(info_a["coefficients"], info_b["coefficients"], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(obs_a, obs_b, rtol=1e-5, atol=1e-6)
        if "final_obs" in info_a:
            ended = np.flatnonzero(info_b["_final_obs"])
            final_a, final_b = (np.stack([info["final_obs"][i] for i in ended]) for info in (info_a, info_b))
            np.testing.assert_allclose(final_a, final_b, rtol=1e-5, atol=1e-6)
        if "function_data" in info_a:
            started = info_a["_function_data"]
            partial_resets += 0 < started.sum() < len(EPISODE_LENGTHS)
    assert partial_resets >= 4  # the check above saw steps where some sub-envs reset and others did not
