"""The tag runner switched within an episode (task_change_every, task_change_rate) on fe/TagPO."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import fe_envs  # noqa: F401  (registers the ids)
from fe_envs.envs.tag import TagPOEnv

INFO_KEYS = {"task", "adversary_id", "function_sample"}


def actions(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0, 1, (n, 5)).astype(np.float32)


def episode(env: TagPOEnv, seed: int | None, n_steps: int, options: dict | None = None):
    """(first obs, reset info, [(obs, reward, info) per step]) under fixed actions."""
    obs, info = env.reset(seed=seed, options=options)
    steps = [env.step(a) for a in actions(n_steps)]
    return obs, info, [(o, r, i) for o, r, _, _, i in steps]


def changes(steps) -> list[tuple[int, np.ndarray]]:
    return [(i["task_change"]["step"], i["task_change"]["task"]) for _, _, i in steps if "task_change" in i]


def runners(info, steps) -> list[int]:
    """runners[t]: the runner of step t (t = 0: the reset's)."""
    return [info["adversary_id"]] + [i["adversary_id"] for _, _, i in steps]


@pytest.mark.parametrize("league_version", ["v0", "v1"])
def test_off_by_default_and_the_option_leaves_first_runners_examples_and_early_steps_as_they_were(
    league_version,
):
    plain = TagPOEnv(n_example_points=16, league_version=league_version)
    changing = TagPOEnv(n_example_points=16, league_version=league_version, task_change_every=5)
    for seed in (0, 3, 8):
        obs_a, info_a, steps_a = episode(plain, seed, 20)
        obs_b, info_b, steps_b = episode(changing, seed, 20)
        assert changes(steps_a) == []
        assert all("task_change" not in i for _, _, i in steps_a)
        np.testing.assert_array_equal(obs_a, obs_b)
        assert info_a["adversary_id"] == info_b["adversary_id"]
        for key in ("x", "y"):
            np.testing.assert_array_equal(info_a["function_data"][key], info_b["function_data"][key])
        # Identical up to the first switch (steps 1..5); the runner differs from step 6.
        for (o_a, r_a, i_a), (o_b, r_b, i_b) in zip(steps_a[:5], steps_b[:5], strict=True):
            np.testing.assert_array_equal(o_a, o_b)
            assert r_a == r_b and i_a.keys() == i_b.keys() == INFO_KEYS
            np.testing.assert_array_equal(i_a["function_sample"]["y"], i_b["function_sample"]["y"])
        assert steps_b[5][2]["adversary_id"] != steps_a[5][2]["adversary_id"]
    # The runners of later episodes are the same with and without switches.
    assert plain.reset()[1]["adversary_id"] == changing.reset()[1]["adversary_id"]


def test_a_schedule_switches_before_steps_n_plus_1_2n_plus_1_and_info_reports_it():
    env = TagPOEnv(n_example_points=0, task_change_every=4)
    _, info, steps = episode(env, 1, 13)
    assert [step for step, _ in changes(steps)] == [5, 9, 13]
    ids = runners(info, steps)
    for t in range(1, 14):
        step_info = steps[t - 1][2]
        if t in (5, 9, 13):
            assert step_info.keys() == INFO_KEYS | {"task_change"}
            change = step_info["task_change"]
            assert change.keys() == {"step", "task"} and change["step"] == t
            assert change["task"].dtype == np.float32 and change["task"].shape == (env.league.size,)
            np.testing.assert_array_equal(change["task"], step_info["task"])
            assert np.flatnonzero(change["task"]).tolist() == [ids[t]]
            assert ids[t] != ids[t - 1] and ids[t] in env.adversary_ids
        else:
            assert step_info.keys() == INFO_KEYS
            assert ids[t] == ids[t - 1]


@pytest.mark.parametrize("adversary_set", ["train", "test"])
def test_new_runners_come_from_the_same_split(adversary_set):
    env = TagPOEnv(n_example_points=0, adversary_set=adversary_set, task_change_every=1)
    seen = set()
    for seed in range(4):
        _, info, steps = episode(env, seed, 50)
        ids = runners(info, steps)
        assert set(ids) <= set(env.adversary_ids)
        # Step 1 faces the reset's runner; before each later step it switches to another one.
        assert ids[0] == ids[1]
        assert all(a != b for a, b in zip(ids[1:-1], ids[2:], strict=True))
        seen |= set(ids)
    assert seen == set(env.adversary_ids)  # 200 draws reach every runner of the split


def test_after_a_switch_the_runner_acts_as_the_new_league_member_from_where_it_is():
    env = TagPOEnv(n_example_points=0, task_change_every=7)
    _, info, steps = episode(env, 2, 20)
    for _, _, step_info in steps:
        sample = step_info["function_sample"]
        expected = env.league.actions(step_info["adversary_id"], sample["x"][None])[0]
        np.testing.assert_array_equal(sample["y"], expected)
    # The switch shows in the data: at step 8 the new runner acts otherwise than the old one would.
    old = env.league.actions(info["adversary_id"], steps[7][2]["function_sample"]["x"][None])[0]
    assert np.abs(steps[7][2]["function_sample"]["y"] - old).max() > 1e-3
    # The positions carry over: the runner's position at step 8 is where step 7 left it (no reset).
    plain = TagPOEnv(n_example_points=0)
    _, _, plain_steps = episode(plain, 2, 8)
    np.testing.assert_array_equal(
        steps[7][2]["function_sample"]["x"], plain_steps[7][2]["function_sample"]["x"]
    )
    np.testing.assert_array_equal(steps[7][0], plain_steps[7][0])  # the tagger's position too


def test_a_random_rate_is_reproducible_from_the_seed_and_has_that_rate():
    env_a = TagPOEnv(n_example_points=0, task_change_rate=0.1)
    env_b = TagPOEnv(n_example_points=0, task_change_rate=0.1)
    n_steps = 600
    first = changes(episode(env_a, 11, n_steps)[2])
    second = changes(episode(env_b, 11, n_steps)[2])
    assert [s for s, _ in first] == [s for s, _ in second]
    np.testing.assert_array_equal([t for _, t in first], [t for _, t in second])
    assert [s for s, _ in changes(episode(env_a, 11, n_steps)[2])] == [s for s, _ in first]
    assert [s for s, _ in changes(episode(env_a, 12, n_steps)[2])] != [s for s, _ in first]
    expected = 0.1 * (n_steps - 1)
    assert abs(len(first) - expected) < 4 * 0.3 * np.sqrt(n_steps)
    assert min(s for s, _ in first) >= 2


def test_rate_one_switches_before_every_step_after_the_first():
    _, _, steps = episode(TagPOEnv(n_example_points=0, task_change_rate=1.0), 0, 6)
    assert [s for s, _ in changes(steps)] == [2, 3, 4, 5, 6]


def test_an_exact_first_runner_still_switches_within_its_set():
    env = TagPOEnv(n_example_points=0, adversary_set="test", task_change_every=3)
    _, info, steps = episode(env, 0, 4, options={"adversary": env.adversary_ids[0]})
    ids = runners(info, steps)
    assert ids[:4] == [env.adversary_ids[0]] * 4
    assert ids[4] != ids[3] and ids[4] in env.adversary_ids


@pytest.mark.parametrize("option", [{"task_change_every": 1}, {"task_change_rate": 0.5}])
def test_check_env_passes_with_switches_on(option):
    # Through gym.make, so that the check has a spec to test the render modes with (v1: no warning to make).
    env = gym.make("fe/TagPO-v1", n_example_points=8, **option).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("env_id", ["fe/TagPO-v0", "fe/TagPO-v1"])
def test_the_option_survives_pickling_and_gym_make(env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # v0 warns that v1 exists
        env = gym.make(env_id, n_example_points=0, task_change_every=3)
    copy = pickle.loads(pickle.dumps(env.unwrapped))
    for e in (env, copy):
        e.reset(seed=0)
        infos = [e.step(np.zeros(5, np.float32))[4] for _ in range(4)]
        assert [("task_change" in i) for i in infos] == [False, False, False, True]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"task_change_every": 0}, r"task_change_every to be an int >= 1, received 0"),
        ({"task_change_every": 2.0}, r"task_change_every to be an int >= 1, received 2.0"),
        ({"task_change_every": True}, r"task_change_every to be an int >= 1, received True"),
        ({"task_change_rate": 1.5}, r"task_change_rate to be a number in \[0, 1\].*received 1.5"),
        ({"task_change_rate": float("nan")}, r"task_change_rate to be a number in \[0, 1\]"),
        (
            {"task_change_every": 5, "task_change_rate": 0.1},
            "task_change_every and task_change_rate are exclusive",
        ),
    ],
)
def test_bad_task_change_arguments_are_refused_by_name(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TagPOEnv(n_example_points=0, **kwargs)


def test_the_options_are_in_the_arguments_table():
    for name in ("task_change_every", "task_change_rate"):
        assert f"| `{name}` |" in TagPOEnv.__doc__
    assert 'info["task_change"]' in TagPOEnv.__doc__
