"""Tests of fe/MsPacmanGoal-v2: the paper's 12-frame agent step, its goal set and its capture proof."""

from __future__ import annotations

import pickle
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import fe_envs
from fe_envs.envs.ms_pacman_goal import CAPTURE_STEPS_BY_SUB_STEPS, MsPacmanGoalEnv
from fe_envs.envs.pacman_emulator import DEATH_TIMER_RANGE, RAM_TIMER, PacmanEmulator
from fe_envs.envs.pacman_goals import POSITION_SCALE, SUCCESS_RADIUS, load_goal_set

gym.register_envs(fe_envs)

ENV_ID = "fe/MsPacmanGoal-v2"
GAMMA = 0.9
NOOP, UP, RIGHT, LEFT, DOWN = range(5)
START = (88, 98)
SUB_STEPS = 3


def rollout(env: gym.Env, seed: int, actions: np.ndarray) -> list:
    """Observations, rewards, flags and infos of a seeded rollout, resetting when episodes end."""
    obs, info = env.reset(seed=seed)
    record = [obs, info["goal"]]
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(int(action))
        record += [obs, reward, terminated, truncated, info["goal"], info["position"]]
        if terminated or truncated:
            obs, info = env.reset()
            record += [obs, info["goal"]]
    return record


def assert_same(a: list, b: list) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_registration_and_defaults() -> None:
    env = gym.make(ENV_ID)
    assert env.spec.max_episode_steps == 50
    assert env.unwrapped.sub_steps == SUB_STEPS and env.unwrapped.capture_steps == 7
    v1 = gym.make("fe/MsPacmanGoal-v1").unwrapped
    assert v1.sub_steps == 1 and v1.capture_steps == 20  # v1 unchanged
    assert gym.make("fe/MsPacmanGoal-v0").unwrapped.capture_steps == 0
    # The sub-step count picks the defaults; an explicit capture_steps still wins.
    assert MsPacmanGoalEnv(obs_type="ram", sub_steps=3).capture_steps == 7
    assert MsPacmanGoalEnv(obs_type="ram", sub_steps=3, capture_steps=0).capture_steps == 0


@pytest.mark.parametrize("bad", [0, 2, 4, True, 3.0, "3", None])
def test_sub_steps_without_a_goal_set_are_refused(bad: object) -> None:
    with pytest.raises(ValueError, match=r"sub_steps must be one of \(1, 3\).*make_pacman_goals.py"):
        MsPacmanGoalEnv(obs_type="ram", sub_steps=bad)


@pytest.mark.parametrize("obs_type", ["ram", "pixels"])
def test_a_twelve_frame_step_is_three_four_frame_steps(obs_type: str) -> None:
    # v2's step equals v1's (4 frames, tested against the emulator and the paper's preprocessing in
    # test_ms_pacman_goal.py) played three times with the same action: the RAM, and in pixels the whole
    # stack (three frames pushed per step, the newest of the step before kept).
    actions = np.random.default_rng(0).integers(0, 5, size=50)
    v2 = MsPacmanGoalEnv(obs_type=obs_type, n_example_points=0, sub_steps=3)
    v1 = MsPacmanGoalEnv(obs_type=obs_type, n_example_points=0)
    goal = {"goal": (150.0, 158.0)}
    obs2, _ = v2.reset(seed=0, options=goal)
    obs1, _ = v1.reset(seed=0, options=goal)
    np.testing.assert_array_equal(obs2, obs1)
    steps = 0
    for action in actions:
        obs2, reward2, terminated2, _, info2 = v2.step(int(action))
        for _ in range(SUB_STEPS):
            obs1, _, terminated1, _, info1 = v1.step(int(action))
            if terminated1:
                break
        np.testing.assert_array_equal(obs2, obs1)
        np.testing.assert_array_equal(info2["position"], info1["position"])
        assert terminated2 == terminated1 and info2["caught"] == info1["caught"]
        steps += 1
        if terminated2:
            break
    assert steps >= 10

    # And the same against the bare emulator: three 4-frame steps of the chosen action.
    if obs_type == "ram":
        emulator = PacmanEmulator()
        emulator.reset()
        v2.reset(seed=0, options=goal)
        ram = np.zeros(128, np.uint8)
        for action in actions[:steps]:
            obs2, *_ = v2.step(int(action))
            caught = any(emulator.step(int(action)) for _ in range(SUB_STEPS))
            emulator.ram(ram)
            np.testing.assert_array_equal(obs2, ram)
            if caught:
                break


def test_each_sub_step_pushes_one_frame() -> None:
    env = MsPacmanGoalEnv(n_example_points=0, sub_steps=3)
    first, _ = env.reset(seed=0)
    assert all(np.array_equal(first[0], first[i]) for i in range(4))
    obs, *_ = env.step(LEFT)
    np.testing.assert_array_equal(obs[0], first[3])  # the reset frame stays, three new ones follow
    for i in range(1, 4):
        for j in range(i):
            assert not np.array_equal(obs[i], obs[j]), (i, j)
    following, *_ = env.step(LEFT)
    np.testing.assert_array_equal(following[0], obs[3])  # the newest frame of the step before
    assert not np.array_equal(following[1], obs[3])


def test_position_reward_and_success_are_read_once_per_agent_step() -> None:
    # From the start, LEFT moves her 88 -> 85 after 4 frames and to 80 after 12. A goal 6 px right of
    # the first sub-step's position is met after 4 frames (v1 succeeds) but not at the end of the
    # 12-frame step: v2 reads the position, success and reward once, after the last sub-step.
    goal = {"goal": (91.0, 98.0)}
    v1 = MsPacmanGoalEnv(obs_type="ram", n_example_points=0)
    v1.reset(seed=0, options=goal)
    _, _, terminated, _, info = v1.step(LEFT)
    assert info["position"].tolist() == [85, 98] and info["is_success"] and terminated

    v2 = MsPacmanGoalEnv(obs_type="ram", n_example_points=0, sub_steps=3)
    v2.reset(seed=0, options=goal)
    _, reward, terminated, _, info = v2.step(LEFT)
    assert info["position"].tolist() == [80, 98]
    assert not info["is_success"] and not terminated and info["distance"] == 11.0
    # One dense reward at the step's end, not a sum over its sub-steps (-(3 + 8 + 11) / 170).
    assert reward == pytest.approx(-11 / 170, abs=1e-6)
    assert reward == pytest.approx(float(info["function_sample"]["y"][0]), abs=1e-7)


def test_being_caught_ends_the_step_at_the_capture_with_the_animation_s_cost() -> None:
    env = MsPacmanGoalEnv(obs_type="ram", n_example_points=0, sub_steps=3)
    env.reset(seed=0, options={"goal": (150, 158)})
    steps, terminated = 0, False
    while not terminated and steps < 100:
        _, reward, terminated, _, info = env.step(UP)  # held UP: caught in the 66th 4-frame step
        steps += 1
    assert terminated and info["caught"] and not info["is_success"]
    assert steps == 22  # the 12-frame step that holds the 66th 4-frame one
    dense = float(info["function_sample"]["y"][0])
    assert reward == pytest.approx(dense - 1.0 + 7 * dense, abs=1e-5)
    ale = env._emulator.ale
    # The step stopped on the capture frame: the animation runs, the life is not taken yet.
    assert DEATH_TIMER_RANGE[0] <= ale.getRAM()[RAM_TIMER] <= DEATH_TIMER_RANGE[1]
    assert ale.lives() == 3


def test_relabelled_reward_is_the_step_reward_at_v2() -> None:
    env = MsPacmanGoalEnv(obs_type="ram", n_example_points=0, sub_steps=3)
    other = MsPacmanGoalEnv(obs_type="ram", n_example_points=0, sub_steps=3)
    for goal in [(150.0, 158.0), (18.0, 26.0)]:
        env.reset(seed=0, options={"goal": (100.0, 50.0)})
        other.reset(seed=0, options={"goal": goal})
        for _ in range(100):
            *_, terminated, _, info = env.step(UP)
            _, reward, other_terminated, _, other_info = other.step(UP)
            relabelled = env.relabelled_reward(info["function_sample"]["x"], other_info["task"], info)
            assert float(relabelled) == pytest.approx(reward, abs=1e-6)
            if terminated or other_terminated:
                break
        assert info["caught"]


# The goal set


@pytest.fixture(scope="module")
def goals():
    return load_goal_set(SUB_STEPS)


def test_v2_goal_set_is_split_by_v1_s_rule(goals) -> None:
    v1 = load_goal_set()
    for goal_set in (v1, goals):
        n = len(goal_set.goals)
        held_out = np.random.default_rng(0).permutation(n)[: round(0.25 * n)]
        np.testing.assert_array_equal(np.flatnonzero(goal_set.test_mask), np.sort(held_out))
    train, test = ({tuple(g) for g in goals.select(s)} for s in ("train", "test"))
    assert len(train) == 112 and len(test) == 38 and not train & test
    assert tuple(goals.start) == START


def test_v2_goals_are_one_per_maze_cell_and_all_reachable_within_the_limit(goals) -> None:
    # Every explored position is reached within the 50-step limit (the deepest 24 steps away), so every
    # 10 px cell with an explored position between the side tunnels, farther than the success radius from
    # the start, has a goal: the explored position nearest its centre.
    explored, depth = goals.explored.astype(float), goals.explored_steps
    assert depth.max() <= 24 and goals.goal_steps.max() <= 50
    keep = (
        (explored[:, 0] >= 18)
        & (explored[:, 0] <= 158)
        & (np.abs(explored - START).max(axis=1) > SUCCESS_RADIUS)
    )
    cells = {tuple(c) for c in (explored[keep] // 10).astype(int)}
    goal_cells = [tuple(c) for c in (goals.goals // 10).astype(int)]
    assert len(goal_cells) == len(set(goal_cells)) and set(goal_cells) == cells
    for goal, cell in zip(goals.goals, goal_cells, strict=True):
        in_cell = explored[keep][np.all((explored[keep] // 10).astype(int) == cell, axis=1)]
        centre = (np.array(cell) + 0.5) * 10
        assert np.abs(goal - centre).sum() == np.abs(in_cell - centre).sum(axis=1).min()
    # v1's cut of goals more than 50 four-frame steps away left out some of these cells.
    assert len(goals.goals) > len(load_goal_set().goals)


def test_every_v2_goal_s_stored_path_reaches_it(goals) -> None:
    env = gym.make(ENV_ID, obs_type="ram", n_example_points=0)
    assert {tuple(g) for g in goals.goals} <= {tuple(p) for p in goals.explored}
    for goal, path in zip(goals.goals, goals.goal_actions, strict=True):
        env.reset(options={"goal": tuple(goal.tolist())})
        path = path[path >= 0]
        assert 0 < len(path) <= 50
        for action in path:
            *_, terminated, truncated, info = env.step(int(action))
            if terminated or truncated:
                break
        assert info["is_success"], goal


@pytest.mark.parametrize("goal_set", ["train", "test"])
def test_v2_draws_its_own_goals(goal_set: str, goals) -> None:
    allowed = {tuple(g) for g in goals.select(goal_set)}
    env = gym.make(ENV_ID, obs_type="ram", goal_set=goal_set, n_example_points=0)
    drawn = [tuple(env.reset(seed=0)[1]["goal"])] + [tuple(env.reset()[1]["goal"]) for _ in range(60)]
    assert set(drawn) <= allowed
    assert not set(drawn) <= {tuple(g) for g in load_goal_set().select(goal_set)}  # not v1's


def test_function_data_spans_the_v2_goals(goals) -> None:
    _, info = gym.make(ENV_ID, obs_type="ram").reset(seed=0)
    x = info["function_data"]["x"]
    np.testing.assert_allclose(x[0], goals.goals.min(axis=0) * POSITION_SCALE, rtol=1e-6)
    np.testing.assert_allclose(x[-1], goals.goals.max(axis=0) * POSITION_SCALE, rtol=1e-6)


# The capture proof


def _discounted_return(env: gym.Env, goal: np.ndarray, actions: np.ndarray) -> tuple[float, bool]:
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
    path = Path(fe_envs.__file__).parent / "assets" / "ms_pacman" / "captures_v2.npz"
    with np.load(path) as data:
        return dict(data)


@pytest.mark.parametrize("capture_steps", [None, 0])
def test_the_v2_captures_and_paths_are_real_and_their_returns_as_stored(captures, capture_steps) -> None:
    tag = "" if capture_steps is None else "_v0"
    env = gym.make(ENV_ID, obs_type="ram", n_example_points=0, capture_steps=capture_steps)
    for g, goal in enumerate(captures["goals_xy"]):
        capture, caught = _discounted_return(env, goal, captures[f"capture_actions{tag}"][g])
        assert caught and capture == pytest.approx(captures[f"capture_return{tag}"][g], abs=1e-6)
        trying, caught = _discounted_return(env, goal, captures[f"trying_actions{tag}"][g])
        assert not caught and trying == pytest.approx(captures[f"trying_return{tag}"][g], abs=1e-6)


def test_being_caught_never_pays_better_than_trying_at_v2(captures) -> None:
    np.testing.assert_array_equal(captures["goals_xy"], load_goal_set(SUB_STEPS).goals)
    assert int(captures["sub_steps"]) == SUB_STEPS and int(captures["capture_steps"]) == 7
    margin = captures["trying_return"] - captures["capture_return"]
    assert margin.min() > 0, f"a capture pays more than trying for goals {captures['goals_xy'][margin <= 0]}"
    # Uncharged (v0's -1 alone), a capture still pays more for some goal at 12-frame steps.
    assert (captures["trying_return_v0"] <= captures["capture_return_v0"]).any()


def test_the_charged_capture_costs_at_least_the_played_out_animation(captures) -> None:
    # The paper's code played the animation out: 6-7 more 12-frame steps, each paying the dense reward,
    # the last also -1. v2 charges the longest of them undiscounted on the capture step, so its capture
    # return is never above the played-out one (and trying beats both).
    steps = captures["animation_steps"]
    assert steps.min() >= 6 and steps.max() == CAPTURE_STEPS_BY_SUB_STEPS[SUB_STEPS] == 7
    assert np.all(captures["capture_return"] <= captures["capture_return_played_out"] + 1e-9)
    assert np.all(captures["trying_return"] > captures["capture_return_played_out"])


@pytest.mark.parametrize("obs_type", ["pixels", "ram"])
def test_check_env_passes_without_warnings(obs_type: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ENV_ID, obs_type=obs_type, render_mode="rgb_array").unwrapped)


@pytest.mark.parametrize("kwargs", [{}, {"obs_type": "ram", "repeat_action_probability": 0.25}])
def test_seeded_rollouts_are_deterministic(kwargs: dict) -> None:
    actions = np.random.default_rng(0).integers(0, 5, size=80)
    first = rollout(gym.make(ENV_ID, **kwargs), 3, actions)
    assert_same(first, rollout(gym.make(ENV_ID, **kwargs), 3, actions))
    other = rollout(gym.make(ENV_ID, **kwargs), 4, actions)
    assert any(not np.array_equal(a, b) for a, b in zip(first, other, strict=False))


def test_pickled_env_reproduces_the_rollout() -> None:
    env = gym.make(ENV_ID, obs_type="ram")
    clone = pickle.loads(pickle.dumps(env))
    assert clone.unwrapped.sub_steps == SUB_STEPS
    actions = np.random.default_rng(2).integers(0, 5, size=60)
    assert_same(rollout(env, 5, actions), rollout(clone, 5, actions))


@pytest.mark.parametrize("vector_cls", [gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv])
def test_vector_envs(vector_cls: type) -> None:
    envs = vector_cls(
        [lambda: gym.make(ENV_ID, obs_type="ram", n_example_points=100)] * 2,
        autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP,
    )
    try:
        obs, info = envs.reset(seed=[0, 1])
        assert obs.shape == (2, 128) and info["function_data"]["x"].shape == (2, 100, 2)
        episodes_done = 0
        for _ in range(60):
            obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
            episodes_done += int(np.sum(terminated | truncated))
            assert reward.shape == (2,) and info["position"].shape == (2, 2)
        assert episodes_done >= 2
    finally:
        envs.close()
