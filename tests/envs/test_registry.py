"""The contract every registered fe/ environment keeps, parametrised over the catalog's ids."""

import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import fe_envs  # noqa: F401
from fe_envs.catalog import all_ids, family_of

FE_IDS = all_ids()
SMALL = {"n_example_points": 16}


def make(env_id, **kwargs):
    return gym.make(env_id, **SMALL, **family_of(env_id).fast_kwargs, **kwargs)


def test_the_registry_holds_exactly_the_catalog():
    registered = sorted(env_id for env_id in gym.registry if env_id.startswith("fe/"))
    assert registered == sorted(FE_IDS)
    assert {"fe/HalfCheetahHiP-v0", "fe/TagPO-v0", "fe/MsPacmanGoal-v0", "fe/PendulumHiP-v0"} <= set(FE_IDS)
    for env_id in FE_IDS:
        family = family_of(env_id)
        assert gym.spec(env_id).entry_point == family.entry_point
        for split_id, _ in family.eval_splits.values():
            assert split_id is None or split_id in family.ids


def test_import_is_cheap():
    heavy = "('torch', 'mujoco', 'ale_py', 'pettingzoo')"
    code = f"import sys, fe_envs; print(sorted(m for m in {heavy} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("env_id", FE_IDS)
def test_info_contract(env_id):
    env = make(env_id)
    obs, info = env.reset(seed=0)
    task_space = env.unwrapped.task_space
    data = info["function_data"]
    assert data["x"].dtype == np.float32 and data["y"].dtype == np.float32
    family = family_of(env_id)
    assert data["x"].shape == (16, family.n) and data["y"].shape == (16, family.m)
    assert task_space.shape == (family.task_dim,)
    assert info["task"].dtype == np.float32 and task_space.contains(info["task"])
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    sample = info["function_sample"]
    assert sample["x"].shape == data["x"].shape[1:] and sample["y"].shape == data["y"].shape[1:]
    assert isinstance(reward, float) and type(terminated) is bool and type(truncated) is bool
    assert task_space.contains(info["task"])


@pytest.mark.parametrize("env_id", FE_IDS)
def test_check_env_seeded_rollouts_and_pickling(env_id):
    env = make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    clone = pickle.loads(pickle.dumps(env))

    def run(e):
        obs, info = e.reset(seed=123)
        e.action_space.seed(0)
        out = [np.asarray(obs, np.float64).sum(), info["task"].sum()]
        for _ in range(20):
            obs, reward, terminated, truncated, _ = e.step(e.action_space.sample())
            out += [np.asarray(obs, np.float64).sum(), reward]
            if terminated or truncated:
                obs, info = e.reset()
                out.append(info["task"].sum())
        return out

    assert run(env) == run(make(env_id)) == run(clone)


@pytest.mark.parametrize("env_id", FE_IDS)
@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_envs(env_id, mode):
    kwargs = {**SMALL, **family_of(env_id).fast_kwargs}
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode, **kwargs)
    try:
        obs, info = envs.reset(seed=0)
        assert info["task"].shape[0] == 2 and info["function_data"]["x"].shape[:2] == (2, 16)
        for _ in range(3):
            obs, *_ = envs.step(envs.action_space.sample())
        assert envs.observation_space.contains(obs)
    finally:
        envs.close()


@pytest.mark.parametrize("env_id", ["fe/PendulumHiP-v0", "fe/TagPO-v1"])
def test_a_refused_first_reset_leaves_the_env_usable(env_id):
    # Gymnasium 1.4's passive checker, on by default, would make the step below raise
    # "TypeError: cannot unpack non-iterable NoneType object" (an upstream bug: it marks the first reset
    # checked before checking it); fe ids register without it.
    env = gym.make(env_id, n_example_points=0)
    with pytest.raises(ValueError, match="unknown"):
        env.reset(options={"no_such_option": 1})
    env.reset(seed=0)
    env.step(env.action_space.sample())
    checked = gym.make(env_id, n_example_points=0, disable_env_checker=False)
    assert "PassiveEnvChecker" in str(checked)
