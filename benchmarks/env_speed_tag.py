"""Steps per second of ``fe/TagPO-v0`` next to the raw mpe2 ``simple_tag`` 1-v-1 parallel env.

Both run 50-step episodes (resets included) with actions drawn in advance, so the clock measures
the environments only. The contenders take turns in short rounds and each reports its median
round, because a shared machine drifts (by up to ~1.7x) within seconds.

Usage::

    python -m benchmarks.env_speed_tag [--duration 2.0] [--out PATH]

``--out`` defaults to ``benchmarks/results/env_speed_tag.json``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

import fe_envs  # noqa: F401  (registers fe/TagPO-v0)
from benchmarks import _output, _timing
from fe_envs.envs.tag import TagParallelEnv

EPISODE = 50
ROUNDS = 5
DEFAULT_OUT = _output.RESULTS / "env_speed_tag.json"


def _actions(steps: int) -> np.ndarray:
    return np.random.default_rng(0).uniform(0, 1, (steps, 2, 5)).astype(np.float32)


def _gym_loop(n_example_points: int) -> Callable[[np.ndarray], None]:
    env = gym.make("fe/TagPO-v0", n_example_points=n_example_points)
    env.reset(seed=0)

    def loop(actions: np.ndarray) -> None:
        for action in actions[:, 0]:
            if env.step(action)[3]:
                env.reset()

    return loop


def _parallel_loop(make: Callable[[], object]) -> Callable[[np.ndarray], None]:
    env = make()
    env.reset(seed=0)
    agents = list(env.possible_agents)

    def loop(actions: np.ndarray) -> None:
        for pair in actions:
            env.step(dict(zip(agents, pair, strict=True)))
            if not env.agents:
                env.reset()

    return loop


def _mpe2_simple_tag() -> object:
    from mpe2 import simple_tag_v4  # mpe2 1.2 renamed simple_tag_v3; pyproject asks for mpe2 >= 1.2

    return simple_tag_v4.parallel_env(
        num_good=1,
        num_adversaries=1,
        num_obstacles=0,
        max_cycles=EPISODE,
        continuous_actions=True,
    )


def run(duration_s: float = 2.0) -> dict:
    """Measures every contender for about ``duration_s`` seconds each; returns the results.

    Args:
        duration_s: Approximate measuring time per contender, split over 5 interleaved rounds.

    Returns:
        Steps per second per contender (median round), and ``ratio``: the median over rounds of
        ``fe/TagPO-v0`` (default settings) steps/s over the raw mpe2 parallel env's.
    """
    contenders = {
        "mpe2_simple_tag_1v1_parallel": _parallel_loop(_mpe2_simple_tag),
        "fe_TagPO_v0": _gym_loop(n_example_points=10_000),
        "fe_TagPO_v0_no_function_data": _gym_loop(n_example_points=0),
        "fe_TagParallelEnv": _parallel_loop(lambda: TagParallelEnv(max_cycles=EPISODE)),
    }
    # Calibrate a round length (in steps) per contender from a short warm-up run.
    steps = {}
    for name, loop in contenders.items():
        start = time.perf_counter()
        loop(_actions(200))
        steps[name] = max(EPISODE, int(200 / (time.perf_counter() - start) * duration_s / ROUNDS))

    def timed(name: str) -> Callable[[], float]:
        actions = _actions(steps[name])

        def measure() -> float:
            start = time.perf_counter()
            contenders[name](actions)
            return steps[name] / (time.perf_counter() - start)

        return measure

    rates = _timing.interleaved({name: timed(name) for name in contenders}, ROUNDS)
    result = {
        name: {"steps_per_s": _timing.median(r), "rounds": [round(x) for x in r]} for name, r in rates.items()
    }

    def ratio(name: str) -> float:
        # Per-round ratios: the two contenders of a round ran seconds apart, under the same load.
        base = rates["mpe2_simple_tag_1v1_parallel"]
        return _timing.median([ours / theirs for ours, theirs in zip(rates[name], base, strict=True)])

    return {
        "results": result,
        "ratio": ratio("fe_TagPO_v0"),
        "ratio_no_function_data": ratio("fe_TagPO_v0_no_function_data"),
        "episode_steps": EPISODE,
        "duration_s": duration_s,
        "machine": _output.machine(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=2.0, help="seconds per contender")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="where to write the JSON")
    args = parser.parse_args()
    report = run(args.duration)
    for name, entry in report["results"].items():
        print(f"{name:32s} {entry['steps_per_s']:10.0f} steps/s")
    print(f"fe/TagPO-v0 / mpe2 parallel: {report['ratio']:.2f}x")
    _output.write_json(str(args.out), report)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
