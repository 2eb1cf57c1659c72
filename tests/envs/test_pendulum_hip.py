"""fe/PendulumHiP: Pendulum-v1 at the defaults, each hidden parameter matters, the info contract's data is
the dynamics, and the argument checks. The registry-wide checks (check_env, determinism, pickling, vector
envs) run in test_registry.py."""

import pickle

import gymnasium as gym
import numpy as np
import pytest

import fe_envs  # noqa: F401
from fe_envs.envs.pendulum_hip import HIDDEN_PARAMETERS, NAMES, PendulumHiPEnv

DEFAULTS = {p.name: p.default for p in HIDDEN_PARAMETERS}


def rollout(env, hidden_params, seed=3, steps=30):
    obs, _ = env.reset(seed=seed, options={"hidden_params": hidden_params})
    actions = np.random.default_rng(0).uniform(-2.0, 2.0, (steps, 1)).astype(np.float32)
    out, rewards = [obs], []
    for action in actions:
        obs, reward, *_ = env.step(action)
        out.append(obs)
        rewards.append(reward)
    return np.array(out), np.array(rewards)


def test_the_defaults_reproduce_pendulum_v1():
    ours, reference = PendulumHiPEnv(n_example_points=0), gym.make("Pendulum-v1").unwrapped
    obs, rewards = rollout(ours, DEFAULTS)
    ref_obs, _ = reference.reset(seed=3)
    ref = [ref_obs]
    ref_rewards = []
    for action in np.random.default_rng(0).uniform(-2.0, 2.0, (30, 1)).astype(np.float32):
        ref_obs, reward, *_ = reference.step(action)
        ref.append(ref_obs)
        ref_rewards.append(reward)
    np.testing.assert_array_equal(obs[0], ref[0])  # the same start state from the same seed
    np.testing.assert_allclose(obs, np.array(ref), atol=1e-5)
    np.testing.assert_allclose(rewards, np.array(ref_rewards, dtype=np.float64), rtol=1e-5)


@pytest.mark.parametrize("name", NAMES)
def test_each_hidden_parameter_changes_a_seeded_rollout(name):
    env = PendulumHiPEnv(n_example_points=0)
    param = next(p for p in HIDDEN_PARAMETERS if p.name == name)
    base, _ = rollout(env, DEFAULTS)
    changed, _ = rollout(env, {**DEFAULTS, name: param.high})
    assert not np.allclose(base, changed)


def test_function_data_and_samples_are_transitions_of_the_episode_dynamics():
    env = PendulumHiPEnv(n_example_points=50)
    _, info = env.reset(seed=0)
    data = info["function_data"]
    assert data["x"].shape == (50, 4) and data["y"].shape == (50, 3)
    np.testing.assert_allclose(data["y"], env.simulate_transitions(data["x"]), atol=1e-6)
    obs, *_, step_info = env.step(np.array([5.0], np.float32))  # clipped to 2
    sample = step_info["function_sample"]
    assert sample["x"][3] == 2.0
    np.testing.assert_allclose(sample["x"][:3] + sample["y"], obs, atol=1e-6)
    np.testing.assert_allclose(env.simulate_transitions(sample["x"][None])[0], sample["y"], atol=1e-6)
    np.testing.assert_array_equal(step_info["task"], info["task"])


def test_tasks_follow_the_seed_only_and_lie_in_the_ranges():
    tasks = []
    for n_points in (0, 7):
        env = PendulumHiPEnv(n_example_points=n_points)
        tasks.append([env.reset(seed=5 if i == 0 else None)[1]["task"] for i in range(20)])
    np.testing.assert_array_equal(tasks[0], tasks[1])  # the task stream does not depend on the examples
    assert all(env.task_space.contains(task) for task in tasks[0])
    assert len({tuple(t) for t in tasks[0]}) == 20


def test_set_hidden_params_and_sample_hidden_params_are_public():
    env = PendulumHiPEnv(n_example_points=0)
    env.reset(seed=0)
    env.set_hidden_params({"length": 1.5})
    np.testing.assert_array_equal(env.task, np.array([1.0, 1.5, 10.0, 0.0], np.float32))
    draw = env.sample_hidden_params(np.random.default_rng(0))
    assert env.task_space.contains(draw.astype(np.float32))


@pytest.mark.parametrize(
    "value, message",
    [
        ({"mass": 0.0}, "mass, length, gravity > 0"),
        ({"damping": -0.1}, "damping >= 0"),
        ({"spring": 1.0}, "unknown hidden parameter"),
        ([1.0, 1.0], "4 values"),
        ([1.0, np.nan, 10.0, 0.0], "finite"),
    ],
)
def test_bad_hidden_params_are_refused_by_name(value, message):
    env = PendulumHiPEnv(n_example_points=0)
    with pytest.raises(ValueError, match=message):
        env.reset(seed=0, options={"hidden_params": value})


def test_argument_checks():
    with pytest.raises(ValueError, match="n_example_points"):
        PendulumHiPEnv(n_example_points=-1)
    with pytest.raises(ValueError, match="render_mode"):
        PendulumHiPEnv(render_mode="ansi")
    env = PendulumHiPEnv(n_example_points=0)
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"goal": 1})
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(1, np.float32))
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="call reset"):
        pickle.loads(pickle.dumps(env)).step(np.zeros(1, np.float32))
    for bad in (np.zeros(2, np.float32), np.array([np.inf], np.float32)):
        with pytest.raises(ValueError, match="one finite number"):
            env.step(bad)


def test_rgb_array_frames_show_the_angle_and_length():
    env = gym.make("fe/PendulumHiP-v0", render_mode="rgb_array", n_example_points=0)
    env.reset(seed=0, options={"hidden_params": {"length": 0.5}})
    short = env.render()
    env.reset(seed=0, options={"hidden_params": {"length": 1.5}})
    long = env.render()
    assert short.shape == long.shape == (256, 256, 3) and short.dtype == np.uint8
    assert (long < 255).sum() > (short < 255).sum()  # a longer rod covers more pixels
    env.step(np.array([2.0], np.float32))
    assert not np.array_equal(env.render(), long)
