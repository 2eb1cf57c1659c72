"""TaskContextWrapper(follow=True): the oracle of an env whose task changes within an episode."""

import gymnasium as gym
import numpy as np
import pytest

import fe_envs  # noqa: F401  (registers the fe/ ids)
from fe_envs.wrappers import TaskContextWrapper


def rollout(follow: bool, steps: int = 12) -> tuple[list[np.ndarray], list[dict]]:
    env = gym.make("fe/PendulumHiP-v0", n_example_points=0, task_change_every=5)
    env = TaskContextWrapper(env, follow=follow)
    obs, info = env.reset(seed=3)
    contexts, infos = [obs[-len(info["task"]) :]], [info]
    for _ in range(steps):
        obs, _, _, _, info = env.step(np.zeros(1, np.float32))
        contexts.append(obs[-len(info["task"]) :])
        infos.append(info)
    return contexts, infos


def test_following_oracle_shows_every_steps_task_and_the_holding_one_the_resets():
    followed, infos = rollout(follow=True)
    held, _ = rollout(follow=False)
    changes = [i for i, info in enumerate(infos) if "task_change" in info]
    assert changes, "the schedule changed no task in 12 steps"
    for context, info in zip(followed, infos, strict=True):
        np.testing.assert_allclose(context, info["task"], rtol=1e-6)
    for context in held:
        np.testing.assert_allclose(context, infos[0]["task"], rtol=1e-6)
    assert not np.allclose(followed[-1], held[-1])  # after a change the two disagree


def test_follow_must_be_a_bool():
    with pytest.raises(TypeError, match="follow must be True or False"):
        TaskContextWrapper(gym.make("fe/PendulumHiP-v0", n_example_points=0), follow="yes")
