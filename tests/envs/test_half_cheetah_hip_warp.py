"""The MuJoCo Warp vector env of fe/HalfCheetahHiP against the CPU env, on Warp's CPU device.

The first test to build a Warp env compiles MjWarp's kernels (≈ 35 s, cached in ~/.cache/warp); the
module shares one small env where it can and keeps worlds and steps few.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("warp", reason="the Warp vector env needs the fe-envs[warp] extra (warp-lang)")
pytest.importorskip("mujoco_warp", reason="the Warp vector env needs the fe-envs[warp] extra (mujoco-warp)")

import fe_envs  # noqa: E402,F401  (registers the ids)
from fe_envs.envs import cheetah_params as params  # noqa: E402
from fe_envs.envs.half_cheetah_hip import HalfCheetahHiPEnv  # noqa: E402
from fe_envs.envs.half_cheetah_hip_warp import HalfCheetahHiPWarpVectorEnv  # noqa: E402

N = 3
# Float32 Warp against float64 MuJoCo C, same tasks, same gait, reset_noise_scale=0. Contacts make the
# trajectory chaotic: MuJoCo C itself, with its start velocities moved by 1e-6 (float32 rounding), ends
# 100 steps of this gait up to 0.06 apart in positions and 1.4 in velocities. Measured Warp-vs-C
# differences: <= 2.3e-4 / 5.4e-3 over the first 20 steps, <= 0.14 / 5.6 over 100. The bounds:
EARLY_STEPS, EARLY_POS_TOL, EARLY_VEL_TOL = 20, 1e-3, 2e-2
POS_TOL, VEL_TOL = 0.5, 10.0  # over all 100 steps: the same motion, not a different gait


def make_vec(env_id: str, num_envs: int, **kwargs) -> gym.vector.VectorEnv:
    """The Warp twin of ``env_id`` through its registered id, as users make it."""
    if env_id == "fe/HalfCheetahHiP-OOD-v0":
        kwargs = {"ranges": "ood", **kwargs}
    return gym.make_vec("fe/HalfCheetahHiP-Warp-v0", num_envs=num_envs, **kwargs)


def gait(step: int, n: int = N) -> np.ndarray:
    return np.repeat((0.5 * np.sin(0.3 * step + np.arange(6)))[None], n, axis=0).astype(np.float32)


@pytest.fixture(scope="module")
def envs():
    env = make_vec(
        "fe/HalfCheetahHiP-v0",
        N,
        device="cpu",
        n_example_points=8,
        max_episode_steps=4,
    )
    yield env
    env.close()


def test_same_trajectory_as_the_cpu_env_for_the_same_tasks_and_actions():
    hidden = np.stack([np.ones(14), np.linspace(0.6, 1.4, 14), np.full(14, 1.2)])
    warp_env = HalfCheetahHiPWarpVectorEnv(N, reset_noise_scale=0.0, n_example_points=0)
    cpu = [gym.make("fe/HalfCheetahHiP-v0", reset_noise_scale=0.0, n_example_points=0) for _ in range(N)]
    obs, _ = warp_env.reset(seed=0, options={"hidden_params": hidden})
    cpu_obs = np.stack(
        [
            env.reset(seed=i, options={"hidden_params": h})[0]
            for i, (env, h) in enumerate(zip(cpu, hidden, strict=True))
        ]
    )
    np.testing.assert_allclose(obs, cpu_obs, atol=1e-6)
    for step in range(100):
        action = gait(step)
        obs, reward, *_ = warp_env.step(action)
        results = [env.step(a) for env, a in zip(cpu, action, strict=True)]
        error = np.abs(obs - np.stack([r[0] for r in results]))
        early = step < EARLY_STEPS
        assert error[:, :8].max() < (EARLY_POS_TOL if early else POS_TOL), (step, error)
        assert error[:, 8:].max() < (EARLY_VEL_TOL if early else VEL_TOL), (step, error)
        if early:
            np.testing.assert_allclose(reward, [r[1] for r in results], atol=1e-2)


def test_matches_sync_vector_env_draws_tasks_start_states_and_examples(envs):
    obs, info = envs.reset(seed=5)
    reference = gym.make_vec(
        "fe/HalfCheetahHiP-v0", num_envs=N, vectorization_mode="sync", n_example_points=8
    )
    ref_obs, ref_info = reference.reset(seed=5)
    np.testing.assert_allclose(obs, ref_obs, atol=1e-6)  # float32 storage of the start state
    np.testing.assert_array_equal(info["task"], ref_info["task"])
    np.testing.assert_array_equal(info["function_data"]["x"], ref_info["function_data"]["x"])
    np.testing.assert_array_equal(info["function_data"]["y"], ref_info["function_data"]["y"])


def test_every_hidden_parameter_changes_its_own_world_and_no_other():
    warp_env = HalfCheetahHiPWarpVectorEnv(N, reset_noise_scale=0.0, n_example_points=0)
    actions = [gait(k) for k in range(10)]

    def rollout(hidden: np.ndarray) -> np.ndarray:
        warp_env.reset(seed=0, options={"hidden_params": hidden})
        return np.stack([warp_env.step(a)[0] for a in actions])

    base = rollout(np.ones((N, 14)))
    for index, name in enumerate(params.NAMES):
        hidden = np.ones((N, 14))
        hidden[1, index] = 1.3
        changed = rollout(hidden)
        assert np.abs(changed[:, 1] - base[:, 1]).max() > 1e-4, name
        np.testing.assert_array_equal(changed[:, [0, 2]], base[:, [0, 2]], err_msg=name)


def test_autoreset_resamples_the_task_next_step_with_reset_info(envs):
    obs, info = envs.reset(seed=1)
    first = info["task"].copy()
    for _ in range(4):
        obs, reward, terminated, truncated, info = envs.step(gait(0))
    assert truncated.all() and not terminated.any()
    np.testing.assert_array_equal(info["task"], first)
    obs, reward, terminated, truncated, info = envs.step(gait(1))
    np.testing.assert_array_equal(reward, 0.0)
    assert info["_function_data"].all() and not info["_function_sample"].any()
    assert info["function_data"]["x"].shape == (N, 8, 23) and info["function_data"]["y"].shape == (N, 8, 17)
    assert (info["task"] != first).all()
    obs, reward, terminated, truncated, info = envs.step(gait(2))
    assert "function_data" not in info and info["_function_sample"].all() and (reward != 0).all()


def test_seeding_is_reproducible_and_seeds_differ(envs):
    obs_a, info_a = envs.reset(seed=11)
    step_a = envs.step(gait(0))[0]
    obs_b, info_b = envs.reset(seed=11)
    step_b = envs.step(gait(0))[0]
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(step_a, step_b)
    np.testing.assert_array_equal(info_a["task"], info_b["task"])
    assert not np.array_equal(envs.reset(seed=12)[1]["task"], info_a["task"])
    assert len({tuple(row) for row in info_a["task"]}) == N  # each world its own task


def test_info_contract_and_spaces(envs):
    assert envs.single_observation_space.shape == (17,) and envs.observation_space.shape == (N, 17)
    assert (
        envs.action_space.shape == (N, 6)
        and envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    )
    obs, info = envs.reset(seed=2)
    assert envs.observation_space.contains(obs) and obs.dtype == np.float64
    assert info["task"].shape == (N, 14) and info["task"].dtype == np.float32 and info["_task"].all()
    assert all(envs.unwrapped.task_space.contains(t) for t in info["task"])
    obs2, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    assert envs.observation_space.contains(obs2)
    assert reward.shape == (N,) and terminated.dtype == bool and truncated.dtype == bool
    sample = info["function_sample"]
    assert sample["x"].shape == (N, 23) and sample["y"].shape == (N, 17) and sample["x"].dtype == np.float32
    np.testing.assert_allclose(sample["x"][:, :17], obs.astype(np.float32))
    np.testing.assert_allclose(sample["y"], (obs2 - obs).astype(np.float32), atol=1e-5)
    for key in ("x_position", "x_velocity", "reward_forward", "reward_ctrl"):
        assert info[key].shape == (N,) and info[f"_{key}"].all()
    np.testing.assert_allclose(reward, info["reward_forward"] + info["reward_ctrl"])
    assert obs2 is not envs.step(gait(0))[0]


def test_exact_hidden_params_and_bad_inputs(envs):
    hidden = np.full((N, 14), 1.1)
    hidden[2, 0] = 0.7
    _, info = envs.reset(options={"hidden_params": hidden})
    np.testing.assert_allclose(info["task"], hidden.astype(np.float32))
    _, info = envs.reset(options={"hidden_params": {"friction": 1.5}})
    assert (info["task"][:, 0] == 1.5).all() and (info["task"][:, 1:] == 1).all()
    with pytest.raises(ValueError, match="one row per world"):
        envs.reset(options={"hidden_params": np.ones((N + 1, 14))})
    with pytest.raises(ValueError, match="must be finite and > 0"):
        envs.reset(options={"hidden_params": np.zeros((N, 14))})
    with pytest.raises(ValueError, match="unknown reset option"):
        envs.reset(options={"tasks": 1})
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="Action dimension mismatch"):
        envs.step(np.zeros((N, 5)))
    with pytest.raises(ValueError, match="finite"):
        envs.step(np.full((N, 6), np.nan))
    with pytest.raises(TypeError, match="unknown keyword"):
        HalfCheetahHiPWarpVectorEnv(1, render_mode="rgb_array")


def test_ood_id_draws_outside_the_training_ranges():
    envs = make_vec("fe/HalfCheetahHiP-OOD-v0", 2, device="cpu", n_example_points=0)
    _, info = envs.reset(seed=0)
    for param, column in zip(params.HIDDEN_PARAMETERS, info["task"].T, strict=True):
        low, high = param.train
        assert ((column <= low + 1e-6) | (column >= high - 1e-6)).all(), param.name


def test_only_the_warp_id_makes_the_warp_env_and_the_cpu_ids_keep_wrappers():
    envs = make_vec("fe/HalfCheetahHiP-v0", 2, device="cpu", n_example_points=0)
    assert isinstance(envs, HalfCheetahHiPWarpVectorEnv)
    envs.close()
    assert isinstance(gym.make("fe/HalfCheetahHiP-Warp-v0").unwrapped, HalfCheetahHiPEnv)
    cpu = gym.make_vec("fe/HalfCheetahHiP-v0", num_envs=2, wrappers=[gym.wrappers.RecordEpisodeStatistics])
    assert isinstance(cpu, gym.vector.SyncVectorEnv)
    cpu.close()


def test_a_diverging_world_is_truncated_and_reset_alone():
    warp_env = HalfCheetahHiPWarpVectorEnv(N, n_example_points=0)
    hidden = np.ones((N, 14))
    hidden[1, params.GEARS] = 1e4
    warp_env.reset(seed=0, options={"hidden_params": hidden})
    with pytest.warns(RuntimeWarning, match=r"diverged .* world\(s\) \[1\]"):
        obs, reward, terminated, truncated, info = warp_env.step(np.ones((N, 6), np.float32))
    np.testing.assert_array_equal(info["unstable"], [False, True, False])
    np.testing.assert_array_equal(truncated, [False, True, False])
    assert reward[1] == 0.0 and (reward[[0, 2]] != 0).all() and not terminated.any()
    np.testing.assert_array_equal(obs[1], 0.0)  # qpos0 without the x position, at rest


def test_examples_on_the_device_match_the_host_simulator():
    on_device = HalfCheetahHiPWarpVectorEnv(N, n_example_points=8, examples_on_device=True)
    host = HalfCheetahHiPWarpVectorEnv(N, n_example_points=8)
    device_data = on_device.reset(seed=4)[1]["function_data"]
    host_data = host.reset(seed=4)[1]["function_data"]
    np.testing.assert_array_equal(device_data["x"], host_data["x"])
    # Float32 one-step simulations against float64: measured max |Δ| 1.4e-4 where |y| reaches 25.
    np.testing.assert_allclose(device_data["y"], host_data["y"], atol=2e-3)
    on_device.step(gait(0))
    assert on_device.reset(seed=4)[1]["function_data"]["y"].tolist() == device_data["y"].tolist()
