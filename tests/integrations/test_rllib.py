"""A short RLlib PPO run on fe/TagPO-v0 through the registered creators, on a local Ray."""

import math

import pytest

ray = pytest.importorskip("ray", reason="the Ray tests need the extra: pip install 'fe-envs[ray]'")

from ray.rllib.algorithms.ppo import PPOConfig  # noqa: E402

from fe_envs.integrations.ray import register_envs  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_ppo_on_tag_logs_returns_and_evaluates_on_the_held_out_runners():
    register_envs()
    env_config = {"context": "fe"}
    config = (
        PPOConfig()
        .environment("fe/TagPO-v0", env_config=env_config)
        .env_runners(num_env_runners=1, num_envs_per_env_runner=1)
        .training(train_batch_size_per_learner=200, minibatch_size=100, num_epochs=1)
        .evaluation(
            evaluation_interval=1,
            evaluation_duration=2,
            evaluation_duration_unit="episodes",
            evaluation_config={"env_config": {**env_config, "split": "test"}},
        )
        .debugging(seed=0)
    )
    algo = config.build_algo()
    try:
        result = algo.train()
        # The remote runner built its env with the creator (fe_envs imported there), on the training runners.
        remote = algo.env_runner_group.foreach_env_runner(
            lambda runner: runner.env.unwrapped.envs[0].unwrapped.adversary_set, local_env_runner=False
        )
        evaluator = algo.eval_env_runner.env.unwrapped.envs[0]
    finally:
        algo.stop()
    assert remote == ["train"]
    assert evaluator.unwrapped.adversary_set == "test"
    assert evaluator.observation_space.shape[0] > 2  # the FE coefficients are in the observation
    assert result["num_env_steps_sampled_lifetime"] >= 200
    for returns in (result["env_runners"]["episode_return_mean"],
                    result["evaluation"]["env_runners"]["episode_return_mean"]):  # fmt: skip
        assert math.isfinite(returns) and -13 <= returns <= 0  # Tag's returns lie in about [-12.7, 0]
