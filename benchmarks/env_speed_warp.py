"""Speed of the MuJoCo Warp vector env of fe/HalfCheetahHiP against the number of worlds.

Usage:
    python -m benchmarks.env_speed_warp [--quick] [--device cpu]
        [--out benchmarks/results/env_speed_warp.json]

Measured, in env-steps/s (one env step = frame_skip = 5 physics steps of one world):
- the Warp vector env's ``step`` at 1 … 4096 worlds (1 … 65,536 on a GPU), its physics alone (the captured
  graph) beside it, with no resets inside the timed steps;
- the resampling cost, separately: a reset of every world (a host MjSpec compile per world, the copy into
  the world's slots and, with ``n_example_points=100``, the examples simulated with ``mujoco.rollout`` on
  the host, or on the device with ``examples_on_device=True``), per world, what it adds per env step when
  episodes last 1000 steps, and the step rate with it included;
- references on the same machine in the same run: the CPU env (``n_example_points=0``) in a Gymnasium
  ``SyncVectorEnv``, and ``mujoco.rollout`` stepping N states 5 physics steps (the C floor, 2 threads).
The 1-minute load average is recorded before and after: this machine is shared.
"""

from __future__ import annotations

import argparse
import functools
import os
import time
from collections.abc import Callable

import gymnasium as gym
import mujoco
import numpy as np
from mujoco import rollout

import fe_envs  # noqa: F401
from benchmarks import _output, _timing
from fe_envs.envs.cheetah_model import CheetahModelBuilder
from fe_envs.envs.half_cheetah_hip_warp import HalfCheetahHiPWarpVectorEnv

EPISODE_STEPS = 1000
FRAME_SKIP = 5


def _load() -> float:
    return os.getloadavg()[0]


def _steps_for(n_worlds: int, quick: bool) -> int:
    # About the same number of world-steps per measurement at every size, at least a few calls.
    return max(3, min(200, (2_000 if quick else 20_000) // n_worlds))


def warp_curve(device: str, sizes: list[int], quick: bool, repeats: int) -> list[dict]:
    rows = []
    for n in sizes:
        env = HalfCheetahHiPWarpVectorEnv(n, device=device, n_example_points=0)
        env.reset(seed=0)
        actions = np.random.default_rng(0).uniform(-1, 1, (n, 6)).astype(np.float32)
        env.step(actions)  # captures the graph
        steps = _steps_for(n, quick)

        def physics(worlds=env.worlds, actions=actions) -> None:
            worlds.step(actions)
            worlds.state()  # waits for the device

        timings = _timing.interleaved(
            {
                "env": functools.partial(_env_steps_per_s, functools.partial(env.step, actions), n, steps),
                "physics": functools.partial(_env_steps_per_s, physics, n, steps),
            },
            repeats,
        )
        rows.append(
            {
                "num_worlds": n,
                "env_steps_per_s": _timing.median(timings["env"]),
                "physics_only_env_steps_per_s": _timing.median(timings["physics"]),
                "steps_per_measurement": steps,
            }
        )
        print(rows[-1], flush=True)
        env.close()
    return rows


def resampling(device: str, n: int, repeats: int) -> dict:
    out: dict = {"num_worlds": n}
    for points, on_device in ((0, False), (100, False), (100, True)):
        env = HalfCheetahHiPWarpVectorEnv(
            n, device=device, n_example_points=points, examples_on_device=on_device
        )
        env.reset(seed=0)
        seconds = min(_seconds(env.reset) for _ in range(repeats))
        name = f"n_example_points_{points}" + ("_on_device" if on_device else "")
        out[f"reset_all_ms_{name}"] = 1e3 * seconds
        out[f"per_world_ms_{name}"] = 1e3 * seconds / n
        env.close()
    builder = CheetahModelBuilder()
    rng = np.random.default_rng(0)
    ratios = [rng.uniform(0.5, 1.5, 14) for _ in range(20)]
    out["host_compile_ms_per_world"] = (
        1e3 * min(_seconds(lambda: [builder.build(r) for r in ratios]) for _ in range(repeats)) / 20
    )
    return out


def _env_steps_per_s(step: Callable[[], object], n: int, steps: int) -> float:
    """Calls ``step`` (one env step of n worlds) ``steps`` times; returns env-steps/s."""
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return n * steps / (time.perf_counter() - start)


def _seconds(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def sync_cpu_curve(sizes: list[int], quick: bool, repeats: int) -> list[dict]:
    rows = []
    for n in sizes:
        envs = gym.make_vec("fe/HalfCheetahHiP-v0", num_envs=n, vectorization_mode="sync", n_example_points=0)
        envs.reset(seed=0)
        actions = np.random.default_rng(0).uniform(-1, 1, (n, 6)).astype(np.float32)
        steps = max(3, (300 if quick else 3_000) // n)

        run = functools.partial(_env_steps_per_s, functools.partial(envs.step, actions), n, steps)
        rows.append({"num_envs": n, "env_steps_per_s": _timing.median([run() for _ in range(repeats)])})
        print("sync", rows[-1], flush=True)
        envs.close()
    return rows


def rollout_curve(sizes: list[int], quick: bool, repeats: int) -> list[dict]:
    model = CheetahModelBuilder().build(np.ones(14))
    datas = [mujoco.MjData(model) for _ in range(2)]
    rows = []
    for n in sizes:
        state = np.zeros((n, mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
        state[:, 1 : 1 + model.nq] = model.qpos0
        control = np.random.default_rng(0).uniform(-1, 1, (n, FRAME_SKIP, model.nu))
        steps = _steps_for(n, quick)

        def run(state=state, control=control, steps=steps, n=n) -> float:
            start = time.perf_counter()
            current = state
            for _ in range(steps):
                out, _ = rollout.rollout(model, datas, current, control, nstep=FRAME_SKIP)
                current = out[:, -1]
            return n * steps / (time.perf_counter() - start)

        rows.append({"num_states": n, "env_steps_per_s": _timing.median([run() for _ in range(repeats)])})
        print("rollout", rows[-1], flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="a few seconds per size, for a smoke run")
    parser.add_argument("--device", default="cpu", help="Warp device: cpu, cuda, cuda:0, ...")
    parser.add_argument("--out", default=str(_output.RESULTS / "env_speed_warp.json"))
    args = parser.parse_args()
    import mujoco_warp
    import warp as wp

    repeats = 2 if args.quick else 3
    gpu = wp.get_cuda_device_count() > 0
    top = 65_536 if args.device.startswith("cuda") else 4_096
    sizes = [4**k for k in range(7) if 4**k <= top]
    if top > 4_096:
        sizes += [16_384, 65_536]
    result = {
        "machine": {
            **_output.machine(),
            "warp": wp.__version__,
            "mujoco_warp": mujoco_warp.__version__,
            "load_1min_before": _load(),
        },
        "quick": args.quick,
        "device": args.device,
        "gpu": {
            "available": gpu,
            "note": (
                "a CUDA device was present"
                if gpu
                else "no GPU in this session: only Warp's CPU device was measured; the GPU curve (1 … 65,536 "
                "worlds), the 0.5 M env-steps/s goal and the MJX comparison are still to be run"
            ),
        },
        "episode_steps": EPISODE_STEPS,
        "frame_skip": FRAME_SKIP,
    }
    result["warp_vector_env"] = warp_curve(args.device, sizes, args.quick, repeats)
    result["resampling"] = resampling(args.device, 64, repeats)
    per_world = result["resampling"]["per_world_ms_n_example_points_100"]
    result["resampling"]["amortised_ms_per_env_step_n_example_points_100"] = per_world / EPISODE_STEPS
    # Resampling runs on the host, once per world per episode: its cost per env step adds to the step's.
    for row in result["warp_vector_env"]:
        seconds_per_env_step = 1.0 / row["env_steps_per_s"] + 1e-3 * per_world / EPISODE_STEPS
        row["env_steps_per_s_with_resampling_n_example_points_100"] = 1.0 / seconds_per_env_step
    result["cpu_env_sync_vector_env"] = sync_cpu_curve([1, 4, 16, 64], args.quick, repeats)
    result["mujoco_rollout_2_threads"] = rollout_curve(
        sizes[: sizes.index(4_096) + 1] if 4_096 in sizes else sizes, args.quick, repeats
    )
    result["machine"]["load_1min_after"] = _load()
    _output.write_json(args.out, result)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
