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


def test_examples_at_the_same_inputs_every_reset_give_the_plain_coefficients():
    """fe/TagPO-v1 with fixed example inputs: both wrappers keep the basis at them
    (fe_envs.encoder.fixed_inputs) and observe what a plain encoding of the reset's examples gives."""
    import fe_envs  # noqa: F401  (registers fe/TagPO-v1)
    from fe_envs.wrappers.pretrained import load_pretrained

    encoder = load_pretrained("fe/TagPO-v1")
    kwargs = {"n_example_points": 2000, "example_inputs": "fixed"}
    single = FunctionEncodingWrapper(gym.make("fe/TagPO-v1", **kwargs), encoder, normalize=False)
    batched = FunctionEncodingVectorWrapper(
        SyncVectorEnv([lambda: gym.make("fe/TagPO-v1", **kwargs)] * 2), encoder, normalize=False
    )
    for seed in (0, 1, 2):
        obs, info = single.reset(seed=seed)
        data = info["function_data"]
        np.testing.assert_allclose(obs[2:], encoder.compute_coefficients(data["x"], data["y"]), atol=1e-4)
        obs, info = batched.reset(seed=seed)
        data = info["function_data"]
        plain = encoder.compute_coefficients(data["x"], data["y"])
        np.testing.assert_allclose(obs[:, 2:], plain, atol=1e-4)
    assert single._examples.fixed is not None and batched._examples.fixed is not None
    # The same seed, the same observation to the last bit (the first reset took the same path).
    assert single.reset(seed=0)[0].tobytes() == single.reset(seed=0)[0].tobytes()
    assert batched.reset(seed=0)[0].tobytes() == batched.reset(seed=0)[0].tobytes()
