"""Every size a user passes to the fe/ environments has an upper bound, checked before it is allocated."""

from __future__ import annotations

import gymnasium as gym
import pytest

import fe_envs  # noqa: F401  (registers the fe/ ids)
from fe_envs.collect import collect
from fe_envs.envs import MAX_EXAMPLE_POINTS
from fe_envs.envs.half_cheetah_hip import HalfCheetahHiPEnv
from fe_envs.envs.half_cheetah_hip_warp import HalfCheetahHiPWarpVectorEnv
from fe_envs.envs.ms_pacman_goal import MsPacmanGoalEnv

IDS = [
    "fe/PendulumHiP-v0",
    "fe/HalfCheetahHiP-v0",
    "fe/TagPO-v0",
    "fe/TagPO-v1",
    "fe/MsPacmanGoal-v0",
    "fe/MsPacmanGoal-v1",
]


@pytest.mark.parametrize("env_id", IDS)
def test_too_many_example_points_are_refused_at_construction_with_the_limit(env_id):
    kwargs = {"obs_type": "ram", "function_data": "random"} if "Pacman" in env_id else {}
    with pytest.raises(
        ValueError, match=r"^expected n_example_points to be an int <= 1000000 .*received 10{9}$"
    ):
        gym.make(env_id, n_example_points=10**9, **kwargs)  # was: 15 GiB allocated on reset (Tag)


def test_the_limit_itself_is_accepted():
    env = gym.make("fe/PendulumHiP-v0", n_example_points=MAX_EXAMPLE_POINTS)
    _, info = env.reset(seed=0)
    assert info["function_data"]["x"].shape == (MAX_EXAMPLE_POINTS, 4)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_threads": 0}, "n_threads to be an int >= 1, received 0"),  # was read as the default
        ({"n_threads": -3}, "n_threads to be an int >= 1, received -3"),
        ({"n_threads": 2.7}, "n_threads to be an int >= 1, received 2.7"),
        ({"n_threads": 10_000}, "n_threads to be an int <= 256"),
        ({"frame_skip": 0}, "frame_skip to be an int >= 1, received 0"),
        ({"frame_skip": 10**6}, "frame_skip to be an int <= 1000"),
    ],
)
def test_cheetah_sizes_are_bounded(kwargs, message):
    with pytest.raises(ValueError, match=rf"^expected {message}"):
        HalfCheetahHiPEnv(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"num_envs": 0}, "num_envs to be an int >= 1, received 0"),
        ({"num_envs": 10**7}, "num_envs to be an int <= 1000000"),
        ({"num_envs": 2, "max_episode_steps": 0}, "max_episode_steps to be an int >= 1, received 0"),
        ({"num_envs": 2, "max_episode_steps": 2.5}, "max_episode_steps to be an int >= 1, received 2.5"),
        ({"num_envs": 2, "n_example_points": 10**9}, "n_example_points to be an int <= 1000000"),
        ({"num_envs": 2, "n_threads": 0}, "n_threads to be an int >= 1, received 0"),
        ({"num_envs": 2, "frame_skip": 0}, "frame_skip to be an int >= 1, received 0"),
    ],
)
def test_warp_sizes_are_bounded_before_warp_is_imported(kwargs, message):
    with pytest.raises(ValueError, match=rf"^expected {message}"):
        HalfCheetahHiPWarpVectorEnv(**kwargs)


def test_pacman_capture_steps_is_bounded():
    with pytest.raises(ValueError, match=r"^expected capture_steps to be an int <= 10000, received 10{400}$"):
        MsPacmanGoalEnv(obs_type="ram", function_data="random", capture_steps=10**400)


@pytest.mark.parametrize("env_id", ["fe/PendulumHiP-v0", "fe/TagPO-v0"])
def test_collect_refuses_too_many_points_before_collecting(env_id):
    # The pendulum's inputs are drawn by example_transitions, not through the constructor.
    with pytest.raises(ValueError, match=r"^n_points must be <= 1000000 .*got 1000000000$"):
        collect(env_id, n_functions=2, n_points=10**9, path=None)


@pytest.mark.parametrize("value", [1e300, 1e-300, 1e4, 1e-4])
def test_pendulum_hidden_parameters_outside_their_accepted_range_are_refused_by_name(value):
    # 1e300 used to be accepted and read back as inf in info["task"] (float32); 1e-300 as 0.0.
    env = gym.make("fe/PendulumHiP-v0", n_example_points=0)
    refused = rf"^expected hidden parameter 'mass' in \[0.001, 1000\] kg .*received {value!r}$"
    with pytest.raises(ValueError, match=refused.replace("+", r"\+")):
        env.reset(seed=0, options={"hidden_params": {"mass": value}})
    with pytest.raises(ValueError, match="'mass'"):
        env.unwrapped.set_hidden_params([value, 1.0, 10.0, 0.0])


def test_every_pendulum_hidden_parameter_reads_back_exactly_at_its_accepted_limits():
    from fe_envs.envs.pendulum_hip import HIDDEN_PARAMETERS, NAMES

    env = gym.make("fe/PendulumHiP-v0", n_example_points=0)
    for i, p in enumerate(HIDDEN_PARAMETERS):
        assert p.valid[0] <= p.low <= p.high <= p.valid[1], p.name  # the training range lies inside
        for limit in p.valid:
            _, info = env.reset(seed=0, options={"hidden_params": {NAMES[i]: limit}})
            assert info["task"][i] == pytest.approx(limit, rel=1e-6)


@pytest.mark.parametrize(("name", "limit"), [("friction", 100), ("torso_length", 10), ("bfoot_gear", 10000)])
def test_cheetah_ratios_above_their_accepted_range_are_refused_by_name(name, limit):
    env = gym.make("fe/HalfCheetahHiP-v0", n_example_points=0)
    refused = rf"^hidden_params: the ratio of '{name}' must be <= {limit} .*got 1e\+300$"
    with pytest.raises(ValueError, match=refused):
        env.reset(seed=0, options={"hidden_params": {name: 1e300}})
    with pytest.raises(ValueError, match=rf"^ranges\['{name}'\]: the ratio of '{name}' must be <= {limit}"):
        HalfCheetahHiPEnv(ranges={name: (1.0, 1e300)})
    _, info = env.reset(seed=0, options={"hidden_params": {name: float(limit)}})
    assert info["task"].max() == limit
