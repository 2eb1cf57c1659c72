"""New tasks made on the device (``tasks_on_device=True``) against MjSpec compiles, on Warp's CPU device.

The kernel applies the compiler's rules (affine geometry, capsule masses and inertias from density, the
torso's principal axes, mj_setTotalmass) in float64 and stores float32; MjWarp's ``set_const`` derives the
rest in float32. Measured against the host compile of the same task, field by field: the kernel's fields
equal the compile's values rounded to float32 (0 ulps; up to 2 allowed below, since its float64 sums may
round differently), the set_const ones within 1.7e-6 of each field's scale (bound 1e-5).
"""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("warp", reason="the Warp vector env needs the fe-envs[warp] extra (warp-lang)")
pytest.importorskip("mujoco_warp", reason="the Warp vector env needs the fe-envs[warp] extra (mujoco-warp)")

from fe_envs.envs import cheetah_params as params  # noqa: E402
from fe_envs.envs._warp_sim import PER_WORLD_FIELDS, TASK_FIELDS, AffineGeometry  # noqa: E402
from fe_envs.envs.cheetah_model import CheetahModelBuilder  # noqa: E402
from fe_envs.envs.half_cheetah_hip_warp import HalfCheetahHiPWarpVectorEnv  # noqa: E402

N = 4
KERNEL_RTOL = 2.5e-7  # two float32 ulps, relative
SET_CONST_RTOL = 1e-5
# test_half_cheetah_hip_warp.py's bounds for Warp against MuJoCo C on the same tasks and gait.
EARLY_STEPS, EARLY_POS_TOL, EARLY_VEL_TOL = 20, 1e-3, 2e-2
POS_TOL, VEL_TOL = 0.5, 10.0


def gait(step: int, n: int = N) -> np.ndarray:
    return np.repeat((0.5 * np.sin(0.3 * step + np.arange(6)))[None], n, axis=0).astype(np.float32)


def device_fields(env: HalfCheetahHiPWarpVectorEnv) -> dict[str, np.ndarray]:
    return {name: getattr(env.worlds.model, name).numpy().copy() for name in PER_WORLD_FIELDS}


def assert_world_equals_compile(fields: dict[str, np.ndarray], world: int, ratios: np.ndarray) -> None:
    model = CheetahModelBuilder().build(np.asarray(ratios, dtype=np.float64))
    for name in PER_WORLD_FIELDS:
        device = fields[name][world].astype(np.float64)
        host = np.asarray(getattr(model, name), dtype=np.float64).reshape(device.shape)
        if name in TASK_FIELDS:
            rtol, atol = KERNEL_RTOL, 1e-12
        else:  # float32 sums: relative to the field's scale (cam_poscom0's x is a 3 m minus 3 m cancellation)
            rtol, atol = SET_CONST_RTOL, SET_CONST_RTOL * np.abs(host).max()
        np.testing.assert_allclose(device, host, rtol=rtol, atol=atol, err_msg=f"world {world}: {name}")


@pytest.fixture(scope="module")
def env():
    env = HalfCheetahHiPWarpVectorEnv(N, tasks_on_device=True, n_example_points=8, max_episode_steps=3)
    yield env
    env.close()


def test_every_batched_field_equals_the_host_compile_of_the_same_task(env):
    _, info = env.reset(seed=3)
    fields = device_fields(env)
    for world in range(N):
        assert_world_equals_compile(fields, world, info["task"][world])
    # The derived masses really moved with the task: not the stock model's in any world.
    stock = CheetahModelBuilder().build(np.ones(len(params.NAMES)))
    assert (np.abs(fields["body_mass"][:, 1:] - stock.body_mass[1:]) > 1e-3).any(axis=1).all()
    assert (np.abs(fields["body_iquat"][:, 1] - stock.body_iquat[1]) > 1e-4).any(axis=1).all()
    np.testing.assert_allclose(fields["body_subtreemass"][:, 0], 14.0, rtol=1e-6)  # mj_setTotalmass


def test_exact_ood_tasks_far_from_the_fit_points_equal_the_host_compile(env):
    hidden = np.stack(
        [
            np.full(14, 0.3),
            np.linspace(1.7, 0.3, 14),
            np.r_[3.0, np.full(7, 1.7), np.zeros(6)],
            np.r_[0.25, np.linspace(0.3, 1.7, 7), np.full(6, 3.0)],
        ]
    )
    env.reset(seed=0, options={"hidden_params": hidden})
    fields = device_fields(env)
    for world in range(N):
        assert_world_equals_compile(fields, world, hidden[world])


def test_a_subset_reset_changes_only_its_worlds(env):
    env.reset(seed=7)
    env.step(gait(0))
    before = device_fields(env)
    data = env.worlds.data
    state = [array.numpy().copy() for array in (data.qpos, data.qvel, data.qacc_warmstart)]
    ratios = np.linspace(0.6, 1.4, 14)
    env._device_tasks.set_tasks(np.array([2]), ratios[None])  # one world of four, after a reset of four
    after = device_fields(env)
    assert_world_equals_compile(after, 2, ratios)
    for name in PER_WORLD_FIELDS:
        np.testing.assert_array_equal(after[name][[0, 1, 3]], before[name][[0, 1, 3]], err_msg=name)
    # set_const runs on the simulation's Data: every world's state is left as it was.
    for array, saved in zip((data.qpos, data.qvel, data.qacc_warmstart), state, strict=True):
        np.testing.assert_array_equal(array.numpy(), saved)
    with pytest.raises(ValueError, match="expected ratios of shape"):
        env._device_tasks.set_tasks(np.array([0, 1]), ratios[None])


def test_autoreset_makes_new_tasks_on_the_device(env):
    _, info = env.reset(seed=1)
    for step in range(4):  # three steps, then the autoreset step
        _, _, _, truncated, info = env.step(gait(step))
    assert info["_function_data"].all()
    fields = device_fields(env)
    for world in range(N):
        assert_world_equals_compile(fields, world, info["task"][world])


def test_draws_equal_the_host_path_and_examples_agree():
    host = HalfCheetahHiPWarpVectorEnv(N, n_example_points=8)
    device = HalfCheetahHiPWarpVectorEnv(N, n_example_points=8, tasks_on_device=True)
    obs_h, info_h = host.reset(seed=4)
    obs_d, info_d = device.reset(seed=4)
    np.testing.assert_array_equal(info_d["task"], info_h["task"])
    np.testing.assert_array_equal(obs_d, obs_h)
    np.testing.assert_array_equal(info_d["function_data"]["x"], info_h["function_data"]["x"])
    # Float32 device examples against float64 host ones (the bound of the examples_on_device test).
    np.testing.assert_allclose(info_d["function_data"]["y"], info_h["function_data"]["y"], atol=2e-3)


def test_same_trajectory_as_the_cpu_env_within_todays_bounds():
    """The warp env test's three tasks and one more, Warp with device tasks against MuJoCo C.

    Measured (max over worlds 0, 1, 3 | world 2): first 20 steps 2.6e-4 / 4.0e-3 in positions and
    velocities (today's host path: 2.3e-4 / 5.4e-3), 100 steps 0.023 / 0.54 | 0.71 / 10.6 (host path
    0.013 / 1.06 | 0.30 / 7.5). World 2 (every ratio 1.2) is chaotic: MuJoCo C's own trajectory moves
    0.34 / 4.2 when only its model constants are rounded to float32 (the device's constants give the same
    0.34 / 4.2), so after 20 steps it is held to twice today's bounds, the others to today's.
    """
    hidden = np.stack([np.ones(14), np.linspace(0.6, 1.4, 14), np.full(14, 1.2), np.linspace(1.4, 0.6, 14)])
    warp_env = HalfCheetahHiPWarpVectorEnv(N, reset_noise_scale=0.0, n_example_points=0, tasks_on_device=True)
    cpu = [gym.make("fe/HalfCheetahHiP-v0", reset_noise_scale=0.0, n_example_points=0) for _ in range(N)]
    obs, _ = warp_env.reset(seed=0, options={"hidden_params": hidden})
    cpu_obs = np.stack(
        [
            e.reset(seed=i, options={"hidden_params": h})[0]
            for i, (e, h) in enumerate(zip(cpu, hidden, strict=True))
        ]
    )
    np.testing.assert_allclose(obs, cpu_obs, atol=1e-6)
    late_scale = np.array([1.0, 1.0, 2.0, 1.0])[:, None]
    for step in range(100):
        action = gait(step)
        obs, reward, *_ = warp_env.step(action)
        results = [e.step(a) for e, a in zip(cpu, action, strict=True)]
        error = np.abs(obs - np.stack([r[0] for r in results]))
        if step < EARLY_STEPS:
            assert error[:, :8].max() < EARLY_POS_TOL and error[:, 8:].max() < EARLY_VEL_TOL, (step, error)
            np.testing.assert_allclose(reward, [r[1] for r in results], atol=1e-2)
        else:
            assert (error[:, :8] < POS_TOL * late_scale).all(), (step, error)
            assert (error[:, 8:] < VEL_TOL * late_scale).all(), (step, error)


def test_host_examples_with_device_tasks_are_refused():
    with pytest.raises(ValueError, match="examples_on_device True or None"):
        HalfCheetahHiPWarpVectorEnv(1, tasks_on_device=True, examples_on_device=False)
    HalfCheetahHiPWarpVectorEnv(1, tasks_on_device=True, examples_on_device=False, n_example_points=0)


def test_a_geometry_that_is_not_affine_in_the_ratios_is_refused():
    builder = CheetahModelBuilder()

    def squared_bshin(ratios: np.ndarray) -> object:
        ratios = ratios.copy()
        ratios[params.INDEX["bshin_length"]] **= 2
        return builder.build(ratios)

    with pytest.raises(ValueError, match="not affine"):
        AffineGeometry(squared_bshin, len(params.NAMES), np.linspace(0.6, 1.4, len(params.NAMES)))


@pytest.mark.parametrize("ranges", ["train", "ood", {"friction": 1.3, "torso_length": (0.9, 1.1)}], ids=str)
def test_batched_task_draws_equal_the_samplers_draws_bit_for_bit(ranges):
    from fe_envs.envs.half_cheetah_hip_warp import sample_tasks

    bands = params.make_ranges(ranges)
    rngs_a = [np.random.default_rng(seed) for seed in range(50)]
    rngs_b = [np.random.default_rng(seed) for seed in range(50)]
    for _ in range(3):  # the streams advance alike too
        batched = sample_tasks(bands, rngs_a)
        one_by_one = np.stack([bands.sample(rng) for rng in rngs_b])
        np.testing.assert_array_equal(batched, one_by_one)
    assert sample_tasks(bands, []).shape == (0, len(params.NAMES))


def test_making_and_stepping_the_env_prints_nothing(tmp_path):
    # Warp 1.20 logs every kernel module it loads at INFO, ignoring config.quiet: a library must be silent.
    script = (
        "import numpy as np\n"
        "from fe_envs.envs.half_cheetah_hip_warp import HalfCheetahHiPWarpVectorEnv\n"
        "env = HalfCheetahHiPWarpVectorEnv(2, n_example_points=2, tasks_on_device=True)\n"
        "env.reset(seed=0)\n"
        "env.step(np.zeros((2, 6), np.float32))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, cwd=tmp_path, check=True
    )
    assert done.stdout == ""
    assert list(tmp_path.iterdir()) == []  # nothing written into the working directory either


@pytest.mark.parametrize(
    ("worlds", "subset_worlds"),
    [([3, 0, 2], 2), ([1], 256), ([3, 0, 2], 4)],
    ids=["gathered-in-two-groups", "one-world-one-slot", "in-place"],
)
def test_examples_of_some_worlds_equal_those_of_the_full_batch(env, worlds, subset_worlds):
    env.reset(seed=9)
    rng = np.random.default_rng(0)
    qpos = np.concatenate([np.zeros((5, N, 1)), rng.normal(0, 0.1, (5, N, 8))], axis=2)
    qvel, ctrl = rng.normal(0, 1, (5, N, 9)), rng.uniform(-1, 1, (5, N, 6))
    full_qpos, full_qvel = env.worlds.one_step_from(qpos, qvel, ctrl)
    env.worlds.subset_worlds = subset_worlds
    worlds = np.array(worlds)
    try:
        part = env.worlds.one_step_from_worlds(worlds, qpos[:, worlds], qvel[:, worlds], ctrl[:, worlds])
    finally:
        env.worlds.subset_worlds = 256
    # The same constants and start states in float32: the same simulation.
    np.testing.assert_allclose(part[0], full_qpos[:, worlds], rtol=0, atol=1e-6)
    np.testing.assert_allclose(part[1], full_qvel[:, worlds], rtol=0, atol=1e-5)
    assert np.abs(full_qvel[:, 0] - full_qvel[:, 3]).max() > 1e-3  # the worlds differ: order checked
