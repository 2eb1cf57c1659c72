"""Stable-Baselines3 PPO on fe/TagPO-v1, with the runner's identity given by function-encoder coefficients.

Trains briefly against the league's training runners, then evaluates on held-out runners it never saw
(``fe_envs.evaluation``: the same seeded episodes for both agents), next to the same agent without context.
A tiny budget by default; raise --steps for a real run. Each reset encodes 200 of the runner's actions (the
env's default 10,000 cost 0.3 s a reset on CPU).

    python examples/zero_shot_sb3.py [--steps 100000]
"""

import argparse

import gymnasium as gym
from stable_baselines3 import PPO

import fe_envs  # noqa: F401  (registers the ids)
from fe_envs.evaluation import evaluate
from fe_envs.wrappers import with_context

ENV_ID = "fe/TagPO-v1"
EXAMPLES = {"n_example_points": 200}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=1024)
    parser.add_argument("--tasks", type=int, default=10, help="evaluation episodes per split")
    args = parser.parse_args()
    for context in ("none", "fe"):
        env = with_context(gym.make(ENV_ID, adversary_set="train", **EXAMPLES), context)
        model = PPO("MlpPolicy", env, n_steps=512, batch_size=128, gamma=0.9, seed=0, device="cpu")
        model.learn(args.steps)
        returns = {
            split: evaluate(
                model,
                ENV_ID,
                split,
                wrap=lambda e, context=context: with_context(e, context),
                n_tasks=args.tasks,
                env_kwargs=EXAMPLES,
            ).returns.mean()
            for split in ("train", "test")
        }
        train, test = returns["train"], returns["test"]
        print(f"context={context:<5} train runners {train:+.2f}   held-out runners {test:+.2f}")


if __name__ == "__main__":
    main()
