"""Tasks that change within an episode (task_change_every, task_change_rate): pendulum and cheetah."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import fe_envs  # noqa: F401  (registers the ids)
from fe_envs.envs.half_cheetah_hip import WHOLE_STATE, HalfCheetahHiPEnv
from fe_envs.envs.pendulum_hip import PendulumHiPEnv
from fe_envs.envs.tag import TagPOEnv

ENVS = {
    "pendulum": (PendulumHiPEnv, {"n_example_points": 8}),
    "cheetah": (HalfCheetahHiPEnv, {"n_example_points": 8}),
}


def make(family: str, **kwargs):
    cls, extra = ENVS[family]
    return cls(**extra, **kwargs)


def actions(env, n: int, seed: int = 0) -> np.ndarray:
    high = env.action_space.high
    return np.random.default_rng(seed).uniform(-high, high, (n, *env.action_space.shape)).astype(np.float32)


def episode(env, seed: int, n_steps: int):
    """(first obs, reset info, [(obs, reward, info) per step]) under fixed actions."""
    obs, info = env.reset(seed=seed)
    steps = [env.step(a) for a in actions(env, n_steps)]
    return obs, info, [(o, r, i) for o, r, _, _, i in steps]


def changes(steps) -> list[tuple[int, np.ndarray]]:
    return [(i["task_change"]["step"], i["task_change"]["task"]) for _, _, i in steps if "task_change" in i]


@pytest.mark.parametrize("family", ENVS)
def test_off_by_default_and_the_option_leaves_first_tasks_starts_and_examples_as_they_were(family):
    plain, changing = make(family), make(family, task_change_every=5)
    for seed in (0, 3):
        obs_a, info_a, steps_a = episode(plain, seed, 12)
        obs_b, info_b, steps_b = episode(changing, seed, 12)
        assert changes(steps_a) == []
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(info_a["task"], info_b["task"])
        np.testing.assert_array_equal(info_a["function_data"]["y"], info_b["function_data"]["y"])
        # Identical up to the first change (steps 1..5), different after it.
        for (o_a, r_a, _), (o_b, r_b, _) in zip(steps_a[:5], steps_b[:5], strict=True):
            np.testing.assert_array_equal(o_a, o_b)
            assert r_a == r_b
        assert not np.array_equal(steps_a[-1][2]["task"], steps_b[-1][2]["task"])
    # The task sequence across episodes is the same with and without changes.
    np.testing.assert_array_equal(plain.reset()[1]["task"], changing.reset()[1]["task"])


@pytest.mark.parametrize("family", ENVS)
def test_a_schedule_changes_the_task_before_steps_n_plus_1_2n_plus_1_and_info_reports_it(family):
    env = make(family, task_change_every=4)
    _, info, steps = episode(env, 1, 13)
    assert [step for step, _ in changes(steps)] == [5, 9, 13]
    tasks = [info["task"]] + [i["task"] for _, _, i in steps]  # tasks[t]: the task of step t
    for t in range(1, 14):
        if t in (5, 9, 13):
            change = steps[t - 1][2]["task_change"]
            assert change["step"] == t and change["task"].dtype == np.float32
            np.testing.assert_array_equal(change["task"], tasks[t])
            assert not np.array_equal(tasks[t], tasks[t - 1])
        else:
            assert "task_change" not in steps[t - 1][2]
            np.testing.assert_array_equal(tasks[t], tasks[t - 1])
    np.testing.assert_array_equal(env.task, tasks[13])
    lows, highs = env.task_space.low, env.task_space.high
    if family == "pendulum":  # the cheetah's task_space is every positive ratio, not its training band
        assert all(np.all((lows <= task) & (task <= highs)) for _, task in changes(steps))


@pytest.mark.parametrize("family", ENVS)
def test_a_random_rate_is_reproducible_from_the_seed_and_has_that_rate(family):
    n_steps = 600 if family == "pendulum" else 300
    env_a, env_b = make(family, task_change_rate=0.1), make(family, task_change_rate=0.1)
    first = changes(episode(env_a, 11, n_steps)[2])
    second = changes(episode(env_b, 11, n_steps)[2])
    assert [s for s, _ in first] == [s for s, _ in second]
    np.testing.assert_array_equal([t for _, t in first], [t for _, t in second])
    # A reset with the same seed replays the same changes; another seed gives others.
    assert [s for s, _ in changes(episode(env_a, 11, n_steps)[2])] == [s for s, _ in first]
    assert [s for s, _ in changes(episode(env_a, 12, n_steps)[2])] != [s for s, _ in first]
    # 0.1 a step over steps 2..n: a binomial count, its standard deviation about 0.3 sqrt(n).
    expected = 0.1 * (n_steps - 1)
    assert abs(len(first) - expected) < 4 * 0.3 * np.sqrt(n_steps)
    assert min(s for s, _ in first) >= 2


@pytest.mark.parametrize("family", ENVS)
def test_rate_one_changes_before_every_step_after_the_first(family):
    _, _, steps = episode(make(family, task_change_rate=1.0), 0, 6)
    assert [s for s, _ in changes(steps)] == [2, 3, 4, 5, 6]


def test_pendulum_dynamics_after_a_change_are_a_fresh_env_with_the_new_task():
    env = make("pendulum", task_change_every=10)
    _, info, steps = episode(env, 2, 19)
    new_task = steps[10][2]["task_change"]["task"]
    fresh, old = PendulumHiPEnv(n_example_points=0), PendulumHiPEnv(n_example_points=0)
    fresh.reset(seed=0, options={"hidden_params": env.hidden_params})  # float64, the task in force
    old.reset(seed=0, options={"hidden_params": info["task"].astype(np.float64)})
    np.testing.assert_allclose(fresh.task, new_task)
    x = np.array([i["function_sample"]["x"] for _, _, i in steps[10:]])
    y = np.array([i["function_sample"]["y"] for _, _, i in steps[10:]])
    np.testing.assert_allclose(y, fresh.simulate_transitions(x), atol=2e-5)
    assert np.abs(y - old.simulate_transitions(x)).max() > 1e-3  # the test can tell the tasks apart


def test_cheetah_dynamics_after_a_change_are_a_fresh_env_with_the_new_task():
    env = make("cheetah", task_change_every=10)
    env.reset(seed=4)
    acts = actions(env, 16)
    for a in acts[:10]:
        env.step(a)
    state = np.empty(mujoco.mj_stateSize(env.model, WHOLE_STATE))
    mujoco.mj_getState(env.model, env.data, state, WHOLE_STATE)
    old_task = env.hidden_params.copy()
    changed = [env.step(a) for a in acts[10:]]
    assert changed[0][4]["task_change"]["step"] == 11
    for task in (env.hidden_params, old_task):
        fresh = HalfCheetahHiPEnv(n_example_points=0)
        fresh.reset(seed=0, options={"hidden_params": task})
        mujoco.mj_setState(fresh.model, fresh.data, state, WHOLE_STATE)
        replay = [fresh.step(a) for a in acts[10:]]
        same = all(np.array_equal(a[0], b[0]) and a[1] == b[1] for a, b in zip(changed, replay, strict=True))
        assert same is (task is env.hidden_params)


def test_cheetah_set_hidden_params_keeps_the_simulator_state():
    env = make("cheetah")
    env.reset(seed=0)
    for a in actions(env, 20):
        env.step(a)
    qpos, qvel = env.data.qpos.copy(), env.data.qvel.copy()
    for ratios in ({"friction": 1.5}, {"torso_length": 1.3, "bshin_gear": 0.5}):
        env.set_hidden_params(ratios)
        np.testing.assert_array_equal(env.data.qpos, qpos)
        np.testing.assert_array_equal(env.data.qvel, qvel)


@pytest.mark.parametrize("family", ENVS)
@pytest.mark.parametrize("option", [{"task_change_every": 1}, {"task_change_rate": 0.5}])
def test_check_env_passes_with_changes_on(family, option):
    env = make(family, **option)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    # Pendulum-v1's torque range [-2, 2] draws check_env's advice on Box actions; nothing else may warn.
    messages = [str(w.message) for w in caught if "symmetric and normalized space" not in str(w.message)]
    assert messages == []


@pytest.mark.parametrize("env_id", ["fe/PendulumHiP-v0", "fe/HalfCheetahHiP-v0"])
def test_the_option_survives_pickling_and_gym_make(env_id):
    env = gym.make(env_id, n_example_points=0, task_change_every=3)
    copy = pickle.loads(pickle.dumps(env.unwrapped))
    for e in (env, copy):
        e.reset(seed=0)
        infos = [e.step(e.action_space.sample() * 0)[4] for _ in range(4)]
        assert [("task_change" in i) for i in infos] == [False, False, False, True]


@pytest.mark.parametrize(("env_class", "action_dim"), [(PendulumHiPEnv, 1), (TagPOEnv, 5)])
def test_vector_envs_report_the_change_per_env(env_class, action_dim):  # tag: the runner switched
    envs = gym.vector.SyncVectorEnv(
        [lambda: env_class(n_example_points=0, task_change_every=2)] * 2,
        autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP,
    )
    envs.reset(seed=[0, 1])
    masks = [envs.step(np.zeros((2, action_dim), np.float32))[4].get("_task_change") for _ in range(3)]
    assert masks[:2] == [None, None]  # steps 1 and 2 under the reset's task, then a change before step 3
    np.testing.assert_array_equal(masks[2], [True, True])


@pytest.mark.parametrize("family", ENVS)
@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"task_change_every": 0}, r"task_change_every to be an int >= 1, received 0"),
        ({"task_change_every": -5}, r"task_change_every to be an int >= 1"),
        ({"task_change_every": 2.0}, r"task_change_every to be an int >= 1, received 2.0"),
        ({"task_change_every": True}, r"task_change_every to be an int >= 1, received True"),
        ({"task_change_every": 10**10}, r"task_change_every to be an int <= 1000000000"),
        ({"task_change_rate": -0.1}, r"task_change_rate to be a number in \[0, 1\].*received -0.1"),
        ({"task_change_rate": 1.5}, r"task_change_rate to be a number in \[0, 1\]"),
        ({"task_change_rate": float("nan")}, r"task_change_rate to be a number in \[0, 1\]"),
        ({"task_change_rate": True}, r"task_change_rate to be a number in \[0, 1\].*received True"),
        ({"task_change_rate": "0.1"}, r"task_change_rate to be a number in \[0, 1\].*received '0.1'"),
        (
            {"task_change_every": 5, "task_change_rate": 0.1},
            "task_change_every and task_change_rate are exclusive",
        ),
    ],
)
def test_bad_task_change_arguments_are_refused_by_name(family, kwargs, message):
    with pytest.raises(ValueError, match=message):
        make(family, **kwargs)


@pytest.mark.parametrize("value", [np.int64(7), np.int32(7), 7])
def test_a_schedule_accepts_numpy_integers(value):
    _, _, steps = episode(make("pendulum", task_change_every=value), 0, 8)
    assert [s for s, _ in changes(steps)] == [8]


@pytest.mark.parametrize("cls", [PendulumHiPEnv, HalfCheetahHiPEnv])
def test_the_options_are_in_the_arguments_table(cls):
    for name in ("task_change_every", "task_change_rate"):
        assert f"| `{name}` |" in cls.__doc__
    assert 'info["task_change"]' in cls.__doc__
