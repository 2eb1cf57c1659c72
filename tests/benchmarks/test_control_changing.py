"""benchmarks.control's study on the changing pendulum: the oracle follows the task in force, the RLS context
forgets, the stationary studies keep their four contexts."""

import gymnasium as gym
import numpy as np

import fe_envs  # noqa: F401  (registers the ids)
from benchmarks.control import RLS, STATIONARY_CONTEXTS, STUDIES, env_kwargs, make_wrap, task_scale


def wrapped(study_name: str, context: str) -> gym.Env:
    study = STUDIES[study_name]
    return make_wrap(study, context)(gym.make(study.env_id, **env_kwargs(study, context)))


def test_the_changing_oracle_sees_the_task_in_force_and_the_stationary_one_the_resets():
    mean, std = task_scale("fe/PendulumHiP-v0")
    for name, follows in (("pendulum_changing_ppo", True), ("pendulum_ppo", False)):
        env = wrapped(name, "oracle")
        obs, info = env.reset(seed=0)
        first = info["task"]
        for _ in range(60):  # past the change before step 51 (the stationary study has none)
            obs, *_, info = env.step(np.zeros(1, np.float32))
        shown = obs[3:] * std.astype(np.float32) + mean.astype(np.float32)
        np.testing.assert_allclose(shown, info["task"] if follows else first, rtol=1e-5)
        assert follows is not np.allclose(info["task"], first)


def test_the_rls_context_is_the_online_wrapper_with_forgetting():
    env = wrapped("pendulum_changing_ppo", "fe_online_rls")
    assert env.source == "online" and env._stream.forgetting == RLS["forgetting"] < 1
    assert env.update_every == RLS["update_every"] and env.sample_every == 1
    today = wrapped("pendulum_changing_ppo", "fe_online")
    assert today._stream.forgetting == 1.0


def test_studies_name_their_contexts():
    assert STUDIES["pendulum_changing_ppo"].contexts == ("none", "fe_online", "fe_online_rls", "oracle")
    assert STUDIES["pendulum_changing_ppo"].env_kwargs == {"task_change_every": 50}
    assert all(STUDIES[n].contexts == STATIONARY_CONTEXTS for n in ("pendulum_sac", "pendulum_ppo"))
