"""Wrapped fe environments with off-the-shelf tooling: checkers, vector envs, Stable-Baselines3."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import fe_envs  # noqa: F401
from fe_envs.encoder import FunctionEncoder
from fe_envs.wrappers import FunctionEncodingWrapper, FunctionSpec, TaskContextWrapper
from fe_envs.wrappers.vector import FunctionEncodingVectorWrapper
from tests.conftest import make_stock_half_cheetah

CHEETAH = {"id": "fe/HalfCheetahHiP-v0", "kwargs": {"n_example_points": 32}, "dims": (23, 17)}
PACMAN = {"id": "fe/MsPacmanGoal-v0", "kwargs": {"obs_type": "ram", "n_example_points": 100,
                                                 "function_data": "random"}, "dims": (2, 1)}  # fmt: skip
TAG = {"id": "fe/TagPO-v0", "kwargs": {"n_example_points": 64}, "dims": (2, 5)}
ENVS = [CHEETAH, PACMAN, TAG]
# Warnings that checking any wrapper (or the tag env's paper-given Box(0, 1) actions) brings.
EXPECTED_WARNINGS = ("is different from the unwrapped version", "symmetric and normalized Box action space")


def small_encoder(n, m, k=8):
    torch.manual_seed(0)
    return FunctionEncoder(n, m, n_basis=k, hidden_size=16, n_layers=1)


def make(case, **wrapper_kwargs):
    return FunctionEncodingWrapper(
        gym.make(case["id"], **case["kwargs"]), small_encoder(*case["dims"]), **wrapper_kwargs
    )


@pytest.mark.parametrize("case", ENVS, ids=lambda c: c["id"])
@pytest.mark.parametrize("source", ["examples", "online"])
def test_gymnasium_and_sb3_checkers_pass(case, source):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make(case, source=source, update_every=5)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
        sb3_check_env(env, warn=True)
    unexpected = [str(w.message) for w in caught if not any(e in str(w.message) for e in EXPECTED_WARNINGS)]
    assert unexpected == []
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        assert env.observation_space.contains(obs)
        obs, *_ = env.step(env.action_space.sample())


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_wrapped_envs_in_make_vec(mode):
    encoder = small_encoder(23, 17)
    envs = gym.make_vec(
        "fe/HalfCheetahHiP-v0",
        num_envs=2,
        vectorization_mode=mode,
        n_example_points=16,
        wrappers=[lambda env: FunctionEncodingWrapper(env, encoder)],
    )
    try:
        obs, info = envs.reset(seed=[0, 1])
        assert obs.shape == (2, 17 + 8) and envs.single_observation_space.shape == (25,)
        for seed, row in zip((0, 1), obs, strict=True):
            single = FunctionEncodingWrapper(gym.make("fe/HalfCheetahHiP-v0", n_example_points=16), encoder)
            np.testing.assert_allclose(single.reset(seed=seed)[0], row, rtol=1e-5, atol=1e-6)
        envs.step(envs.action_space.sample())
    finally:
        envs.close()


@pytest.mark.parametrize("autoreset", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP], ids=str)
def test_vector_wrapper_matches_the_per_env_wrapper_across_autoresets(autoreset):
    encoder = small_encoder(23, 17)
    kwargs = {"n_example_points": 16, "max_episode_steps": 3, "vector_kwargs": {"autoreset_mode": autoreset}}
    batched = FunctionEncodingVectorWrapper(
        gym.make_vec("fe/HalfCheetahHiP-v0", num_envs=3, **kwargs), encoder
    )
    per_env = gym.make_vec(
        "fe/HalfCheetahHiP-v0",
        num_envs=3,
        wrappers=[lambda env: FunctionEncodingWrapper(env, encoder)],
        **kwargs,
    )
    assert batched.single_observation_space == per_env.single_observation_space
    obs_a, info_a = batched.reset(seed=7)
    obs_b, info_b = per_env.reset(seed=7)
    np.testing.assert_allclose(obs_a, obs_b, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(info_a["coefficients"], info_b["coefficients"], rtol=1e-5, atol=1e-5)
    actions = np.random.default_rng(0).uniform(-1, 1, (8, 3, 6)).astype(np.float32)
    resets = 0
    for action in actions:  # crosses two autoresets
        obs_a, *_, info_a = batched.step(action)
        obs_b, *_, info_b = per_env.step(action)
        resets += "function_data" in info_a
        np.testing.assert_allclose(obs_a, obs_b, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(info_a["coefficients"], info_b["coefficients"], rtol=1e-5, atol=1e-5)
        assert ("final_obs" in info_a) == ("final_obs" in info_b)
        if "final_obs" in info_a:
            ended = np.flatnonzero(info_b["_final_obs"])
            np.testing.assert_array_equal(info_a["_final_obs"], info_b["_final_obs"])
            for i in ended:
                assert batched.single_observation_space.contains(info_a["final_obs"][i])
                np.testing.assert_allclose(
                    info_a["final_obs"][i], info_b["final_obs"][i], rtol=1e-5, atol=1e-5
                )
            np.testing.assert_allclose(
                info_a["final_info"]["coefficients"][ended],
                info_b["final_info"]["coefficients"][ended],
                rtol=1e-5,
                atol=1e-5,
            )
    assert resets == 2
    with pytest.raises(ValueError, match="needs info\\['function_data'\\] at reset"):
        FunctionEncodingVectorWrapper(
            gym.make_vec("fe/HalfCheetahHiP-v0", num_envs=1, n_example_points=0), encoder
        ).reset()


def test_sb3_ppo_and_dqn_learn_on_wrapped_envs():
    from stable_baselines3 import DQN, PPO

    cheetah = make(CHEETAH)
    PPO("MlpPolicy", cheetah, n_steps=256, batch_size=64, n_epochs=1, seed=0, device="cpu").learn(1024)
    pacman = TaskContextWrapper(gym.make("fe/MsPacmanGoal-v0", obs_type="ram", n_example_points=0))
    DQN("MlpPolicy", pacman, learning_starts=100, buffer_size=2000, seed=0, device="cpu").learn(600)
    pacman_fe = make(PACMAN)
    DQN("MlpPolicy", pacman_fe, learning_starts=100, buffer_size=2000, seed=0, device="cpu").learn(600)


def test_encodes_a_stock_half_cheetah_with_a_user_xml_online(tmp_path):
    import os

    stock_xml = os.path.join(os.path.dirname(gym.__file__), "envs", "mujoco", "assets", "half_cheetah.xml")
    # A user's own model: the stock cheetah with every gear halved.
    text = open(stock_xml).read()
    for gear in ("120", "90", "60", "30"):
        text = text.replace(f'gear="{gear}"', f'gear="{int(gear) // 2}"')
    xml = tmp_path / "weak_cheetah.xml"
    xml.write_text(text)
    env = make_stock_half_cheetah(xml_file=str(xml))
    wrapped = FunctionEncodingWrapper(
        env,
        small_encoder(23, 17),
        source="online",
        function_spec=FunctionSpec.transition(17, 6),
        update_every=10,
    )
    obs, info = wrapped.reset(seed=0)
    first = info["coefficients"]
    for _ in range(20):
        obs, *_, info = wrapped.step(wrapped.action_space.sample())
    assert obs.shape == (25,) and not np.allclose(info["coefficients"], first)


def test_sb3_multi_input_dqn_trains_on_the_wrapped_pixel_env_with_defaults():
    from stable_baselines3 import DQN

    env = FunctionEncodingWrapper(gym.make("fe/MsPacmanGoal-v0"))  # the shipped encoder, frames
    model = DQN(
        "MultiInputPolicy",
        env,
        learning_starts=100,
        buffer_size=500,
        batch_size=16,
        train_freq=4,
        seed=0,
        device="cpu",
    )
    before = [p.detach().clone() for p in model.q_net.parameters()]
    model.learn(300)
    assert model.num_timesteps == 300 and model._n_updates > 0
    changed = [not torch.equal(a, b) for a, b in zip(before, model.q_net.parameters(), strict=True)]
    assert all(changed), "every layer, the CNN's and the context's, should have been updated"
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(int(action))
