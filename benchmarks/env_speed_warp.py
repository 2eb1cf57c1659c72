"""Speed of the MuJoCo Warp vector env of fe/HalfCheetahHiP against the number of worlds.

Usage:
    python -m benchmarks.env_speed_warp [--quick] [--device cpu]
        [--out benchmarks/results/env_speed_warp.json]
    python -m benchmarks.env_speed_warp --resampling [--quick] [--device cpu]
        [--out benchmarks/results/env_speed_warp_resampling.json]
    python -m benchmarks.env_speed_warp --gpu-check     # one command, < 10 minutes on one GPU

``--resampling`` measures only the new-task resets, side by side in one run, interleaved: today's host path
(an MjSpec compile per world; examples by ``mujoco.rollout`` or on the device) against
``tasks_on_device=True`` (one Warp kernel and ``set_const`` for the batch; examples on the device), per
world, at 64 and 1,024 worlds on a CPU (1,024 … 32,768 on a GPU), with the goal ratio (host / device, no
examples, 1,024 worlds: >= 20x) as the median of per-round ratios. ``--gpu-check`` is that on ``cuda``
plus the 1000-step-episode rate with resampling and 100 examples at 8k–32k worlds (goal >= 0.5 M
env-steps/s), written to ``benchmarks/results/env_speed_warp_gpu.json``.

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
EPISODE_WORLDS = (8_192, 32_768)  # --gpu-check's episode rates (the goal's 8k-32k worlds)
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


RESAMPLING_CONFIGS = {
    # name: (n_example_points, keyword arguments); "host" is today's path, "device" tasks_on_device=True.
    "host_n_example_points_0": (0, {}),
    "device_n_example_points_0": (0, {"tasks_on_device": True}),
    "host_n_example_points_100": (100, {}),
    "host_n_example_points_100_examples_on_device": (100, {"examples_on_device": True}),
    "device_n_example_points_100": (100, {"tasks_on_device": True}),
}


def resampling_side_by_side(device: str, sizes: list[int], repeats: int, configs: list[str]) -> list[dict]:
    """A reset of every world with new tasks, per world, each configuration once per round, interleaved."""
    rows = []
    for n in sizes:
        envs = {}
        for name in configs:
            points, kwargs = RESAMPLING_CONFIGS[name]
            envs[name] = HalfCheetahHiPWarpVectorEnv(n, device=device, n_example_points=points, **kwargs)
            envs[name].reset(seed=0)  # compiles and captures; not timed
        load_before = _load()
        seconds = _timing.interleaved(
            {name: functools.partial(_seconds, env.reset) for name, env in envs.items()}, repeats
        )
        row: dict = {"num_worlds": n, "repeats": repeats, "load_1min_before": load_before}
        for name, values in seconds.items():
            row[f"per_world_ms_{name}"] = 1e3 * _timing.median(values) / n
            row[f"reset_all_s_{name}"] = values
        for points in (0, 100):
            host, dev = f"host_n_example_points_{points}", f"device_n_example_points_{points}"
            if host in seconds and dev in seconds:
                # The median of per-round ratios, each pair measured back to back.
                row[f"speedup_host_over_device_n_example_points_{points}"] = _timing.paired_ratios(
                    {"host": seconds[host], "device": seconds[dev]}, "device"
                )["host"]
        row["load_1min_after"] = _load()
        rows.append(row)
        print({k: v for k, v in row.items() if not k.startswith("reset_all")}, flush=True)
        for env in envs.values():
            env.close()
    return rows


def episode_rate(device: str, n: int, steps: int, resets: int) -> dict:
    """env-steps/s of 1000-step episodes with resampling and 100 examples: steps and resets timed apart.

    One episode of n worlds costs 1000 steps plus one reset of every world (all reset together when
    their episodes are synchronous, as here), so the rate is n * 1000 / (1000 t_step + t_reset).
    """
    env = HalfCheetahHiPWarpVectorEnv(n, device=device, n_example_points=100, tasks_on_device=True)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (n, 6)).astype(np.float32)
    env.step(actions)  # captures the graph
    step_s = 1.0 / _env_steps_per_s(functools.partial(env.step, actions), 1, steps)
    reset_s = _timing.median([_seconds(env.reset) for _ in range(resets)])
    env.close()
    return {
        "num_worlds": n,
        "step_s": step_s,
        "reset_all_s": reset_s,
        "env_steps_per_s_without_resets": n / step_s,
        "env_steps_per_s_1000_step_episodes_resampling_100_examples": n
        * EPISODE_STEPS
        / (EPISODE_STEPS * step_s + reset_s),
    }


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
    parser.add_argument(
        "--device",
        default=None,
        help="Warp device: cpu, cuda, cuda:0, ... (default cpu; cuda with --gpu-check)",
    )
    parser.add_argument("--resampling", action="store_true", help="only the side-by-side new-task resets")
    parser.add_argument("--gpu-check", action="store_true", help="the GPU goals on cuda, one command")
    parser.add_argument("--out", default=None, help="the JSON to write (default: by mode, see above)")
    args = parser.parse_args()
    import mujoco_warp
    import warp as wp

    if args.resampling or args.gpu_check:
        resampling_main(args, wp, mujoco_warp)
        return
    args.out = args.out or str(_output.RESULTS / "env_speed_warp.json")
    args.device = args.device or "cpu"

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


def resampling_main(args: argparse.Namespace, wp, mujoco_warp) -> None:
    device = args.device or ("cuda" if args.gpu_check else "cpu")  # --gpu-check --device cpu: a dry run
    gpu = args.gpu_check  # the GPU's sizes and episode rates (on cuda unless --device says otherwise)
    if device.startswith("cuda") and not wp.is_cuda_available():
        raise SystemExit(f"--device {device}: Warp sees no CUDA device here")
    default = "env_speed_warp_gpu.json" if args.gpu_check else "env_speed_warp_resampling.json"
    out = args.out or str(_output.RESULTS / default)
    repeats = 2 if args.quick else 3
    result: dict = {
        "command": _output.command("benchmarks.env_speed_warp"),
        "machine": {
            **_output.machine(),
            "warp": wp.__version__,
            "mujoco_warp": mujoco_warp.__version__,
            "warp_device": str(wp.get_device(device)),
            "warp_device_name": wp.get_device(device).name,
            "load_1min_before": _load(),
        },
        "quick": args.quick,
        "device": device,
        "episode_steps": EPISODE_STEPS,
        "goal": "new tasks for 1,024 worlds (no examples) >= 20x faster per world than the host path",
    }
    if gpu:  # --quick: a smoke run of the same code at sizes a CPU finishes in minutes
        sizes, episode_worlds = ([64, 128], (64,)) if args.quick else ([1_024, 8_192, 32_768], EPISODE_WORLDS)
    else:
        sizes = [64] if args.quick else [64, 1_024]
    configs = list(RESAMPLING_CONFIGS)
    if gpu:  # the host path with host examples is the CPU's: 1,024 worlds of it is enough to compare
        result["resampling"] = resampling_side_by_side(device, sizes[:1], repeats, configs)
        result["resampling"] += resampling_side_by_side(
            device, sizes[1:], repeats, ["device_n_example_points_0", "device_n_example_points_100"]
        )
        result["episodes"] = [episode_rate(device, n, 5 if args.quick else 200, 2) for n in episode_worlds]
        result["gpu_goal"] = ">= 0.5 M env-steps/s at 8k-32k worlds, resampling and 100 examples per reset"
        result["mjx"] = "not measured by this command (MJX is not a dependency of fe-envs)"
    else:
        result["resampling"] = resampling_side_by_side(device, sizes, repeats, configs)
    at_goal = [row for row in result["resampling"] if row["num_worlds"] == 1_024]
    if at_goal:
        ratio = at_goal[0]["speedup_host_over_device_n_example_points_0"]
        result["goal_speedup_1024_worlds_no_examples"] = ratio
        result["goal_met"] = ratio >= 20.0
    result["machine"]["load_1min_after"] = _load()
    _output.write_json(out, result)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
