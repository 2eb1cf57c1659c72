"""fe_envs.evaluation: the same tasks for every policy, any policy, statistics that agree with rliable."""

import warnings

import gymnasium as gym
import numpy as np
import pytest

import fe_envs  # noqa: F401
from fe_envs.evaluation import (
    SEED_BLOCKS,
    Split,
    evaluate,
    iqm,
    paired_difference,
    probability_of_improvement,
    splits,
)
from fe_envs.wrappers import TaskContextWrapper

PENDULUM = "fe/PendulumHiP-v0"


def zero_torque(obs):
    return np.zeros((len(obs), 1), np.float32)


def bang_bang(obs):
    # Torque along the angular velocity: a policy whose returns differ from zero torque's.
    return np.sign(obs[:, 2:3]).astype(np.float32) * 2.0


def test_every_policy_meets_the_same_tasks_and_they_are_the_seeded_resets():
    a = evaluate(zero_torque, PENDULUM, "test", n_tasks=4, env_kwargs={"n_example_points": 0})
    b = evaluate(bang_bang, PENDULUM, "test", n_tasks=4, env_kwargs={"n_example_points": 0}, n_parallel=3)
    np.testing.assert_array_equal(a.tasks, b.tasks)
    assert not np.allclose(a.returns, b.returns)  # the policies differ, so the check above means something
    env = gym.make(PENDULUM, n_example_points=0)
    for i, seed in enumerate(a.split.seeds):
        np.testing.assert_array_equal(env.reset(seed=seed)[1]["task"], a.tasks[i])
    assert a.lengths.tolist() == [200.0] * 4


def test_results_do_not_depend_on_how_many_envs_step_together():
    one = evaluate(bang_bang, PENDULUM, "train", n_tasks=5, n_parallel=1)
    many = evaluate(bang_bang, PENDULUM, "train", n_tasks=5, n_parallel=5)
    np.testing.assert_array_equal(one.returns, many.returns)


def test_splits_are_disjoint_and_follow_the_catalog():
    pendulum = splits(PENDULUM, n_tasks=10)
    assert sorted(pendulum) == ["ood", "test", "train"]
    assert pendulum["ood"].env_id == "fe/PendulumHiP-OOD-v0"
    seeds = [set(split.seeds) for split in pendulum.values()]
    assert all(not (x & y) for i, x in enumerate(seeds) for y in seeds[i + 1 :])
    assert pendulum["test"].seeds[0] == SEED_BLOCKS["test"]
    tag = splits("fe/TagPO-v1")
    assert tag["train"].env_kwargs == {"adversary_set": "train"}
    assert tag["test"].env_kwargs == {"adversary_set": "test"}
    assert "ood" not in tag
    # An OOD id gives its family's splits, not a second OOD.
    assert splits("fe/HalfCheetahHiP-OOD-v0")["train"].env_id == "fe/HalfCheetahHiP-v0"


def test_bad_split_id_or_sizes_name_the_choices():
    with pytest.raises(ValueError, match=r"one of \['ood', 'test', 'train'\].*'validation'"):
        evaluate(zero_torque, PENDULUM, "validation")
    with pytest.raises(ValueError, match="expected an fe_envs id"):
        splits("CartPole-v1")
    with pytest.raises(ValueError, match="n_tasks must be a positive integer"):
        splits(PENDULUM, n_tasks=0)
    with pytest.raises(ValueError, match="episodes_per_task"):
        evaluate(zero_torque, PENDULUM, "test", n_tasks=1, episodes_per_task=0)
    with pytest.raises(TypeError, match="predict"):
        evaluate(object(), PENDULUM, "test", n_tasks=1)
    custom = Split("mine", PENDULUM, {}, (5, 6))
    with pytest.raises(ValueError, match=r"n_tasks must be in \[1, 2\]"):
        evaluate(zero_torque, PENDULUM, custom, n_tasks=3)


def test_more_episodes_of_a_task_keep_the_task_and_change_the_start():
    once = evaluate(zero_torque, PENDULUM, "test", n_tasks=3, env_kwargs={"n_example_points": 0})
    thrice = evaluate(
        zero_torque, PENDULUM, "test", n_tasks=3, episodes_per_task=3, env_kwargs={"n_example_points": 0}
    )
    np.testing.assert_array_equal(once.tasks, thrice.tasks)
    assert not np.allclose(once.returns, thrice.returns)  # other start states were averaged in


def test_an_sb3_model_and_a_callable_of_it_give_the_same_result():
    sb3 = pytest.importorskip("stable_baselines3")
    env = TaskContextWrapper(gym.make(PENDULUM, n_example_points=0))
    model = sb3.PPO("MlpPolicy", env, n_steps=64, batch_size=64, seed=0, device="cpu")

    def wrap(e):
        return TaskContextWrapper(e)

    kwargs = {"wrap": wrap, "n_tasks": 3, "env_kwargs": {"n_example_points": 0}}
    as_model = evaluate(model, PENDULUM, "test", **kwargs)
    as_callable = evaluate(lambda obs: model.predict(obs, deterministic=True)[0], PENDULUM, "test", **kwargs)
    np.testing.assert_array_equal(as_model.returns, as_callable.returns)
    stochastic = evaluate(model, PENDULUM, "test", deterministic=False, **kwargs)
    assert not np.array_equal(stochastic.returns, as_model.returns)


def test_success_is_reported_where_the_env_reports_it():
    result = evaluate(
        lambda obs: np.zeros(len(obs), np.int64),
        "fe/MsPacmanGoal-v1",
        "test",
        n_tasks=2,
        env_kwargs={"obs_type": "ram", "n_example_points": 0},
    )
    assert result.success is not None and result.success.shape == (2,)
    assert evaluate(zero_torque, PENDULUM, "test", n_tasks=1).success is None


# --- statistics -----------------------------------------------------------------------------------------


def rliable_interval(func, data, reps, task_bootstrap=False):
    from rliable import library as rly

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        point, interval = rly.get_interval_estimates(
            {"k": data},
            lambda *a: np.array([func(*a)]),
            task_bootstrap=task_bootstrap,
            reps=reps,
            random_state=np.random.RandomState(0),
        )
    return point["k"][0], interval["k"][:, 0]


def test_iqm_and_its_interval_agree_with_rliable():
    from rliable import metrics

    scores = np.random.default_rng(1).normal(size=(3, 40))
    ours = iqm(scores, reps=3000)
    point, (low, high) = rliable_interval(metrics.aggregate_iqm, scores, 600, task_bootstrap=True)
    assert ours["iqm"] == pytest.approx(point)
    assert ours["low"] == pytest.approx(low, abs=0.05) and ours["high"] == pytest.approx(high, abs=0.05)
    assert ours["min"] <= ours["median"] <= ours["max"]


def test_probability_of_improvement_and_its_interval_agree_with_rliable():
    from rliable import metrics

    rng = np.random.default_rng(2)
    x, y = rng.normal(0.3, size=(3, 30)), rng.normal(size=(4, 30))
    ours = probability_of_improvement(x, y, reps=2000)
    point, (low, high) = rliable_interval(metrics.probability_of_improvement, (x, y), 150)
    assert ours["probability"] == pytest.approx(point)
    assert ours["low"] == pytest.approx(low, abs=0.03) and ours["high"] == pytest.approx(high, abs=0.03)


def test_the_paired_difference_pairs_tasks():
    # One run each, x = y + 5 on every task: a paired bootstrap sees exactly +5 in every replicate, while
    # resampling the two variants' tasks independently would spread it over the tasks' wide range.
    y = np.random.default_rng(3).normal(scale=100.0, size=(1, 50))
    result = paired_difference(y + 5.0, y)
    assert result["difference"] == pytest.approx(5.0)
    assert result["low"] == pytest.approx(5.0) and result["high"] == pytest.approx(5.0)
    assert result["fraction_better"] == 1.0


def test_statistics_refuse_bad_shapes_and_values():
    with pytest.raises(ValueError, match=r"\(runs, tasks\) array; received shape \(5,\)"):
        iqm(np.zeros(5))
    with pytest.raises(ValueError, match="non-finite"):
        iqm(np.array([[1.0, np.nan]]))
    with pytest.raises(ValueError, match="same tasks; received 3 and 4"):
        paired_difference(np.zeros((2, 3)), np.zeros((2, 4)))


# --- the oracle scaled like the coefficients, the pendulum's OOD id ----------------------------------------


def test_task_scale_standardises_the_oracle_context_and_leaves_info_raw():
    mean, std = np.array([1.25, 1.0, 10.0, 0.15]), np.array([0.4, 0.3, 3.0, 0.1])
    env = TaskContextWrapper(gym.make(PENDULUM, n_example_points=0), task_scale=(mean, std))
    obs, info = env.reset(seed=0)
    np.testing.assert_allclose(obs[3:], (info["task"] - mean) / std, rtol=1e-6)
    assert env.observation_space.contains(obs)
    with pytest.raises(ValueError, match="std > 0"):
        TaskContextWrapper(gym.make(PENDULUM), task_scale=(0.0, 0.0))
    with pytest.raises(ValueError, match=r"\(mean, std\)"):
        TaskContextWrapper(gym.make(PENDULUM), task_scale=1.0)


def test_the_pendulum_ood_id_draws_every_parameter_outside_its_training_range():
    from fe_envs.envs.pendulum_hip import HIDDEN_PARAMETERS

    env = gym.make("fe/PendulumHiP-OOD-v0", n_example_points=0)
    tasks = np.stack([env.reset(seed=s)[1]["task"] for s in range(500)])
    for i, p in enumerate(HIDDEN_PARAMETERS):
        inside = (tasks[:, i] > p.low) & (tasks[:, i] < p.high)
        assert not inside.any(), p.name
        assert (tasks[:, i] >= np.float32(p.ood[0])).all() and (tasks[:, i] <= np.float32(p.ood[1])).all()
        if p.ood[0] < p.low:  # both bands are drawn from
            assert (tasks[:, i] < p.low).any() and (tasks[:, i] > p.high).any(), p.name
    assert env.unwrapped.task_space.contains(tasks[0])
    with pytest.raises(ValueError, match="ranges in"):
        gym.make(PENDULUM, ranges="wide")
