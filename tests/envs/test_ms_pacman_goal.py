"""Tests of fe/MsPacmanGoal-v1 (and v0), its emulator core, its shipped goal set and capture search."""

from __future__ import annotations

import pickle
import warnings
from pathlib import Path

import ale_py
import cv2
import gymnasium as gym
import numpy as np
import pytest
from ale_py import roms
from gymnasium.utils.env_checker import check_env

import fe_envs
from fe_envs.envs.ms_pacman_goal import MsPacmanGoalEnv
from fe_envs.envs.pacman_emulator import (
    ACTIONS,
    DEATH_TIMER_RANGE,
    INTRO_FRAMES,
    RAM_TIMER,
    RAM_X,
    RAM_Y,
    SPRITE_OFFSET,
    SPRITE_RGB,
    PacmanEmulator,
)
from fe_envs.envs.pacman_goals import load_goal_set

gym.register_envs(fe_envs)

ENV_ID = "fe/MsPacmanGoal-v1"
GAMMA = 0.9  # the paper's discount, the one the capture search compares returns at
NOOP, UP, RIGHT, LEFT, DOWN = range(5)
START = (88, 98)


def rollout(env: gym.Env, seed: int, actions: np.ndarray) -> list:
    """Observations, rewards, flags and infos of a seeded rollout, resetting when episodes end."""
    obs, info = env.reset(seed=seed)
    record = [obs, info["goal"]]
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(int(action))
        record += [obs, reward, terminated, truncated, info["goal"], info["distance"]]
        if terminated or truncated:
            obs, info = env.reset()
            record += [obs, info["goal"]]
    return record


def assert_same(a: list, b: list) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def sprite_centre(rgb: np.ndarray) -> np.ndarray | None:
    """Bounding-box centre (x, y) of Ms. Pac-Man's colour in the maze area, or None if absent."""
    rows, cols = np.nonzero(np.all(rgb[:170] == SPRITE_RGB, axis=-1))
    if len(rows) == 0:
        return None
    return np.array([(cols.min() + cols.max()) / 2, (rows.min() + rows.max()) / 2])


@pytest.mark.parametrize("obs_type", ["pixels", "ram"])
def test_check_env_passes_without_warnings(obs_type: str) -> None:
    # Made outside the filter: since v2 exists, gym.make warns that v1 is out of date (Gymnasium's rule).
    env = gym.make(ENV_ID, obs_type=obs_type, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


def test_spaces_and_info_types() -> None:
    env = gym.make(ENV_ID)
    assert env.spec.max_episode_steps == 50
    obs, info = env.reset(seed=1)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8
    np.testing.assert_array_equal(obs[0], obs[3])  # the first frame fills the stack
    assert info["function_data"]["x"].shape == (10_000, 2)
    assert info["function_data"]["y"].shape == (10_000, 1)
    _, reward, terminated, truncated, info = env.step(np.int64(RIGHT))
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert type(info["is_success"]) is bool and type(info["distance"]) is float
    for key, shape in [("task", (2,)), ("goal", (2,)), ("position", (2,))]:
        assert info[key].shape == shape and info[key].dtype == np.float32
    assert info["function_sample"]["x"].shape == (2,)
    assert info["function_sample"]["y"].shape == (1,)
    np.testing.assert_allclose(info["task"], info["goal"] / 170, rtol=1e-6)
    assert "function_data" not in info
    ram_obs, _ = gym.make(ENV_ID, obs_type="ram").reset(seed=1)
    assert ram_obs.shape == (128,) and tuple(ram_obs[[RAM_X, RAM_Y]]) == START


def test_pixel_observation_is_the_paper_preprocessing() -> None:
    env = MsPacmanGoalEnv()
    env.reset(seed=0)
    obs, *_ = env.step(LEFT)
    # Rebuild the newest frame on a second emulator: max of the last two frames, crop, resize.
    emulator = PacmanEmulator()
    emulator.reset()
    screens = []
    for _ in range(4):
        emulator.ale.act(ACTIONS[LEFT])
        screens.append(emulator.ale.getScreenGrayscale())
    pooled = np.maximum(screens[2], screens[3])[:170]
    expected = cv2.resize(pooled, (84, 84), interpolation=cv2.INTER_AREA)
    np.testing.assert_array_equal(obs[-1], expected)
    assert not np.array_equal(obs[-1], obs[0])


def test_reset_does_not_depend_on_the_previous_episode() -> None:
    # Restoring an ALE state does not restore the frame buffer; the start screen must be stored.
    fresh = MsPacmanGoalEnv(render_mode="rgb_array")
    obs, _ = fresh.reset(seed=0)
    screen = fresh.render()
    used = MsPacmanGoalEnv(render_mode="rgb_array")
    used.reset(seed=1)
    for _ in range(30):
        used.step(UP)
    np.testing.assert_array_equal(obs, used.reset(seed=0)[0])
    np.testing.assert_array_equal(screen, used.render())
    np.testing.assert_allclose(sprite_centre(screen), np.add(START, SPRITE_OFFSET), atol=1.0)


def test_intro_is_skipped_exactly() -> None:
    ale = ale_py.ALEInterface()
    ale.setLoggerMode(ale_py.LoggerMode.Error)
    ale.setFloat("repeat_action_probability", 0.0)
    ale.loadROM(roms.get_rom_path("ms_pacman"))
    ale.reset_game()
    for _ in range(INTRO_FRAMES - 1):
        ale.act(ACTIONS[RIGHT])
    ale.act(ACTIONS[RIGHT])  # frame INTRO_FRAMES: still frozen, whatever is pressed
    assert (ale.getRAM()[RAM_X], ale.getRAM()[RAM_Y]) == START
    ale.act(ACTIONS[RIGHT])
    assert ale.getRAM()[RAM_X] > START[0]

    env = MsPacmanGoalEnv(obs_type="ram", n_example_points=0)
    for action, dx in [(RIGHT, 1), (LEFT, -1), (NOOP, -1)]:
        env.reset(seed=0)
        *_, info = env.step(action)  # the first step already moves her
        assert np.sign(info["position"][0] - START[0]) == dx


def test_ram_position_matches_the_sprite() -> None:
    emulator = PacmanEmulator()
    emulator.reset()
    rng = np.random.default_rng(0)
    found, prev = [], emulator.position()
    for frame in range(600):
        if frame % 16 == 0:
            action = int(rng.integers(1, 5))
        emulator.ale.act(ACTIONS[action])
        if emulator.caught():
            break
        centre = sprite_centre(emulator.ale.getScreenRGB())
        if centre is not None and 20 <= prev[0] <= 156:  # sprite fully on screen (not in a tunnel)
            found.append((*prev, *centre))
        prev = emulator.position()
    data = np.array(found, dtype=float)
    assert len(data) > 300
    # The sprite is drawn at the previous frame's RAM position plus a fixed offset, within 1 px.
    offset = data[:, 2:] - data[:, :2]
    assert np.abs(offset - SPRITE_OFFSET).max() <= 1.0
    for axis in range(2):
        slope = np.polyfit(data[:, axis], data[:, 2 + axis], 1)[0]
        assert slope == pytest.approx(1.0, abs=0.02)

    # At step granularity (the position reported in info), the sprite is within 3.5 px.
    env = MsPacmanGoalEnv(obs_type="ram", render_mode="rgb_array", n_example_points=0)
    env.reset(seed=0)
    for action in np.random.default_rng(1).integers(1, 5, size=40).repeat(3):
        *_, terminated, _, info = env.step(int(action))
        if terminated:
            break
        centre = sprite_centre(env.render())
        assert centre is not None
        if 20 <= info["position"][0] <= 156:
            assert np.abs(centre - info["position"] - SPRITE_OFFSET).max() <= 3.5


def test_seeded_goal_sequence_is_deterministic_and_independent_of_function_data() -> None:
    def goals(env: gym.Env, seed: int) -> np.ndarray:
        seq = [env.reset(seed=seed)[1]["goal"]]
        return np.array(seq + [env.reset()[1]["goal"] for _ in range(19)])

    env = MsPacmanGoalEnv(obs_type="ram", n_example_points=0)
    first = goals(env, 7)
    np.testing.assert_array_equal(first, goals(env, 7))
    for kwargs in [{"function_data": "random", "n_example_points": 5}, {"n_example_points": 400}]:
        np.testing.assert_array_equal(first, goals(MsPacmanGoalEnv(obs_type="ram", **kwargs), 7))
    assert not np.array_equal(first, goals(env, 8))
    assert len({tuple(g) for g in first}) > 10


@pytest.mark.parametrize("kwargs", [{}, {"obs_type": "ram", "repeat_action_probability": 0.25}])
def test_seeded_rollouts_are_deterministic(kwargs: dict) -> None:
    actions = np.random.default_rng(0).integers(0, 5, size=120)
    first = rollout(gym.make(ENV_ID, **kwargs), 3, actions)
    assert_same(first, rollout(gym.make(ENV_ID, **kwargs), 3, actions))


def test_changing_the_hidden_parameters_changes_a_seeded_rollout() -> None:
    actions = np.random.default_rng(0).integers(0, 5, size=40)
    plain, sticky = (
        rollout(MsPacmanGoalEnv(obs_type="ram", repeat_action_probability=p), 3, actions) for p in (0.0, 0.5)
    )
    assert any(not np.array_equal(a, b) for a, b in zip(plain, sticky, strict=False))

    env = MsPacmanGoalEnv(obs_type="ram", n_example_points=0)
    rewards = []
    for goal in [(18, 26), (150, 158)]:
        env.reset(seed=0, options={"goal": goal})
        rewards.append([env.step(int(a))[1] for a in actions[:10]])
    assert not np.allclose(*rewards)


def test_pickled_env_reproduces_the_rollout() -> None:
    env = gym.make(ENV_ID, obs_type="ram")
    clone = pickle.loads(pickle.dumps(env))
    actions = np.random.default_rng(2).integers(0, 5, size=30)
    assert_same(rollout(env, 5, actions), rollout(clone, 5, actions))


@pytest.mark.parametrize("vector_cls", [gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv])
def test_vector_envs(vector_cls: type) -> None:
    envs = vector_cls(
        [lambda: gym.make(ENV_ID, obs_type="ram", n_example_points=100)] * 2,
        autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP,
    )
    try:
        obs, info = envs.reset(seed=[0, 1])
        assert obs.shape == (2, 128)
        assert info["function_data"]["x"].shape == (2, 100, 2)
        assert info["function_data"]["y"].shape == (2, 100, 1)
        assert info["task"].shape == (2, 2)
        episodes_done = 0
        for _ in range(60):
            obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
            episodes_done += int(np.sum(terminated | truncated))
            assert reward.shape == (2,) and info["function_sample"]["y"].shape == (2, 1)
        assert episodes_done >= 2  # the 50-step time limit ended at least one episode per env
    finally:
        envs.close()


def test_reward_success_and_distance_follow_the_documentation() -> None:
    env = MsPacmanGoalEnv(obs_type="ram", n_example_points=0)
    # One LEFT step from the start moves her from x = 88 to x = 85.
    for goal_x, success in [(78, False), (79, True), (81, True)]:
        _, info = env.reset(seed=0, options={"goal": (goal_x, 98)})
        assert info["distance"] == START[0] - goal_x and not info["is_success"]
        _, reward, terminated, _, info = env.step(LEFT)
        assert info["position"].tolist() == [85, 98]
        assert info["distance"] == 85 - goal_x
        assert info["is_success"] is success and terminated is success
        dense = -abs(85 - goal_x) / 170
        assert info["function_sample"]["y"][0] == pytest.approx(dense, abs=1e-6)
        assert reward == pytest.approx(dense + success, abs=1e-6)

    # Chebyshev, not L1: 5 px off in y and 3 px off in x is a success at distance 5.
    env.reset(seed=0, options={"goal": (82.0, 103.0)})
    _, reward, terminated, _, info = env.step(LEFT)
    assert info["distance"] == 5.0 and info["is_success"] and terminated
    assert reward == pytest.approx(1 - 8 / 170, abs=1e-6)


def test_being_caught_ends_the_episode_before_the_life_is_taken() -> None:
    env = MsPacmanGoalEnv(obs_type="ram", n_example_points=0)
    env.reset(seed=0, options={"goal": (150, 158)})
    for _ in range(200):
        _, reward, terminated, _, info = env.step(UP)  # held UP is caught at step 65
        if terminated:
            break
    assert terminated and not info["is_success"]
    dense = info["function_sample"]["y"][0]
    assert reward == pytest.approx(dense - 1.0 + 20 * dense, abs=1e-5)  # v1: capture_steps = 20
    ale = env._emulator.ale
    assert DEATH_TIMER_RANGE[0] <= ale.getRAM()[RAM_TIMER] <= DEATH_TIMER_RANGE[1]
    assert ale.lives() == 3
    frames = 0
    while ale.lives() == 3 and frames < 200:
        ale.act(ACTIONS[NOOP])
        frames += 1
    assert 60 <= frames <= 90


def test_function_data_is_the_reward_on_the_documented_points() -> None:
    goals = load_goal_set()
    low, high = goals.goals.min(axis=0) / 170, goals.goals.max(axis=0) / 170
    _, info = MsPacmanGoalEnv(obs_type="ram").reset(seed=0)
    x, y = info["function_data"]["x"], info["function_data"]["y"]
    assert x.dtype == np.float32 and y.dtype == np.float32
    np.testing.assert_allclose(x[0], low, rtol=1e-6)
    np.testing.assert_allclose(x[-1], high, rtol=1e-6)
    np.testing.assert_allclose(x[1, 1], x[0, 1])  # x varies fastest
    assert len(np.unique(x[:, 0])) == 100 and len(np.unique(x[:, 1])) == 100
    np.testing.assert_allclose(y[:, 0], -np.abs(x - info["task"]).sum(axis=1), atol=1e-6)

    env = MsPacmanGoalEnv(obs_type="ram", function_data="random", n_example_points=50)
    first = env.reset(seed=4)[1]["function_data"]["x"]
    assert first.shape == (50, 2) and np.all((first >= low - 1e-6) & (first <= high + 1e-6))
    np.testing.assert_array_equal(first, env.reset(seed=4)[1]["function_data"]["x"])
    assert not np.array_equal(first, env.reset(seed=5)[1]["function_data"]["x"])
    assert not np.array_equal(first, env.reset()[1]["function_data"]["x"])


def test_info_arrays_are_fresh_copies() -> None:
    env = MsPacmanGoalEnv()
    obs, info = env.reset(seed=0)
    obs2, _, _, _, info2 = env.step(NOOP)
    assert not np.shares_memory(obs, obs2)
    for key in ["task", "goal", "position"]:
        assert not np.shares_memory(info[key], info2[key])
    data = env.reset(seed=0)[1]["function_data"]
    assert not np.shares_memory(data["x"], info["function_data"]["x"])


@pytest.mark.parametrize("goal_set", ["train", "test", "all"])
def test_drawn_goals_come_from_the_chosen_set(goal_set: str) -> None:
    allowed = {tuple(g) for g in load_goal_set().select(goal_set)}
    env = MsPacmanGoalEnv(obs_type="ram", goal_set=goal_set, n_example_points=0)
    drawn = [tuple(env.reset(seed=0)[1]["goal"])] + [tuple(env.reset()[1]["goal"]) for _ in range(40)]
    assert set(drawn) <= allowed


def test_shipped_goals_are_split_disjoint_and_reachable() -> None:
    goals = load_goal_set()
    train = {tuple(g) for g in goals.select("train")}
    test = {tuple(g) for g in goals.select("test")}
    assert len(train) == 108 and len(test) == 36 and not train & test
    explored = {tuple(p) for p in goals.explored}
    assert train | test <= explored
    assert tuple(goals.start) == START
    # Every goal's stored path, replayed through the environment, reaches it within the time limit.
    env = MsPacmanGoalEnv(obs_type="ram", n_example_points=0)
    for goal, path in zip(goals.goals, goals.goal_actions, strict=True):
        env.reset(options={"goal": tuple(goal.tolist())})
        path = path[path >= 0]
        assert 0 < len(path) <= 50
        for action in path:
            *_, terminated, _, info = env.step(int(action))
            if terminated:
                break
        assert info["is_success"], goal


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"goal": (50.0,)}, "pair of numbers"),
        ({"goal": "ab"}, "pair of numbers"),
        ({"goal": (True, 50)}, "pair of numbers"),
        ({"goal": 42}, "pair of numbers"),
        ({"goal": (float("nan"), 50)}, "finite"),
        ({"goal": (50, float("inf"))}, "finite"),
        ({"goal": (5, 50)}, r"must lie in the maze, x in \[12, 171\]"),
        ({"goal": (50, 200)}, "must lie in the maze"),
        ({"target": (50, 50)}, "unknown reset option"),
    ],
)
def test_bad_reset_options_raise(options: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        MsPacmanGoalEnv(obs_type="ram", n_example_points=0).reset(seed=0, options=options)


def test_explicit_goal_accepts_numpy_and_fractional_positions() -> None:
    env = MsPacmanGoalEnv(obs_type="ram", n_example_points=0)
    _, info = env.reset(options={"goal": np.array([100.5, 60.25])})
    assert info["goal"].tolist() == [100.5, 60.25]
    assert info["distance"] == pytest.approx(37.75)


@pytest.mark.parametrize("action", [5, -1, 1.0, "UP", True, np.array([1, 2])])
def test_bad_actions_raise(action: object) -> None:
    env = MsPacmanGoalEnv(obs_type="ram", n_example_points=0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be an integer in \[0, 5\)"):
        env.step(action)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"obs_type": "rgb"}, "obs_type must be one of"),
        ({"goal_set": "val"}, "goal_set must be one of"),
        ({"function_data": "sobol"}, "function_data must be one of"),
        ({"n_example_points": 99}, "square"),
        ({"n_example_points": -1}, "n_example_points to be an int >= 0"),
        ({"n_example_points": 2.0}, "n_example_points to be an int >= 0"),
        ({"repeat_action_probability": 1.0}, r"in \[0, 1\)"),
        ({"repeat_action_probability": "0.25"}, r"in \[0, 1\)"),
        ({"render_mode": "ansi"}, "render_mode must be one of"),
    ],
)
def test_bad_constructor_arguments_raise(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        MsPacmanGoalEnv(**kwargs)


def _discounted_return(env: gym.Env, goal: np.ndarray, actions: np.ndarray) -> tuple[float, bool]:
    """The gamma = 0.9 return of ``actions`` (padded with -1) for ``goal``, and whether she was caught."""
    env.reset(options={"goal": tuple(float(v) for v in goal)})
    total, discount = 0.0, 1.0
    for action in actions[actions >= 0]:
        _, reward, terminated, truncated, info = env.step(int(action))
        total += discount * reward
        discount *= GAMMA
        if terminated or truncated:
            return total, terminated and not info["is_success"]
    return total, False


@pytest.fixture(scope="module")
def captures() -> dict[str, np.ndarray]:
    path = Path(fe_envs.__file__).parent / "assets" / "ms_pacman" / "captures.npz"
    with np.load(path) as data:
        return dict(data)


@pytest.mark.parametrize("version", ["v1", "v0"])
def test_the_searched_captures_and_paths_are_real_and_their_returns_as_stored(captures, version) -> None:
    tag = "" if version == "v1" else "_v0"
    env = gym.make(f"fe/MsPacmanGoal-{version}", obs_type="ram", n_example_points=0)
    for g, goal in enumerate(captures["goals_xy"]):
        capture, caught = _discounted_return(env, goal, captures[f"capture_actions{tag}"][g])
        assert caught and capture == pytest.approx(captures[f"capture_return{tag}"][g], abs=1e-6)
        trying, caught = _discounted_return(env, goal, captures[f"trying_actions{tag}"][g])
        assert not caught and trying == pytest.approx(captures[f"trying_return{tag}"][g], abs=1e-6)


def test_being_caught_never_pays_better_than_trying(captures) -> None:
    # For every shipped goal, the best capture the search found (scripts/make_pacman_captures.py) is worth
    # less than the best way to the goal it found, at gamma = 0.9: in v1. In v0, for some goals it was not.
    np.testing.assert_array_equal(captures["goals_xy"], load_goal_set().goals)
    margin = captures["trying_return"] - captures["capture_return"]
    assert margin.min() > 0, f"a capture pays more than trying for goals {captures['goals_xy'][margin <= 0]}"
    assert (captures["trying_return_v0"] <= captures["capture_return_v0"]).any()


def test_capture_steps_is_checked() -> None:
    for bad in (-1, 2.0, True, "20"):
        with pytest.raises(ValueError, match="expected capture_steps to be an int >= 0"):
            MsPacmanGoalEnv(obs_type="ram", capture_steps=bad)
