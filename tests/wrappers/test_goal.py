"""The goal-observed view of fe/MsPacmanGoal: relabelled rewards are the env's, and HER runs on it."""

import gymnasium as gym
import numpy as np
import pytest

import fe_envs  # noqa: F401
from fe_envs.envs.pacman_goals import load_goal_set
from fe_envs.wrappers.goal import GoalObservationWrapper


def make(version: str = "v1") -> GoalObservationWrapper:
    return GoalObservationWrapper(gym.make(f"fe/MsPacmanGoal-{version}", obs_type="ram", n_example_points=0))


def play(env: GoalObservationWrapper, goal, actions) -> tuple[list, list, list, list]:
    obs, info = env.reset(options={"goal": tuple(float(v) for v in goal)})
    achieved, rewards, infos, ended = [], [], [], False
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(int(action))
        achieved.append(obs["achieved_goal"])
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            ended = True
            break
    return achieved, rewards, infos, ended


@pytest.mark.parametrize("version", ["v1", "v0"])
def test_relabelled_rewards_equal_the_env_rewards_for_those_goals(version) -> None:
    env = make(version)
    goals = load_goal_set().goals
    rng = np.random.default_rng(0)
    for _ in range(6):
        actions = rng.integers(1, 5, 50)
        own, other = goals[rng.choice(len(goals), 2, replace=False)]
        achieved, _, infos, _ = play(env, own, actions)
        relabelled = env.compute_reward(
            np.array(achieved), np.tile(other / 170, (len(achieved), 1)), np.array(infos)
        )
        # The same actions played for the other goal (the game does not depend on the goal) until either ends.
        _, rewards, _, _ = play(env, other, actions)
        n = min(len(rewards), len(relabelled))
        np.testing.assert_allclose(relabelled[:n], rewards[:n], rtol=0, atol=2e-6)
    # One goal at a time too (a dict info), on a step where she is caught: the capture term is included.
    env.reset(options={"goal": (150.0, 158.0)})
    for _ in range(200):
        obs, reward, terminated, _, info = env.step(1)  # held UP is caught
        if terminated:
            break
    assert info["caught"]
    assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == pytest.approx(
        reward, abs=2e-6
    )


def test_the_goal_view_passes_the_checkers() -> None:
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make()
    check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)
    with pytest.raises(ValueError, match="needs relabelled_reward"):
        GoalObservationWrapper(gym.make("CartPole-v1"))


def test_dqn_with_her_runs_on_the_goal_view() -> None:
    from stable_baselines3 import DQN, HerReplayBuffer

    model = DQN(
        "MultiInputPolicy",
        make(),
        replay_buffer_class=HerReplayBuffer,
        # The capture term needs each step's info["caught"], which the buffer drops unless asked.
        replay_buffer_kwargs={
            "n_sampled_goal": 4,
            "goal_selection_strategy": "future",
            "copy_info_dict": True,
        },
        learning_starts=100,
        buffer_size=2000,
        batch_size=32,
        seed=0,
        device="cpu",
    )
    model.learn(300)
    assert model.num_timesteps == 300 and model._n_updates > 0
