"""fe/HalfCheetahHiP: Gymnasium compliance, seeding, every hidden parameter, and the info contract."""

import os
import pickle
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import fe_envs  # noqa: F401  (registers the ids)
from fe_envs.envs import cheetah_params as params
from fe_envs.envs.half_cheetah_hip import HalfCheetahHiPEnv
from tests.conftest import make_stock_half_cheetah

ONES = {name: 1.0 for name in params.NAMES}


def rollout(env, seed, n_steps=60, action_seed=0):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    observations, rewards = [obs], []
    for _ in range(n_steps):
        obs, reward, *_ = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        observations.append(obs)
        rewards.append(reward)
    return np.array(observations), np.array(rewards), info


def test_check_env_passes_without_warnings():
    env = gym.make("fe/HalfCheetahHiP-v0", n_example_points=16)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert [str(w.message) for w in caught] == []


def test_parameter_table_matches_the_paper():
    table = {p.name: p for p in params.HIDDEN_PARAMETERS}
    assert len(table) == 14
    assert table["friction"].train == (0.5, 2.0) and table["friction"].default == 0.4
    assert all(table[f"{s}_length"].train == (0.5, 1.5) for s in ("torso", "bthigh", "ffoot"))
    gears = [table[f"{s}_gear"].default for s in ("bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot")]
    assert gears == [120, 90, 60, 120, 60, 30]
    assert HalfCheetahHiPEnv.__doc__.count("| `") >= 14 + 8  # parameter table + arguments table


def test_all_ratios_one_reproduce_half_cheetah_v5_exactly():
    stock = make_stock_half_cheetah()
    ours = gym.make("fe/HalfCheetahHiP-v0", ranges=ONES, n_example_points=0)
    for seed in (0, 7):
        obs_a, rew_a, _ = rollout(stock, seed, n_steps=200)
        obs_b, rew_b, _ = rollout(ours, seed, n_steps=200)
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(rew_a, rew_b)
    model_a, model_b = stock.unwrapped.model, ours.unwrapped.model
    for field in (
        "body_mass",
        "body_inertia",
        "body_pos",
        "geom_size",
        "geom_pos",
        "actuator_gear",
    ):
        np.testing.assert_array_equal(getattr(model_a, field), getattr(model_b, field), err_msg=field)


def test_same_seed_same_tasks_and_rollouts():
    env_a = gym.make("fe/HalfCheetahHiP-v0", n_example_points=8)
    env_b = gym.make("fe/HalfCheetahHiP-v0", n_example_points=8)
    obs_a, rew_a, info_a = rollout(env_a, seed=42)
    obs_b, rew_b, info_b = rollout(env_b, seed=42)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(rew_a, rew_b)
    np.testing.assert_array_equal(info_a["function_data"]["x"], info_b["function_data"]["x"])
    tasks_a = [env_a.reset()[1]["task"] for _ in range(4)]
    tasks_b = [env_b.reset()[1]["task"] for _ in range(4)]
    np.testing.assert_array_equal(tasks_a, tasks_b)
    assert len({tuple(t) for t in tasks_a}) == 4  # a new task at every reset
    other = env_a.reset(seed=43)[1]["task"]
    assert not np.array_equal(other, info_a["task"])


def test_task_sequence_does_not_depend_on_the_number_of_examples():
    tasks = {}
    for n in (0, 5, 50):
        env = HalfCheetahHiPEnv(n_example_points=n)
        tasks[n] = [env.reset(seed=3)[1]["task"]] + [env.reset()[1]["task"] for _ in range(3)]
    np.testing.assert_array_equal(tasks[0], tasks[5])
    np.testing.assert_array_equal(tasks[0], tasks[50])


def test_pickle_round_trip():
    env = gym.make("fe/HalfCheetahHiP-v0", n_example_points=4, ranges={"friction": (1.0, 1.2)})
    clone = pickle.loads(pickle.dumps(env))
    obs_a, rew_a, info_a = rollout(env, seed=5, n_steps=10)
    obs_b, rew_b, info_b = rollout(clone, seed=5, n_steps=10)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(info_a["task"], info_b["task"])
    assert 1.0 <= info_b["task"][0] <= 1.2


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_envs_match_single_envs(mode):
    envs = gym.make_vec("fe/HalfCheetahHiP-v0", num_envs=2, vectorization_mode=mode, n_example_points=4)
    try:
        obs, info = envs.reset(seed=[11, 12])
        assert obs.shape == (2, 17) and info["task"].shape == (2, 14)
        assert info["function_data"]["x"].shape == (2, 4, 23)
        for i, seed in enumerate((11, 12)):
            single_obs, single_info = HalfCheetahHiPEnv(n_example_points=4).reset(seed=seed)
            np.testing.assert_array_equal(obs[i], single_obs)
            np.testing.assert_array_equal(info["task"][i], single_info["task"])
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert info["function_sample"]["x"].shape == (2, 23)
    finally:
        envs.close()


@pytest.mark.parametrize("name", params.NAMES)
def test_each_hidden_parameter_changes_a_seeded_rollout(name):
    env = HalfCheetahHiPEnv(n_example_points=0)
    obs_default, _, _ = rollout_with(env, ONES)
    changed = dict(ONES, **{name: 1.6 if "gear" in name or name == "friction" else 1.3})
    obs_changed, _, info = rollout_with(env, changed)
    assert info["task"][params.INDEX[name]] == pytest.approx(changed[name])
    assert np.abs(obs_changed - obs_default).max() > 1e-3, f"{name} had no effect"


def rollout_with(env, hidden_params, n_steps=80):
    obs, info = env.reset(seed=0, options={"hidden_params": hidden_params})
    rng = np.random.default_rng(0)
    observations = [obs]
    for _ in range(n_steps):
        observations.append(env.step(rng.uniform(-1, 1, 6))[0])
    return np.array(observations), None, info


def test_total_mass_is_kept_and_geometry_scales():
    env = HalfCheetahHiPEnv(n_example_points=0)
    env.reset(seed=0, options={"hidden_params": dict(ONES, torso_length=1.5, bshin_length=0.5)})
    model = env.unwrapped.model
    assert model.body_mass.sum() == pytest.approx(14.0)
    torso = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "torso")
    bshin = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "bshin")
    bfoot_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "bfoot")
    fthigh_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "fthigh")
    assert model.geom_size[torso][1] == pytest.approx(0.75)  # capsule half-length 0.5 · 1.5
    assert model.geom_size[bshin][1] == pytest.approx(0.075)
    np.testing.assert_allclose(model.body_pos[bfoot_body], [-0.14, 0, -0.07])
    np.testing.assert_allclose(model.body_pos[fthigh_body], [0.75, 0, 0])


def test_function_data_is_this_episodes_dynamics():
    env = HalfCheetahHiPEnv(n_example_points=20)
    _, info = env.reset(seed=9)
    data = info["function_data"]
    assert data["x"].shape == (20, 23) and data["y"].shape == (20, 17)
    assert data["x"].dtype == np.float32 and data["y"].dtype == np.float32
    for x, y in zip(data["x"].astype(np.float64), data["y"], strict=True):
        # Replay the pair with the env's own step from a freshly reset state.
        mujoco.mj_resetData(env.model, env.data)
        env.set_state(np.concatenate([[0.0], x[:8]]), x[8:17])
        next_obs, *_ = env.step(x[17:])
        np.testing.assert_allclose(next_obs - x[:17], y, rtol=1e-4, atol=1e-4)
    # ...and not another episode's: the same states under other dynamics give other y.
    _, other = env.reset(seed=10)
    assert not np.allclose(other["function_data"]["y"], data["y"], atol=1e-2)


def test_function_sample_is_the_transition_just_made():
    env = gym.make("fe/HalfCheetahHiP-v0", n_example_points=0)
    obs, _ = env.reset(seed=0)
    action = np.array([2.0, -0.5, 0.1, 0.0, 0.3, -3.0], dtype=np.float32)  # beyond the range: clipped
    next_obs, _, _, _, info = env.step(action)
    sample = info["function_sample"]
    np.testing.assert_allclose(sample["x"], np.concatenate([obs, np.clip(action, -1, 1)]), rtol=1e-6)
    np.testing.assert_allclose(sample["y"], next_obs - obs, rtol=1e-5, atol=1e-6)
    assert info["task"].shape == (14,) and info["task"].dtype == np.float32
    assert env.unwrapped.hidden_param_names == params.NAMES


def test_ood_variant_samples_outside_the_training_ranges():
    env = gym.make("fe/HalfCheetahHiP-OOD-v0", n_example_points=0)
    tasks = np.array([env.reset(seed=0)[1]["task"]] + [env.reset()[1]["task"] for _ in range(30)])
    for i, param in enumerate(params.HIDDEN_PARAMETERS):
        low, high = param.train
        outside = (tasks[:, i] < low) | (tasks[:, i] > high) if low > 0 else tasks[:, i] > high
        assert outside.all(), param.name
        assert ((tasks[:, i] >= param.ood[0]) & (tasks[:, i] <= param.ood[1])).all()


def test_ranges_narrow_widen_or_fix_parameters():
    env = HalfCheetahHiPEnv(
        n_example_points=0,
        ranges={"friction": 1.25, "torso_length": (0.9, 1.1), "ffoot_gear": (2.0, 2.5)},
    )
    tasks = np.array([env.reset(seed=s)[1]["task"] for s in range(10)])
    assert np.all(tasks[:, 0] == np.float32(1.25))
    assert np.all((tasks[:, 1] >= 0.9) & (tasks[:, 1] <= 1.1))
    assert np.all((tasks[:, 13] >= 2.0) & (tasks[:, 13] <= 2.5))


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"hidden_params": {"mass": 1.0}}, r"unknown hidden parameter\(s\) \['mass'\]"),
        ({"hidden_params": np.ones(13)}, r"14 ratios .* shape \(13,\)"),
        ({"hidden_params": dict(ONES, friction=-0.1)}, r"'friction' must be finite and >= 0"),
        ({"hidden_params": dict(ONES, torso_length=0.0)}, r"'torso_length' must be finite and > 0"),
        ({"hidden_params": dict(ONES, bshin_gear=np.nan)}, r"'bshin_gear' must be finite"),
        ({"hidden_param": ONES}, r"unknown reset option\(s\) \['hidden_param'\]"),
    ],
)
def test_bad_reset_options_raise_and_leave_the_env_untouched(options, message):
    env = HalfCheetahHiPEnv(n_example_points=0)
    env.reset(seed=0)
    before = env.unwrapped.hidden_params.copy()
    with pytest.raises(ValueError, match=message):
        env.reset(options=options)
    np.testing.assert_array_equal(env.unwrapped.hidden_params, before)


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"ranges": {"gravity": (0, 1)}}, ValueError, "unknown hidden parameter"),
        ({"ranges": {"friction": (2.0, 1.0)}}, ValueError, "low 2.0 > high 1.0"),
        ({"ranges": {"fshin_length": (0.0, 1.0)}}, ValueError, "must be finite and > 0"),
        ({"ranges": "test"}, ValueError, "base must be 'train' or 'ood'"),
        ({"n_example_points": -1}, ValueError, "n_example_points to be an int >= 0"),
        ({"xml_file": "x.xml"}, TypeError, r"unknown keyword argument\(s\) \['xml_file'\]"),
    ],
)
def test_bad_constructor_arguments(kwargs, error, message):
    with pytest.raises(error, match=message):
        HalfCheetahHiPEnv(**kwargs)


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.zeros(5), r"Action dimension mismatch. Expected \(6,\), found \(5,\)"),
        (np.zeros((2, 6)), r"Action dimension mismatch. Expected \(6,\), found \(2, 6\)"),
        (np.full(6, np.nan), "action must be 6 finite numbers"),
        (np.array([0, 0, np.inf, 0, 0, 0]), "action must be 6 finite numbers"),
    ],
)
def test_bad_actions_raise(action, message):
    env = HalfCheetahHiPEnv(n_example_points=0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)


@pytest.mark.parametrize(
    "as_given",
    [
        lambda a: a.astype(np.float64),
        lambda a: a.tolist(),
        lambda a: tuple(a.tolist()),
        lambda a: a.astype(np.float64).reshape(6, 1)[:, 0],  # a strided view
        lambda a: a.astype(np.longdouble),
    ],
    ids=["float64", "list", "tuple", "strided", "longdouble"],
)
def test_an_action_steps_alike_whatever_its_container(as_given):
    # step reads float32 and float64 arrays as given and converts anything else: both paths must agree.
    actions = np.random.default_rng(3).uniform(-1.5, 1.5, (30, 6)).astype(np.float32)
    reference, other = HalfCheetahHiPEnv(n_example_points=0), HalfCheetahHiPEnv(n_example_points=0)
    reference.reset(seed=5)
    other.reset(seed=5)
    for action in actions:
        obs_a, reward_a, *_, info_a = reference.step(action)
        obs_b, reward_b, *_, info_b = other.step(as_given(action))
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(info_a["function_sample"]["x"], info_b["function_sample"]["x"])
        assert reward_a == pytest.approx(reward_b, rel=1e-6)  # the control cost is in the action's dtype


def test_nothing_is_written_into_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    env = gym.make("fe/HalfCheetahHiP-OOD-v0", n_example_points=32)
    for seed in range(3):
        rollout(env, seed, n_steps=20)
    gym.make("fe/HalfCheetahHiP-v0").reset(seed=0)
    assert os.listdir(tmp_path) == []


def diverging_episode(env, gear_ratio, seed=0):
    """Steps with random actions under gears ``gear_ratio`` x their defaults until the episode ends."""
    gears = {name: gear_ratio for name in params.NAMES if name.endswith("_gear")}
    env.reset(seed=seed, options={"hidden_params": gears})
    rng = np.random.default_rng(seed)
    for t in range(1000):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        if terminated or truncated:
            return t, obs, reward, terminated, truncated, info
        assert "unstable" not in info
    raise AssertionError(f"no divergence in 1000 steps at gears x{gear_ratio}")


@pytest.mark.parametrize("gear_ratio", [10, 100])
def test_divergence_truncates_with_a_flag_warns_and_writes_no_file(gear_ratio, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    env = gym.make("fe/HalfCheetahHiP-v0", n_example_points=16)
    with pytest.warns(RuntimeWarning) as caught:
        t, obs, reward, terminated, truncated, info = diverging_episode(env, gear_ratio)
    assert t < 999  # the divergence, not the time limit, ended it
    assert truncated is True and terminated is False and info["unstable"] is True and reward == 0.0
    assert np.isfinite(obs).all() and env.observation_space.contains(obs)
    messages = [str(w.message) for w in caught]
    assert any(m.startswith("MuJoCo: Nan, Inf or huge value in QACC") for m in messages), messages
    assert any("the simulation diverged" in m and "bthigh_gear" in m for m in messages), messages
    assert os.listdir(tmp_path) == []
    # The next episode, with ordinary dynamics, carries no flag.
    env.reset(seed=1)
    assert "unstable" not in env.step(np.zeros(6, np.float32))[-1]


def test_divergence_is_detected_under_a_user_warning_handler(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    received = []
    mujoco.set_mju_user_warning(received.append)
    try:
        with pytest.warns(RuntimeWarning, match="the simulation diverged"):
            *_, truncated, info = diverging_episode(HalfCheetahHiPEnv(n_example_points=0), 100)
    finally:
        mujoco.set_mju_user_warning(None)
    assert truncated and info["unstable"] and any("QACC" in m for m in received)
    assert os.listdir(tmp_path) == []


def test_public_task_controls_match_a_reset_with_the_same_ratios():
    env = HalfCheetahHiPEnv(n_example_points=0, n_threads=1)
    assert env.n_threads == 1
    ratios = env.sample_hidden_params(np.random.default_rng(0))
    assert np.all((env.ranges.low <= ratios) & (ratios <= env.ranges.high))
    env.reset(seed=0)
    env.set_hidden_params(ratios)
    np.testing.assert_array_equal(env.task, ratios.astype(np.float32))
    x = env.example_transitions(8, np.random.default_rng(1))["x"]
    reference = HalfCheetahHiPEnv(n_example_points=0, n_threads=1)
    reference.reset(seed=5, options={"hidden_params": ratios})
    np.testing.assert_array_equal(env.simulate_transitions(x), reference.simulate_transitions(x))
    with pytest.raises(ValueError, match="unknown hidden parameter"):
        env.set_hidden_params({"wing_length": 1.0})
