"""Cost of FunctionEncodingWrapper on fe/HalfCheetahHiP-v0, against the bare env in the same run.

Usage:
    python -m benchmarks.wrapper_overhead [--quick] [--encoder PATH] [--out PATH]

Measures full 1000-step episodes (reset included) per second:
- bare: fe/HalfCheetahHiP-v0 with ``n_example_points=0``, no wrapper (the reference);
- examples: the wrapper with ``source="examples"`` at the env's default N (goal ≥ 0.8×), and for other N;
- online: ``source="online"``, ``n_example_points=0``, for several ``update_every``, ``sample_every`` and
  ``dense_steps`` (goal ≥ 0.7× at the defaults);
and what a reset costs, split into simulating the example transitions and encoding them. Also the held-out
MSE of the coefficients against N (how many examples the default needs), and, in raw output units, of the
online coefficients after 25/100/500/1000 steps of an episode next to the example coefficients of the same
20 tasks, all evaluated on the same held-out transitions.
"""

from __future__ import annotations

import argparse
import functools
import inspect
import os
import time

import gymnasium as gym
import numpy as np
import torch

import fe_envs  # noqa: F401
from benchmarks import _output, _timing
from fe_envs.collect import collect
from fe_envs.encoder import FunctionEncoder
from fe_envs.envs.half_cheetah_hip import HalfCheetahHiPEnv
from fe_envs.wrappers import FunctionEncodingWrapper
from fe_envs.wrappers.pretrained import pretrained_path

DEFAULT_N = inspect.signature(HalfCheetahHiPEnv).parameters["n_example_points"].default
_WRAPPER = inspect.signature(FunctionEncodingWrapper).parameters
DEFAULT_ONLINE = {name: _WRAPPER[name].default for name in ("update_every", "sample_every", "dense_steps")}
# Before the stride: every transition a sample, a solve every 25 (the previous release's default).
EVERY_STEP = {"update_every": 25, "sample_every": 1, "dense_steps": 0}
# The settings measured side by side (speed and accuracy); --quick measures the first two.
SETTINGS = [DEFAULT_ONLINE, EVERY_STEP] + [
    {"update_every": u, "sample_every": s, "dense_steps": d}
    for u, s, d in ((1, 1, 0), (25, 5, 0), (25, 5, 100), (10, 5, 100), (25, 10, 100), (25, 5, 50))
    if {"update_every": u, "sample_every": s, "dense_steps": d} != DEFAULT_ONLINE
]


def episodes_per_second(env: gym.Env, n_episodes: int, episode_steps: int) -> float:
    actions = np.random.default_rng(0).uniform(-1, 1, (episode_steps, 6)).astype(np.float32)
    start = time.perf_counter()
    for _ in range(n_episodes):
        env.reset()
        for action in actions:
            env.step(action)
    return n_episodes / (time.perf_counter() - start)


def online_name(update_every: int, sample_every: int, dense_steps: int) -> str:
    return f"online update_every={update_every} sample_every={sample_every} dense_steps={dense_steps}"


def online_accuracy(encoder: FunctionEncoder, n_tasks: int, steps: int, settings: list[dict]) -> dict:
    """Held-out MSE of online coefficients after t steps, beside the example coefficients of each task.

    Every variant sees the same tasks, the same actions and the same held-out transitions (2,000 new
    points of the task's dynamics from the state pool); the mean coefficients (the online prior) are
    the reference for "no information".
    """
    checkpoints = [t for t in (25, 100, 500, 1000) if t <= steps]
    variants = {online_name(**kwargs): kwargs for kwargs in settings}
    per_task: dict[str, dict[str, list[float]]] = {
        name: {str(t): [] for t in checkpoints} for name in variants
    }
    reference: dict[str, list[float]] = {"prior (mean coefficients)": [], f"examples N={DEFAULT_N}": []}
    actions = np.random.default_rng(1).uniform(-1, 1, (steps, 6)).astype(np.float32)

    def mse(coefficients: np.ndarray, held_out: dict) -> float:
        prediction = encoder.predict(held_out["x"], coefficients)
        return float(np.mean((prediction - held_out["y"]) ** 2))

    for task in range(n_tasks):
        for i, (name, kwargs) in enumerate(variants.items()):
            env = FunctionEncodingWrapper(
                gym.make("fe/HalfCheetahHiP-v0", n_example_points=DEFAULT_N),
                encoder,
                source="online",
                **kwargs,
            )
            _, info = env.reset(seed=1000 + task)
            held_out = env.unwrapped.example_transitions(2000, np.random.default_rng(task))
            if i == 0:
                data = info["function_data"]
                reference[f"examples N={DEFAULT_N}"].append(
                    mse(encoder.compute_coefficients(data["x"], data["y"]), held_out)
                )
                reference["prior (mean coefficients)"].append(mse(info["coefficients"], held_out))
            for t, action in enumerate(actions, start=1):
                *_, info = env.step(action)
                if str(t) in per_task[name]:
                    per_task[name][str(t)].append(mse(info["coefficients"], held_out))
    rows = dict(per_task)
    rows.update({name: {"any": values} for name, values in reference.items()})
    return {
        "n_tasks": n_tasks,
        "median": {name: {t: _timing.median(v) for t, v in cols.items()} for name, cols in rows.items()},
        "min": {name: {t: float(min(v)) for t, v in cols.items()} for name, cols in rows.items()},
        "max": {name: {t: float(max(v)) for t, v in cols.items()} for name, cols in rows.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="seconds, for tests")
    parser.add_argument("--encoder", default=None, help="default: the shipped fe/HalfCheetahHiP-v0 encoder")
    parser.add_argument("--out", default=str(_output.RESULTS / "wrapper_overhead.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    encoder = FunctionEncoder.load(args.encoder or pretrained_path("fe/HalfCheetahHiP-v0"))
    repeats, n_episodes, steps = (2, 1, 100) if args.quick else (5, 2, 1000)

    def make(source: str = "examples", n: int = DEFAULT_N, wrap: bool = True, **online: int) -> gym.Env:
        env = gym.make("fe/HalfCheetahHiP-v0", n_example_points=0 if source == "online" else n)
        if wrap:
            env = FunctionEncodingWrapper(env, encoder, source=source, **online)
        env.reset(seed=0)
        return env

    candidates = {"bare": make(wrap=False, n=0), f"examples N={DEFAULT_N}": make()}
    for n in (50, 1000) if not args.quick else ():
        candidates[f"examples N={n}"] = make(n=n)
    settings = SETTINGS[:2] if args.quick else SETTINGS
    for online in settings:
        candidates[online_name(**online)] = make("online", **online)
    rates = _timing.interleaved(
        {
            name: lambda env=env: episodes_per_second(env, n_episodes, steps)
            for name, env in candidates.items()
        },
        repeats,
    )
    ratios = {
        name: _timing.median([r / b for r, b in zip(rates[name], rates["bare"], strict=True)])
        for name in candidates
        if name != "bare"
    }

    # A reset with examples, split into its parts.
    env = HalfCheetahHiPEnv(n_example_points=DEFAULT_N)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    simulate, encode, bare_reset = [], [], []
    for _ in range(5 if args.quick else 50):
        data, seconds = _timing.timed(lambda: env.example_transitions(DEFAULT_N, rng))
        simulate.append(seconds)
        encode.append(_timing.seconds(functools.partial(encoder.compute_coefficients, data["x"], data["y"])))
        bare_reset.append(_timing.seconds(lambda: env.set_hidden_params(env.sample_hidden_params(rng))))

    # Held-out MSE of the coefficients against the number of examples.
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        data = collect("fe/HalfCheetahHiP-v0", 8 if args.quick else 40, 3000, os.path.join(tmp, "d.npz"),
                       seed=12345, progress=False)  # fmt: skip
    xs = np.broadcast_to(data["x"], (len(data["y"]), *data["x"].shape))
    accuracy = {
        str(n): encoder.evaluate(xs, data["y"], n_examples=n, seed=0)["mse"]
        for n in (10, 25, 50, 100, 200, 500, 1000, 2000)
    }
    online_mse = online_accuracy(encoder, n_tasks=2 if args.quick else 20, steps=steps, settings=settings)
    default_online = online_name(**DEFAULT_ONLINE)
    result = {
        "machine": _output.machine(),
        "quick": args.quick,
        "episode_steps": steps,
        "default_n_example_points": DEFAULT_N,
        "default_online": DEFAULT_ONLINE,
        "episodes_per_second": {name: _timing.median(v) for name, v in rates.items()},
        "throughput_ratio_to_bare": ratios,
        "goals": {f"examples N={DEFAULT_N}": 0.8, default_online: 0.7},
        "reset_cost_ms": {
            "new_dynamics": 1e3 * _timing.median(bare_reset),
            "simulate_examples": 1e3 * _timing.median(simulate),
            "encode_examples": 1e3 * _timing.median(encode),
        },
        "held_out_mse_vs_n_examples": accuracy,
        "online_held_out_mse": online_mse,
        "encoder": args.encoder or "shipped",
    }
    _output.write_json(args.out, result)
    for name, ratio in ratios.items():
        print(f"{name:<28} {ratio:.3f}x the bare env's episodes/s")
    cost = result["reset_cost_ms"]
    print(f"reset: new dynamics {cost['new_dynamics']:.2f} ms, simulate {DEFAULT_N} examples "
          f"{cost['simulate_examples']:.2f} ms, encode them {cost['encode_examples']:.2f} ms")  # fmt: skip
    print("held-out MSE vs examples: " + ", ".join(f"N={n}: {m:.4f}" for n, m in accuracy.items()))
    for name, row in online_mse["median"].items():
        print(
            f"held-out MSE, median over tasks, {name}: " + ", ".join(f"{k}: {v:.4f}" for k, v in row.items())
        )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
