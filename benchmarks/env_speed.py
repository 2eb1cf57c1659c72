"""Environment speed: each fe/ environment against the stock environment it is built on, side by side.

Usage:
    python -m benchmarks.env_speed [--quick] [--out benchmarks/results/env_speed.json]

fe/HalfCheetahHiP-v0, against goals:
- steps/s with ``n_example_points=0`` relative to HalfCheetah-v5, both through ``gym.make`` (goal ≥ 0.95×),
  the median of 31 rounds of 1,000 steps each in a shuffled order, on the wall clock and on the process CPU
  clock;
- a reset with new dynamics, in ms (goal ≤ 3 ms);
- generating N = 1,000 and 5,000 example transitions, relative to the bare physics floor of N × frame_skip
  ``mj_step`` calls from set states in a plain loop (goal ≤ 1.3×).
fe/TagPO-v0 and fe/MsPacmanGoal-v0 are measured by ``benchmarks.env_speed_tag`` and
``benchmarks.env_speed_pacman``, included here when they can be imported.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import time
import warnings

import gymnasium as gym
import mujoco
import numpy as np

import fe_envs  # noqa: F401
from benchmarks import _output, _timing
from fe_envs.envs import cheetah_params as params
from fe_envs.envs.cheetah_model import mujoco_warnings_to_python
from fe_envs.envs.half_cheetah_hip import HalfCheetahHiPEnv


def _stepper(env: gym.Env, n_steps: int):
    """A call that steps ``env`` n_steps times and returns (steps per wall second, per CPU second)."""
    actions = np.random.default_rng(0).uniform(-1, 1, size=(n_steps, 6)).astype(np.float32)
    env.reset(seed=0)

    def steps() -> None:
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()

    def run() -> tuple[float, float]:
        wall, cpu = _timing.clocks(steps)
        return n_steps / wall, n_steps / cpu

    return run


def _ratios(rates: dict[str, list[tuple[float, float]]], name: str, clock: int) -> list[float]:
    """Per round: steps/s of ``name`` over HalfCheetah-v5's, on the wall (0) or CPU (1) clock."""
    return [ours[clock] / v5[clock] for ours, v5 in zip(rates[name], rates["v5"], strict=True)]


def cheetah(quick: bool) -> dict:
    # Many short rounds in a shuffled order: on a shared machine a round's neighbour (and whatever else
    # runs then) changes from round to round instead of always favouring one candidate.
    repeats, rounds, round_steps = (3, 3, 500) if quick else (9, 31, 1000)
    with mujoco_warnings_to_python(), warnings.catch_warnings():
        # The stock model's deprecated settotalmass warns on every compile; that is not ours to fix.
        warnings.simplefilter("ignore")
        stock = gym.make("HalfCheetah-v5")
    ours = gym.make("fe/HalfCheetahHiP-v0", n_example_points=0)
    # With every ratio at 1 the physics is HalfCheetah-v5's bit for bit, so the ratio is the cost of
    # the environment itself; sampled dynamics also change the physics' own cost (e.g. more contacts).
    ones = gym.make("fe/HalfCheetahHiP-v0", n_example_points=0, ranges=dict.fromkeys(params.NAMES, 1.0))
    steps = _timing.interleaved(
        {
            "v5": _stepper(stock, round_steps),
            "hip": _stepper(ours, round_steps),
            "ones": _stepper(ones, round_steps),
        },
        rounds,
        shuffle_seed=0,
    )

    env = HalfCheetahHiPEnv(n_example_points=0)
    env.reset(seed=0)
    n_resets = 50 if quick else 300
    reset_ms = 1e3 / _timing.median(
        _timing.interleaved({"r": lambda: _timing.rate(env.reset, n_resets)}, repeats)["r"]
    )
    fixed = HalfCheetahHiPEnv(
        n_example_points=0,
        ranges={
            f"{s}_length": 1.0 for s in ("torso", "bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot")
        },
    )
    fixed.reset(seed=0)
    reset_in_place_ms = 1e3 / _timing.median([_timing.rate(fixed.reset, n_resets) for _ in range(repeats)])

    examples = {}
    single = HalfCheetahHiPEnv(n_example_points=0, n_threads=1)
    for n in (1000,) if quick else (1000, 5000):
        env.reset(seed=1)
        single.reset(seed=1)  # the same dynamics
        rng, single_rng = np.random.default_rng(0), np.random.default_rng(0)
        floor = _physics_floor(env, n)
        timings = _timing.interleaved(
            {
                "ours": functools.partial(
                    _timing.seconds, functools.partial(env.example_transitions, n, rng)
                ),
                "floor": floor,
                "ours_1_thread": functools.partial(
                    _timing.seconds, functools.partial(single.example_transitions, n, single_rng)
                ),
            },
            repeats,
        )
        examples[str(n)] = {
            "ms": 1e3 * _timing.median(timings["ours"]),
            "floor_ms": 1e3 * _timing.median(timings["floor"]),
            "ratio_to_floor": _timing.median(
                [o / f for o, f in zip(timings["ours"], timings["floor"], strict=True)]
            ),
            "one_thread_ratio_to_floor": _timing.median(
                [o / f for o, f in zip(timings["ours_1_thread"], timings["floor"], strict=True)]
            ),
            "threads": env.n_threads,
        }
    return {
        "steps_per_second": {
            "HalfCheetah-v5": _timing.median([wall for wall, _ in steps["v5"]]),
            "fe/HalfCheetahHiP-v0": _timing.median([wall for wall, _ in steps["hip"]]),
        },
        "steps_ratio": _timing.median(_ratios(steps, "ones", 0)),
        "steps_ratio_sampled_dynamics": _timing.median(_ratios(steps, "hip", 0)),
        # Process CPU time: what the steps themselves cost, the steadier clock on a shared machine.
        "steps_ratio_cpu": _timing.median(_ratios(steps, "ones", 1)),
        "steps_ratio_sampled_dynamics_cpu": _timing.median(_ratios(steps, "hip", 1)),
        "steps_rounds": {"rounds": rounds, "steps_per_round": round_steps, "order": "shuffled"},
        "steps_ratio_goal": 0.95,
        "reset_new_dynamics_ms": reset_ms,
        "reset_friction_gear_only_ms": reset_in_place_ms,
        "reset_goal_ms": 3.0,
        "example_transitions": examples,
        "example_transitions_goal_ratio": 1.3,
    }


def _physics_floor(env: HalfCheetahHiPEnv, n: int):
    """N one-step simulations from set states with a plain mj_step loop: the cost of the physics alone."""
    model, data = env.model, mujoco.MjData(env.model)
    x = env.example_transitions(n, np.random.default_rng(1))["x"].astype(np.float64)

    def run() -> float:
        start = time.perf_counter()
        for row in x:
            mujoco.mj_resetData(model, data)
            data.qpos[1:] = row[:8]
            data.qvel[:] = row[8:17]
            data.ctrl[:] = row[17:]
            mujoco.mj_step(model, data, nstep=env.frame_skip)
        return time.perf_counter() - start

    return run


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="a few seconds, for tests")
    parser.add_argument("--out", default=str(_output.RESULTS / "env_speed.json"))
    args = parser.parse_args()
    result = {"machine": _output.machine(), "quick": args.quick, "fe/HalfCheetahHiP-v0": cheetah(args.quick)}
    for name, env_id in (("env_speed_tag", "fe/TagPO-v0"), ("env_speed_pacman", "fe/MsPacmanGoal-v0")):
        try:
            module = importlib.import_module(f"benchmarks.{name}")
        except ImportError as error:
            result[env_id] = {"skipped": f"benchmarks.{name} not importable: {error}"}
            continue
        result[env_id] = module.run(0.3 if args.quick else 2.0)
    _output.write_json(args.out, result)
    cheetah_result = result["fe/HalfCheetahHiP-v0"]
    print(
        f"fe/HalfCheetahHiP-v0 / HalfCheetah-v5 steps/s: {cheetah_result['steps_ratio']:.3f} with v5's "
        f"dynamics (goal >= 0.95), {cheetah_result['steps_ratio_sampled_dynamics']:.3f} with sampled "
        f"dynamics; CPU clock {cheetah_result['steps_ratio_cpu']:.3f} and "
        f"{cheetah_result['steps_ratio_sampled_dynamics_cpu']:.3f}"
    )
    print(f"reset with new dynamics: {cheetah_result['reset_new_dynamics_ms']:.2f} ms (goal <= 3)")
    for n, ex in cheetah_result["example_transitions"].items():
        print(
            f"N={n} examples: {ex['ms']:.1f} ms, {ex['ratio_to_floor']:.2f}x the physics floor (goal <= 1.3)"
        )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
