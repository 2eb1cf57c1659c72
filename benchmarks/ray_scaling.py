"""How Ray scales fe_envs on this machine: RLlib EnvRunners and ``fe-envs collect --ray``.

Usage:
    python -m benchmarks.ray_scaling [--quick] [--out PATH]

Measures, in one run and on one local Ray:
- sampling: env steps/s of fe/HalfCheetahHiP-v0 + FunctionEncodingWrapper (the shipped encoder, examples
  at reset) with 1 and 2 RLlib EnvRunners (PPO's, 8 envs each, sampling with the policy as in training),
  next to the single-process ``SyncVectorEnv`` of 8 such envs stepping random actions (no RLlib, no
  policy: what the envs alone cost). Goal: 2 runners ≥ 1.6× 1 runner.
- collection: functions/s of ``collect(..., use_ray=True)`` with K = 1 and 2 workers at 5,000 points per
  function, Ray's start-up of the workers included, next to the default in-process collection (whose
  simulation already uses 2 MuJoCo threads). Goal: K = 2 ≥ 1.6× K = 1. The K = 1 and K = 2 datasets are
  checked to be equal.

Rounds are interleaved so the machine's drift hits every candidate alike; medians are reported, with the
1-minute load average before and after the run (other work on a 2-core machine shows up directly in the
ratios).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from datetime import datetime, timezone
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import ray
import torch
from ray.rllib.algorithms.ppo import PPOConfig

from fe_envs.atomic import atomic_path
from fe_envs.collect import collect
from fe_envs.integrations.ray import half_cheetah_hip_env, register_envs

ENV_ID = "fe/HalfCheetahHiP-v0"
GOAL = 1.6
# RLlib's per-step overhead (connectors, one batched forward pass) is paid once per vector step, so a
# runner with one env samples ~4x slower than with 8 (780 against 3,400 steps/s measured here).
ENVS_PER_RUNNER = 8
RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "ray_scaling.json")


def vector_env_rate(n_steps: int) -> float:
    """Env steps/s of a SyncVectorEnv of ENVS_PER_RUNNER wrapped cheetahs, random actions, in this process."""
    envs = gym.vector.SyncVectorEnv(
        [lambda: half_cheetah_hip_env({"context": "fe"})] * ENVS_PER_RUNNER,
        autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP,
    )
    envs.reset(seed=0)
    rounds = n_steps // ENVS_PER_RUNNER
    actions = np.random.default_rng(0).uniform(-1, 1, (rounds, ENVS_PER_RUNNER, 6)).astype(np.float32)
    start = time.perf_counter()
    for action in actions:
        envs.step(action)
    rate = rounds * ENVS_PER_RUNNER / (time.perf_counter() - start)
    envs.close()
    return rate


def build_sampler(n_runners: int) -> object:
    """A PPO algorithm whose ``n_runners`` remote EnvRunners sample the wrapped cheetah."""
    config = (
        PPOConfig()
        .environment(ENV_ID, env_config={"context": "fe"})
        .env_runners(num_env_runners=n_runners, num_envs_per_env_runner=ENVS_PER_RUNNER)
        .debugging(seed=0)
    )
    return config.build_algo()


def runner_rate(algo: object, steps_per_runner: int) -> float:
    """Env steps/s of all of ``algo``'s remote runners sampling ``steps_per_runner`` steps each at once."""
    start = time.perf_counter()
    episodes = algo.env_runner_group.foreach_env_runner(
        lambda runner: runner.sample(num_timesteps=steps_per_runner), local_env_runner=False
    )
    seconds = time.perf_counter() - start
    return sum(len(e) for batch in episodes for e in batch) / seconds


def collect_rate(n_functions: int, n_points: int, num_workers: int | None) -> tuple[float, dict]:
    """Functions/s of one collection (Ray with ``num_workers``, or in-process for None), and its arrays."""
    start = time.perf_counter()
    data = collect(
        ENV_ID,
        n_functions,
        n_points,
        None,
        progress=False,
        use_ray=num_workers is not None,
        num_workers=num_workers,
    )
    return n_functions / (time.perf_counter() - start), data


def interleaved(candidates: dict[str, Callable[[], float]], rounds: int) -> dict[str, list[float]]:
    """Each candidate's measurement once per round, ``rounds`` rounds, so drift hits all of them alike."""
    results: dict[str, list[float]] = {name: [] for name in candidates}
    for _ in range(rounds):
        for name, measure in candidates.items():
            results[name].append(measure())
    return results


def machine() -> dict[str, Any]:
    """What makes the figures interpretable later: when, where, which versions."""
    return {
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        **{m.__name__: m.__version__ for m in (ray, torch, gym, mujoco, np)},
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="tiny sizes, one round (for the tests)")
    parser.add_argument("--out", default=RESULTS)
    args = parser.parse_args()
    rounds = 1 if args.quick else 3
    steps = 200 if args.quick else 6000  # per runner and round
    n_functions, n_points = (4, 500) if args.quick else (24, 5000)
    load_before = os.getloadavg()[0]
    wall = time.perf_counter()
    # Logical CPUs for both runner groups at once (3 actors), so their rounds can be interleaved; only one
    # group samples at a time, so at most 2 processes compete for the 2 cores.
    ray.init(num_cpus=3, include_dashboard=False, log_to_driver=False)
    try:
        register_envs()
        samplers = {n: build_sampler(n) for n in (1, 2)}
        for algo in samplers.values():
            runner_rate(algo, 100)  # warm-up: first episode's reset, module compilation
        sampling = interleaved(
            {
                "vector_env": lambda: vector_env_rate(steps),
                "env_runners_1": lambda: runner_rate(samplers[1], steps),
                "env_runners_2": lambda: runner_rate(samplers[2], steps),
            },
            rounds,
        )
        for algo in samplers.values():
            algo.stop()
        datasets = {}

        def timed_collect(k: int | None) -> float:
            rate, datasets[k] = collect_rate(n_functions, n_points, k)
            return rate

        collection = interleaved(
            {
                "in_process": lambda: timed_collect(None),
                "ray_1": lambda: timed_collect(1),
                "ray_2": lambda: timed_collect(2),
            },
            rounds,
        )
        identical = all(np.array_equal(datasets[1][key], datasets[2][key]) for key in datasets[1])
    finally:
        ray.shutdown()
    sampling_median = {k: statistics.median(v) for k, v in sampling.items()}
    collection_median = {k: statistics.median(v) for k, v in collection.items()}
    runners_speedup = sampling_median["env_runners_2"] / sampling_median["env_runners_1"]
    collect_speedup = collection_median["ray_2"] / collection_median["ray_1"]
    payload = {
        "meta": {
            **machine(),
            "command": "python -m benchmarks.ray_scaling" + (" --quick" if args.quick else ""),
            "quick": args.quick,
            "rounds": rounds,
            "load_average_1min_before": load_before,
            # Includes this run's own 2 busy processes: well above 2 means other work shared the cores.
            "load_average_1min_after": os.getloadavg()[0],
            "wall_s": time.perf_counter() - wall,
        },
        "sampling": {
            "env": f"{ENV_ID} + FunctionEncodingWrapper (shipped encoder, source='examples')",
            "steps_per_runner_per_round": steps,
            "envs_per_runner": ENVS_PER_RUNNER,
            "env_steps_per_s": sampling,
            "median_env_steps_per_s": sampling_median,
            "speedup_2_vs_1_runners": runners_speedup,
            "runners_1_vs_vector_env": sampling_median["env_runners_1"] / sampling_median["vector_env"],
            "goal": GOAL,
            "goal_met": runners_speedup >= GOAL,
        },
        "collection": {
            "n_functions": n_functions,
            "n_points": n_points,
            "functions_per_s": collection,
            "median_functions_per_s": collection_median,
            "speedup_2_vs_1_workers": collect_speedup,
            "datasets_identical_k1_k2": identical,
            "goal": GOAL,
            "goal_met": collect_speedup >= GOAL,
        },
    }
    with atomic_path(args.out) as tmp, open(tmp, "w") as out:
        json.dump(payload, out, indent=2)
        out.write("\n")
    print(f"load average before: {load_before:.2f}")
    print("sampling, env steps/s (median): " + ", ".join(f"{k} {v:.0f}" for k, v in sampling_median.items()))
    print(f"  2 runners / 1 runner: {runners_speedup:.2f}x (goal {GOAL}x)")
    print(
        "collection, functions/s (median): " + ", ".join(f"{k} {v:.2f}" for k, v in collection_median.items())
    )
    print(f"  K=2 / K=1: {collect_speedup:.2f}x (goal {GOAL}x); identical datasets: {identical}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
