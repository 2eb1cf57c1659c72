"""Timing helpers shared by the benchmarks: interleaved repetitions, medians, machine facts."""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from datetime import datetime, timezone
from typing import Any

from fe_envs.atomic import atomic_path


def interleaved(candidates: dict[str, Callable[[], float]], repeats: int) -> dict[str, list[float]]:
    """Runs each candidate once per round, ``repeats`` rounds, so drift hits all of them alike.

    Each candidate returns its own measurement (e.g. a rate); the lists of measurements are returned.
    """
    results: dict[str, list[float]] = {name: [] for name in candidates}
    for _ in range(repeats):
        for name, run in candidates.items():
            results[name].append(run())
    return results


def rate(fn: Callable[[], Any], n: int) -> float:
    """Calls ``fn`` n times and returns calls per second."""
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - start)


def median(values: list[float]) -> float:
    return float(statistics.median(values))


def machine() -> dict[str, Any]:
    """Facts that make a number interpretable later."""
    import numpy

    facts: dict[str, Any] = {
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "numpy": numpy.__version__,
    }
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            facts["cpu"] = next(line.split(":", 1)[1].strip() for line in cpuinfo if "model name" in line)
    except (OSError, StopIteration):
        pass
    for module in ("mujoco", "gymnasium", "torch"):
        try:
            facts[module] = __import__(module).__version__
        except ImportError:
            pass
    return facts


def write_json(path: str, payload: dict[str, Any]) -> None:
    """Writes ``payload`` to ``path`` atomically (``fe_envs.atomic``): never half a result file."""
    with atomic_path(path) as tmp, open(tmp, "w") as out:
        json.dump(payload, out, indent=2)
        out.write("\n")


def save_figure(fig: Any, path: str | os.PathLike, **kwargs: Any) -> None:
    """``fig.savefig(path, **kwargs)``, atomically; the format comes from ``path``'s extension."""
    with atomic_path(path, suffix=os.path.splitext(path)[1]) as tmp:
        fig.savefig(tmp, **kwargs)
