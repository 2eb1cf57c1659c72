"""Makes fe_envs/assets/half_cheetah/state_pool.npz: states that moving cheetahs visit.

The example transitions of fe/HalfCheetahHiP start from these states. They should look like states an
agent meets: running, bounding, falling over, not only the standing start. Each episode runs one
controller in one random dynamics (training ranges) and records every ``--stride``-th state:

- open-loop gaits: per-joint sinusoids with a shared random frequency (1-4 Hz) and random amplitudes and
  phases, plus Gaussian action noise (most episodes; these produce running and bounding);
- uniformly random actions (the states an untrained agent visits).

Usage:
    python scripts/make_cheetah_state_pool.py [--episodes 50] [--stride 5] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from fe_envs.envs.half_cheetah_hip import STATE_POOL, HalfCheetahHiPEnv


def gait_controller(rng: np.random.Generator, dt: float):
    frequency = rng.uniform(1.0, 4.0)
    amplitude = rng.uniform(0.3, 1.0, size=6)
    phase = rng.uniform(0, 2 * np.pi, size=6)
    noise = rng.uniform(0.0, 0.4)

    def act(t: int) -> np.ndarray:
        wave = amplitude * np.sin(2 * np.pi * frequency * t * dt + phase)
        return np.clip(wave + noise * rng.normal(size=6), -1, 1)

    return act


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--steps", type=int, default=1000, help="steps per episode")
    parser.add_argument("--stride", type=int, default=5, help="record every stride-th state")
    parser.add_argument("--random-fraction", type=float, default=0.2, help="episodes with random actions")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=os.path.normpath(STATE_POOL))
    args = parser.parse_args()
    start = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    env = HalfCheetahHiPEnv(n_example_points=0)
    qpos, qvel = [], []
    for episode in range(args.episodes):
        env.reset(seed=int(rng.integers(2**31)))
        if rng.uniform() < args.random_fraction:
            controller = lambda t: rng.uniform(-1, 1, size=6)  # noqa: E731
        else:
            controller = gait_controller(rng, env.dt)
        for t in range(args.steps):
            env.step(controller(t))
            if t % args.stride == args.stride - 1:
                position = env.data.qpos.copy()
                position[0] = 0.0  # the dynamics do not depend on the x position
                qpos.append(position)
                qvel.append(env.data.qvel.copy())
        print(f"episode {episode + 1}/{args.episodes}: x = {env.data.qpos[0]:.1f} m")
    qpos_a, qvel_a = np.array(qpos, np.float32), np.array(qvel, np.float32)
    tmp = args.out + ".tmp.npz"
    np.savez_compressed(tmp, qpos=qpos_a, qvel=qvel_a)
    os.replace(tmp, args.out)  # never leave a half-written pool under the real name
    print(f"wrote {len(qpos_a)} states to {args.out} in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
