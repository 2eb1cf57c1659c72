"""Stable-Baselines3 PPO on fe/TagPO-v0, with the runner's identity given by function-encoder coefficients.

Trains briefly against the league's training runners, then evaluates on the five held-out runners it never
saw, next to the same agent without context. A tiny budget by default; raise --steps for a real run.

    python examples/zero_shot_sb3.py [--steps 100000]
"""

import argparse

import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO

import fe_envs  # noqa: F401  (registers the ids)
from fe_envs.wrappers import with_context


def evaluate(model: PPO, context: str, adversary_set: str, episodes: int = 10) -> float:
    env = with_context(gym.make("fe/TagPO-v0", adversary_set=adversary_set), context)
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=1000 + episode)
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += reward
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=1024)
    args = parser.parse_args()
    for context in ("none", "fe"):
        env = with_context(gym.make("fe/TagPO-v0"), context)
        model = PPO("MlpPolicy", env, n_steps=512, batch_size=128, gamma=0.9, seed=0, device="cpu")
        model.learn(args.steps)
        print(
            f"context={context:<5} train runners {evaluate(model, context, 'train'):+.2f}   "
            f"held-out runners {evaluate(model, context, 'test'):+.2f}"
        )


if __name__ == "__main__":
    main()
