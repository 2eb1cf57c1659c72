"""The timing harness shared by the benchmarks: interleaved repetitions, wall and CPU clocks, medians.

A shared machine drifts, so what is compared is measured in one run, interleaved: each repetition runs
every candidate once (optionally in a freshly shuffled order, so that no candidate always follows the
same neighbour and inherits its cold caches), and figures are medians over repetitions. A ratio is the
median of the per-repetition ratios, each pair measured side by side.
"""

from __future__ import annotations

import random
import statistics
import time
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")


def interleaved(
    candidates: dict[str, Callable[[], float]], repeats: int, *, shuffle_seed: int | None = None
) -> dict[str, list[float]]:
    """Runs each candidate once per round, ``repeats`` rounds, so drift hits all of them alike.

    Args:
        candidates: name → a call returning its own measurement (a rate, a duration, ...).
        repeats: rounds.
        shuffle_seed: when given, each round runs the candidates in an order shuffled by
            ``random.Random(shuffle_seed)``; otherwise in the dict's order.

    Returns:
        name → the ``repeats`` measurements, in round order.
    """
    results: dict[str, list[float]] = {name: [] for name in candidates}
    order = list(candidates)
    rng = None if shuffle_seed is None else random.Random(shuffle_seed)
    for _ in range(repeats):
        if rng is not None:
            rng.shuffle(order)
        for name in order:
            results[name].append(candidates[name]())
    return results


def clocks(fn: Callable[[], Any]) -> tuple[float, float]:
    """Calls ``fn`` once; returns (wall seconds, process CPU seconds) it took.

    Wall time is what a user waits; process CPU time is what the call itself costs, and is the steadier
    of the two on a shared machine, where a process is preempted at random.
    """
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    cpu = time.process_time() - cpu
    return time.perf_counter() - wall, cpu


def wall_and_cpu(
    tasks: dict[str, Callable[[], object]], repeats: int, seed: int = 0
) -> dict[str, dict[str, list[float]]]:
    """Times every task once per repetition, in a shuffled order, after one untimed warm-up call each.

    The warm-up fills allocator pools, optimiser state and lazily built kernels. Returns
    ``{"wall" | "cpu": {task: seconds per repetition}}`` (see ``clocks``).
    """
    for task in tasks.values():
        task()
    timed = {name: lambda task=task: clocks(task) for name, task in tasks.items()}
    pairs = interleaved(timed, repeats, shuffle_seed=seed)
    return {
        "wall": {name: [wall for wall, _ in values] for name, values in pairs.items()},
        "cpu": {name: [cpu for _, cpu in values] for name, values in pairs.items()},
    }


def timed(fn: Callable[[], T]) -> tuple[T, float]:
    """Calls ``fn`` once; returns what it returned and the wall seconds it took."""
    start = time.perf_counter()
    result = fn()
    return result, time.perf_counter() - start


def seconds(fn: Callable[[], Any]) -> float:
    """Calls ``fn`` once and returns the wall seconds it took."""
    return timed(fn)[1]


def rate(fn: Callable[[], Any], n: int) -> float:
    """Calls ``fn`` n times and returns calls per second."""
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - start)


def median(values: list[float]) -> float:
    return float(statistics.median(values))


def paired_ratios(times: dict[str, list[float]], reference: str) -> dict[str, float]:
    """Median over repetitions of time(task) / time(reference), each pair measured side by side."""
    return {
        name: median([a / b for a, b in zip(values, times[reference], strict=True)])
        for name, values in times.items()
        if name != reference
    }


def summary(values: list[float]) -> dict[str, float]:
    """``{"median", "min", "max"}`` of ``values`` (over seeds, usually)."""
    return {"median": median(values), "min": float(min(values)), "max": float(max(values))}
