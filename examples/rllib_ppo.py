"""RLlib PPO on fe/TagPO-v1 with function-encoder context, evaluated on the 24 held-out runners.

Trains against the league's training runners on --env-runners EnvRunner processes, and after every
iteration evaluates on the held-out runners (``split="test"``), which training never sees. A tiny budget
by default; raise --iterations (and --batch) for a real run.

    python examples/rllib_ppo.py [--env-runners 2] [--iterations 2] [--context fe|oracle|none]

On a laptop this starts a local Ray; on a cluster, point it at the head node with
``RAY_ADDRESS=ray://HEAD:10001`` (or run it on the head node with ``RAY_ADDRESS=auto``): ``ray.init()``
reads the variable. Every runner needs fe-envs installed (``pip install "fe-envs[ray]"``, or a Ray
runtime environment with it).
"""

import argparse

import ray
from ray.rllib.algorithms.ppo import PPOConfig

from fe_envs.integrations.ray import register_envs


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env-runners", type=int, default=1, help="EnvRunner processes sampling in parallel")
    parser.add_argument("--iterations", type=int, default=2, help="PPO iterations (train + evaluate)")
    parser.add_argument("--batch", type=int, default=400, help="env steps per iteration")
    parser.add_argument("--context", default="fe", choices=("none", "fe", "oracle"))
    parser.add_argument("--encoder", default=None, help="path to a saved encoder (default: the shipped one)")
    parser.add_argument("--eval-episodes", type=int, default=5, help="held-out episodes per evaluation")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    # The encoder travels to every runner as a path; each runner builds its envs with the registered
    # creator (fe_envs.integrations.ray.tag_po_env).
    # 200 of the runner's actions per reset: the env's default 10,000 cost 0.3 s a reset on CPU.
    env_config = {"context": args.context, "env_kwargs": {"n_example_points": 200}}
    if args.encoder is not None:
        env_config["encoder"] = args.encoder
    config = (
        PPOConfig()
        .environment("fe/TagPO-v1", env_config=env_config)
        .env_runners(num_env_runners=args.env_runners, num_envs_per_env_runner=1)
        .training(
            train_batch_size_per_learner=args.batch,
            minibatch_size=min(128, args.batch),
            num_epochs=4,
            gamma=0.9,
            lr=3e-4,
        )
        .evaluation(
            evaluation_interval=1,
            evaluation_duration=args.eval_episodes,
            evaluation_duration_unit="episodes",
            # RLlib cannot pass reset options: the held-out runners are chosen by the env's config.
            evaluation_config={"env_config": {**env_config, "split": "test"}},
        )
        .debugging(seed=args.seed)
    )
    ray.init()  # local, or the cluster named by RAY_ADDRESS
    try:
        register_envs()
        algo = config.build_algo()
        for iteration in range(1, args.iterations + 1):
            result = algo.train()
            train_return = result["env_runners"].get("episode_return_mean", float("nan"))
            eval_return = result["evaluation"]["env_runners"].get("episode_return_mean", float("nan"))
            steps = result["num_env_steps_sampled_lifetime"]
            print(
                f"iteration {iteration}: {steps} env steps, return on training runners {train_return:.2f}, "
                f"on held-out runners {eval_return:.2f}"
            )
        algo.stop()
    finally:
        ray.shutdown()


if __name__ == "__main__":
    main()
