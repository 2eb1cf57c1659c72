"""Steps per second of fe/MsPacmanGoal-v0 against ALE's Ms. Pac-Man with the same preprocessing, and the
cost of v2's 12-frame agent step against v1's 4-frame one.

Pairs, measured in the same process in alternating episodes so that machine drift hits both:

- ``pixels``: ``fe/MsPacmanGoal-v0`` (obs_type="pixels") against ``ALE/MsPacman-v5`` with
  ``frameskip=1`` + ``AtariPreprocessing`` (84 x 84 grayscale, frame_skip=4, no-op reset off,
  life loss terminal) + ``FrameStackObservation(4)``.
- ``ram``: ``fe/MsPacmanGoal-v0`` (obs_type="ram") against ``ALE/MsPacman-v5`` with
  ``obs_type="ram"`` and ALE's built-in ``frameskip=4`` (no screen is read, nothing to pool).

Both sides play episodes of at most 50 timed steps with the same seeded random actions among the
five shared ones. Only ``step`` calls are timed, in the same phase of the game: after each reset the
baseline first plays the 66 intro steps untimed (intro frames are cheaper to emulate than play, and
the environment under test skips the intro at reset). Resets are timed separately. The goal is a
step-rate ratio of at least 0.9.

``v2_vs_v1``: ``fe/MsPacmanGoal-v2`` against ``fe/MsPacmanGoal-v1`` (both without example data, so
that only the step is compared), per observation type, in alternating episodes of the same actions:
milliseconds per agent step (wall and CPU time), their ratio (median over episode pairs), and the CPU
seconds 250,000 agent steps take in one env (the study's budget per seed).

Usage::

    python -m benchmarks.env_speed_pacman --out benchmarks/results/env_speed_pacman.json
"""

from __future__ import annotations

import argparse
import functools
import json
import statistics
import time
from pathlib import Path

import ale_py
import gymnasium as gym
import numpy as np
from gymnasium.wrappers import AtariPreprocessing, FrameStackObservation

import fe_envs
from benchmarks import _output, _timing
from fe_envs.envs.pacman_emulator import FRAME_SKIP, INTRO_FRAMES

gym.register_envs(ale_py)
gym.register_envs(fe_envs)

DEFAULT_OUT = _output.RESULTS / "env_speed_pacman.json"
EPISODE_STEPS = 50
INTRO_STEPS = INTRO_FRAMES // FRAME_SKIP
STUDY_STEPS = 250_000  # agent steps per seed in the Pac-Man study
VERSION_GOAL = (150.0, 158.0)  # one goal for both versions (their goal sets differ), a far corner


def make_fe(obs_type: str) -> gym.Env:
    """The environment under test."""
    return gym.make("fe/MsPacmanGoal-v0", obs_type=obs_type)


def make_baseline(obs_type: str) -> gym.Env:
    """ALE's Ms. Pac-Man with the preprocessing that matches ``obs_type`` (see the module doc)."""
    if obs_type == "pixels":
        env = gym.make("ALE/MsPacman-v5", frameskip=1)
        env = AtariPreprocessing(env, noop_max=0, frame_skip=4, screen_size=84, terminal_on_life_loss=True)
        return FrameStackObservation(env, 4)
    return gym.make("ALE/MsPacman-v5", obs_type="ram", frameskip=4)


def time_episode(env: gym.Env, actions: list[int], intro_steps: int) -> tuple[float, int, float]:
    """Resets ``env`` and plays one episode of at most ``EPISODE_STEPS`` timed steps.

    Args:
        env: the environment.
        actions: the actions to play, in order.
        intro_steps: untimed no-op steps after the reset (the baseline's intro).

    Returns:
        ``(seconds spent in step calls, steps, seconds spent in the reset)``.
    """
    reset_s = _timing.seconds(env.reset)
    for _ in range(intro_steps):
        env.step(0)
    step_s, steps = 0.0, 0
    for action in actions[:EPISODE_STEPS]:
        (_, _, terminated, truncated, _), seconds = _timing.timed(functools.partial(env.step, action))
        step_s += seconds
        steps += 1
        if terminated or truncated:
            break
    return step_s, steps, reset_s


def compare(obs_type: str, duration_s: float, actions: np.ndarray) -> dict[str, float]:
    """Step rates and reset times of both sides, and the median ratio over episode pairs.

    The two sides play alternate episodes with the same actions, and each pair gives a ratio: the
    load of other processes drifts little within a pair, and the median discards pairs hit by a
    burst.
    """
    fe, baseline = make_fe(obs_type), make_baseline(obs_type)
    fe.reset(seed=0)
    baseline.reset(seed=0)
    totals = {"fe": [0.0, 0, 0.0], "baseline": [0.0, 0, 0.0]}
    ratios, best = [], {"fe": 0.0, "baseline": 0.0}
    episode = 0
    while totals["fe"][0] + totals["baseline"][0] < duration_s:
        chunk = [int(a) for a in np.roll(actions, -episode * EPISODE_STEPS)[:EPISODE_STEPS]]
        rates = {}
        for name, env, intro in [("fe", fe, 0), ("baseline", baseline, INTRO_STEPS)]:
            step_s, steps, reset_s = time_episode(env, chunk, intro)
            for i, value in enumerate((step_s, steps, reset_s)):
                totals[name][i] += value
            rates[name] = steps / step_s
            best[name] = max(best[name], rates[name])
        ratios.append(rates["fe"] / rates["baseline"])
        episode += 1
    fe.close()
    baseline.close()
    return {
        "fe_steps_per_s": round(totals["fe"][1] / totals["fe"][0], 1),
        "baseline_steps_per_s": round(totals["baseline"][1] / totals["baseline"][0], 1),
        "ratio": round(statistics.median(ratios), 3),
        "ratio_p10": round(float(np.percentile(ratios, 10)), 3),
        "ratio_p90": round(float(np.percentile(ratios, 90)), 3),
        "ratio_best": round(best["fe"] / best["baseline"], 3),
        "episode_pairs": episode,
        "fe_reset_ms": round(1e3 * totals["fe"][2] / episode, 3),
        "baseline_reset_ms": round(1e3 * totals["baseline"][2] / episode, 3),
    }


def version_episode(env: gym.Env, actions: list[int]) -> tuple[float, float, int]:
    """Resets ``env`` and plays one episode of at most ``EPISODE_STEPS`` steps of ``actions``.

    Returns:
        ``(wall seconds, CPU seconds of this process, steps)`` of the step calls alone.
    """
    env.reset(options={"goal": VERSION_GOAL})
    wall = cpu = 0.0
    steps = 0
    for action in actions[:EPISODE_STEPS]:
        w0, c0 = time.perf_counter(), time.process_time()
        _, _, terminated, truncated, _ = env.step(action)
        wall += time.perf_counter() - w0
        cpu += time.process_time() - c0
        steps += 1
        if terminated or truncated:
            break
    return wall, cpu, steps


def compare_versions(obs_type: str, duration_s: float, actions: np.ndarray) -> dict[str, float]:
    """Milliseconds per agent step of v2 and v1 in alternating episodes, and their median ratio.

    Both play the same actions from the same start with the same goal, so the difference is the
    emulation of 12 frames a step instead of 4 (and the two extra frames pushed in pixels). CPU time
    is reported beside wall time: on a shared machine it is what one free core would take, and the
    250k-step figures are computed from it.
    """
    envs = {
        version: gym.make(f"fe/MsPacmanGoal-{version}", obs_type=obs_type, n_example_points=0)
        for version in ("v1", "v2")
    }
    for env in envs.values():
        env.reset(seed=0)
    totals = {version: [0.0, 0.0, 0] for version in envs}
    ratios, episode = [], 0
    while sum(t[0] for t in totals.values()) < duration_s:
        chunk = [int(a) for a in np.roll(actions, -episode * EPISODE_STEPS)[:EPISODE_STEPS]]
        per_step = {}
        for version, env in envs.items():
            wall, cpu, steps = version_episode(env, chunk)
            for i, value in enumerate((wall, cpu, steps)):
                totals[version][i] += value
            per_step[version] = wall / steps
        ratios.append(per_step["v2"] / per_step["v1"])
        episode += 1
    for env in envs.values():
        env.close()
    wall_ms = {version: 1e3 * wall / steps for version, (wall, _, steps) in totals.items()}
    cpu_ms = {version: 1e3 * cpu / steps for version, (_, cpu, steps) in totals.items()}
    return {
        "v1_ms_per_step": round(wall_ms["v1"], 4),
        "v2_ms_per_step": round(wall_ms["v2"], 4),
        "v1_cpu_ms_per_step": round(cpu_ms["v1"], 4),
        "v2_cpu_ms_per_step": round(cpu_ms["v2"], 4),
        "ratio": round(statistics.median(ratios), 3),
        "ratio_p10": round(float(np.percentile(ratios, 10)), 3),
        "ratio_p90": round(float(np.percentile(ratios, 90)), 3),
        "cpu_ratio": round(cpu_ms["v2"] / cpu_ms["v1"], 3),
        "episode_pairs": episode,
        "v1_cpu_s_per_250k_steps": round(STUDY_STEPS * cpu_ms["v1"] / 1e3, 1),
        "v2_cpu_s_per_250k_steps": round(STUDY_STEPS * cpu_ms["v2"] / 1e3, 1),
    }


def run(duration_s: float = 2.0) -> dict:
    """Measures both observation types, spending about ``duration_s`` seconds on each.

    Args:
        duration_s: seconds of timed steps per observation type, split evenly between the sides
            (resets and the baseline's intro come on top).

    Returns:
        ``{"pixels": {...}, "ram": {...}, "meta": {...}}``; each pair holds ``fe_steps_per_s``,
        ``baseline_steps_per_s`` (all timed steps), ``ratio`` (median over episode pairs) with
        its 10th and 90th percentiles, ``ratio_best`` (fastest episode against fastest episode,
        the least disturbed by other load) and ``fe_reset_ms``/``baseline_reset_ms``;
        ``"v2_vs_v1"`` holds :func:`compare_versions` per observation type.
    """
    actions = np.random.default_rng(0).integers(0, 5, size=4096)
    result: dict = {obs_type: compare(obs_type, duration_s, actions) for obs_type in ("pixels", "ram")}
    result["v2_vs_v1"] = {
        obs_type: compare_versions(obs_type, duration_s, actions) for obs_type in ("pixels", "ram")
    }
    result["meta"] = {
        **_output.machine(),
        "duration_s_per_obs_type": duration_s,
        "episode_steps": EPISODE_STEPS,
        "ale_py": ale_py.__version__,
    }
    return result


def main() -> None:
    """Run the benchmark and write its JSON result."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON output path")
    parser.add_argument("--duration", type=float, default=2.0, help="seconds per observation type")
    args = parser.parse_args()
    result = run(args.duration)
    _output.write_json(args.out, result)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
