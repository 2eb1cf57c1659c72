"""When the task changes within an episode: how fast online coefficients follow, how well their uncertainty is
calibrated, and what following costs (issue 32, item 3).

Usage:
    python -m benchmarks.nonstationary [--quick] [--envs pendulum cheetah] [--out PATH]
    python -m benchmarks.nonstationary --speed-only [--repeats 9]   # the speed figure alone

Each episode runs ``before`` steps of one task, then the environment's ``task_change_every`` option draws a
new one, and ``after`` more steps follow; the actions are uniform random, the same for every estimator. Its
stationary twin has the new task from the reset (same seed, same actions, no change): the level the
estimator would be at, at that step, had the task never changed. The estimators, all on the shipped
pretrained encoder:

- ``FunctionEncodingWrapper(source="online", forgetting=β, uncertainty=True)``, re-solving after every step
  (``update_every=1, sample_every=1``): β = 1 is today's full stream, β < 1 recursive least squares with
  forgetting; and two at the wrapper's default cadence (a sample every 5th step after 100, a solve every
  25 samples);
- a sliding window: the batch least-squares solve on the last W transitions.

Reported against the steps since the change (s new-task transitions seen), as means over episodes:

- held-out MSE of the dynamics: the coefficients' prediction of Δobs on 500 example transitions of the new
  task (the env's own example distribution), and its ratio to the stationary twin's at the same step;
  recovery is the first s from which the ratio stays ≤ 1.2;
- one-step MSE: the error predicting each next transition before it is seen (what an agent meets), in
  5-step means, against the twin's likewise;
- coefficient error ‖c − c*‖/‖c*‖ against the batch least-squares solve c* of 2,000 example transitions
  of the new task, and the coverage of the 90 % intervals c ± 1.645·``standard_errors`` of c*'s entries
  (in the twin: the stationary coverage), with the factor the standard errors would need for 90 %;

and the online wrapper's speed (full episodes per second, side by side with the bare env, by the wall clock
and by process CPU time, which leaves out the time other processes held a shared machine's cores). Writes
``benchmarks/results/nonstationary.json`` and ``nonstationary.png``; ``--speed-only`` measures the speed
alone (minutes, not the study's quarter of an hour) into ``nonstationary_speed.json``.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import fe_envs  # noqa: F401  (registers the ids)
from benchmarks import _output, _timing
from benchmarks.wrapper_overhead import DEFAULT_ONLINE
from fe_envs.encoder import FunctionEncoder
from fe_envs.wrappers import FunctionEncodingWrapper
from fe_envs.wrappers.pretrained import load_pretrained

Z90 = 1.6448536269514722  # the standard normal's 95th percentile: a two-sided 90 % interval
RECOVERY_RATIO = 1.2
GOALS = {
    "recovery_steps": 50,
    "recovery_ratio": RECOVERY_RATIO,
    "coverage_90": (0.85, 0.95),
    "online_speed_ratio": 0.7,
}
EVERY_STEP = {"update_every": 1, "sample_every": 1, "dense_steps": 0}
# name -> wrapper options (forgetting, cadence); the sliding windows are solved here, not by the wrapper.
STREAMS: dict[str, dict[str, Any]] = {
    "full stream (β=1)": {"forgetting": 1.0, **EVERY_STEP},
    **{f"β={b}": {"forgetting": b, **EVERY_STEP} for b in (0.99, 0.97, 0.95, 0.9)},
    "full stream, default cadence": {"forgetting": 1.0, **DEFAULT_ONLINE},
    "β=0.9, default cadence": {"forgetting": 0.9, **DEFAULT_ONLINE},
}
GRID = (0, 1, 2, 3, 4, 5, 6, 8, 10, 12, 15, 20, 25, 30, 35, 40, 45, 50, 60, 70, 80, 90, 100, 125, 150)
GRID += (175, 200, 250, 300)
N_FIT, N_EVAL = 2000, 500


@dataclass(frozen=True)
class Setting:
    """One environment's study: steps before and after the change (after <= before: one change an
    episode), episodes, sliding windows, and the episode length of the speed measurement."""

    env_id: str
    before: int
    after: int
    episodes: int
    windows: tuple[int, ...]
    speed_episode_steps: int


SETTINGS = {
    "pendulum": Setting("fe/PendulumHiP-v0", 300, 300, 30, (25, 50), 200),
    "cheetah": Setting("fe/HalfCheetahHiP-v0", 200, 200, 10, (25, 50), 1000),
}
QUICK = {
    "pendulum": Setting("fe/PendulumHiP-v0", 45, 30, 2, (10, 20), 50),
    "cheetah": Setting("fe/HalfCheetahHiP-v0", 45, 20, 1, (10, 20), 50),
}


def make_env(setting: Setting, changing: bool) -> gym.Env:
    """The env of the changing episodes (one change: before step ``before`` + 1), or the stationary one."""
    changes = {"task_change_every": setting.before} if changing else {}
    return gym.make(
        setting.env_id, n_example_points=0, max_episode_steps=setting.before + setting.after, **changes
    )


def trace(
    setting: Setting,
    wrappers: dict[str, gym.Env],
    encoder: FunctionEncoder,
    actions: np.ndarray,
    seed: int,
    options: dict[str, Any] | None,
) -> dict[str, Any] | None:
    """One episode through every wrapper (the same seeded env, the same actions: one trajectory): their
    coefficients and standard errors after every step, the transitions, the windows' solves, and the task
    after the change. None if the simulation diverged."""
    n_steps = len(actions)
    shape = (n_steps + 1, *encoder.coefficient_shape)
    coefficients = {name: np.empty(shape) for name in wrappers}
    errors = {name: np.full(shape, np.nan) for name in wrappers}
    for name, env in wrappers.items():
        _, info = env.reset(seed=seed, options=options)
        coefficients[name][0] = info["coefficients"]
    xs, ys = [], []
    for t, action in enumerate(actions, start=1):
        samples = []
        for name, env in wrappers.items():
            _, _, _, truncated, info = env.step(action)
            if info.get("unstable") or (truncated and t < n_steps):
                return None
            coefficients[name][t] = info["coefficients"]
            if "coefficient_standard_errors" in info:
                errors[name][t] = info["coefficient_standard_errors"]
            samples.append(info["function_sample"]["y"])
        assert all(np.array_equal(samples[0], y) for y in samples[1:])
        assert ("task_change" in info) is (options is None and t == setting.before + 1)
        xs.append(info["function_sample"]["x"])
        ys.append(info["function_sample"]["y"])
    xs, ys = np.array(xs), np.array(ys)
    for w in setting.windows:
        # The window's solve after step t uses transitions t - w + 1 .. t (t >= w; earlier steps unused).
        windows_x = np.lib.stride_tricks.sliding_window_view(xs, w, axis=0).transpose(0, 2, 1)
        windows_y = np.lib.stride_tricks.sliding_window_view(ys, w, axis=0).transpose(0, 2, 1)
        solved = np.full(shape, np.nan)
        solved[w:] = encoder.compute_coefficients(
            np.ascontiguousarray(windows_x), np.ascontiguousarray(windows_y)
        )
        coefficients[f"window W={w}"] = solved
    task = next(iter(wrappers.values())).unwrapped.hidden_params.copy()
    return {"coefficients": coefficients, "errors": errors, "xs": xs, "ys": ys, "task": task}


def run_episode(
    setting: Setting, wrappers: dict[str, dict[str, gym.Env]], encoder: FunctionEncoder, seed: int
) -> dict[str, Any] | None:
    """An episode whose task changes, and the stationary one: the same seed and actions, the new task in
    force from the reset. With the reference of the new task: its batch solve and held-out points."""
    space = wrappers["changing"][next(iter(STREAMS))].action_space
    n_steps = setting.before + setting.after
    rng = np.random.default_rng(seed)
    actions = rng.uniform(space.low, space.high, (n_steps, *space.shape)).astype(np.float32)
    changing = trace(setting, wrappers["changing"], encoder, actions, seed, None)
    if changing is None:
        return None
    stationary = trace(
        setting, wrappers["stationary"], encoder, actions, seed, {"hidden_params": changing["task"]}
    )
    if stationary is None:
        return None
    base = wrappers["stationary"][next(iter(STREAMS))].unwrapped
    fit = base.example_transitions(N_FIT, rng)
    reference = {
        "c": encoder.compute_coefficients(fit["x"], fit["y"]),
        "eval": base.example_transitions(N_EVAL, rng),
    }
    return {"changing": changing, "stationary": stationary, "reference": reference}


def episode_metrics(setting: Setting, encoder: FunctionEncoder, episode: dict[str, Any]) -> dict[str, Any]:
    """Per estimator and run (changing, stationary): held-out MSE, coefficient error and the z-scores of
    the batch solve at the grid steps after the change, and the one-step MSE of every step after it."""
    steps = [setting.before + s for s in GRID if s <= setting.after]
    reference = episode["reference"]
    evaluation = reference["eval"]
    x = np.ascontiguousarray(np.broadcast_to(evaluation["x"], (len(steps), *evaluation["x"].shape)))
    out: dict[str, Any] = {}
    for run in ("changing", "stationary"):
        result = episode[run]
        for name, c in result["coefficients"].items():
            cs = c[steps]
            predicted = encoder.predict(x, cs.astype(np.float32))
            difference = (cs - reference["c"]).reshape(len(steps), -1)
            errors = result["errors"].get(name)
            # One step ahead: transition t predicted by the coefficients after step t - 1.
            after = slice(setting.before, None)
            prediction = encoder.predict(result["xs"][after][:, None], c[:-1][after].astype(np.float32))
            out.setdefault(name, {})[run] = {
                "mse": np.mean((predicted - evaluation["y"]) ** 2, axis=(1, 2)),
                "coefficient_error": np.linalg.norm(difference, axis=1) / np.linalg.norm(reference["c"]),
                "z": None if errors is None else np.abs(difference) / errors[steps].reshape(len(steps), -1),
                "one_step": np.mean((prediction[:, 0] - result["ys"][after]) ** 2, axis=1),
            }
    return out


def summarise(setting: Setting, per_episode: list[dict[str, Any]]) -> dict[str, Any]:
    """Means over episodes, the ratios to the stationary run, recovery steps and coverage."""
    grid = [s for s in GRID if s <= setting.after]
    summary: dict[str, Any] = {}
    for name in per_episode[0]:

        def mean(run: str, key: str, rows: list = per_episode, name: str = name) -> np.ndarray:
            return np.mean([episode[name][run][key] for episode in rows], axis=0)

        mse, still = mean("changing", "mse"), mean("stationary", "mse")
        # 5-step means of the one-step error (a single transition's error is noisy): steps s = 1-5, 6-10...
        bins = setting.after // 5
        one_step = mean("changing", "one_step")[: 5 * bins].reshape(bins, 5).mean(axis=1)
        one_step_still = mean("stationary", "one_step")[: 5 * bins].reshape(bins, 5).mean(axis=1)
        entry: dict[str, Any] = {
            "held_out_mse": {
                "after_change": mse.tolist(),
                "stationary": still.tolist(),
                "ratio": (mse / still).tolist(),
                "recovery_steps": recovery(grid, mse / still),
            },
            "one_step_mse": {
                "after_change_5_step_means": one_step.tolist(),
                "stationary_5_step_means": one_step_still.tolist(),
                "recovery_steps": recovery(list(range(5, 5 * bins + 1, 5)), one_step / one_step_still),
            },
            "coefficient_error": {
                "after_change": mean("changing", "coefficient_error").tolist(),
                "stationary": mean("stationary", "coefficient_error").tolist(),
            },
        }
        if per_episode[0][name]["changing"]["z"] is not None:
            z_changing = np.stack([episode[name]["changing"]["z"] for episode in per_episode])  # (e, s, k)
            z_still = np.stack([episode[name]["stationary"]["z"] for episode in per_episode])
            late = np.array(grid) >= GOALS["recovery_steps"]
            entry["coverage_90"] = {
                "stationary": float(np.mean(z_still <= Z90)),
                "after_change": np.mean(z_changing <= Z90, axis=(0, 2)).tolist(),
                f"from_{GOALS['recovery_steps']}_steps_after": (
                    float(np.mean(z_changing[:, late] <= Z90)) if late.any() else None
                ),
                # What the standard errors would need to be multiplied by for 90 % in the stationary run.
                "scale_for_90_stationary": float(np.quantile(z_still, 0.9) / Z90),
            }
        summary[name] = entry
    return {"steps_since_change": grid, "estimators": summary}


def recovery(steps: list[int], ratio: np.ndarray) -> int | None:
    """The first step from which the ratio stays within RECOVERY_RATIO (None if it does not by the end)."""
    above = [s for s, r in zip(steps, ratio, strict=True) if r > RECOVERY_RATIO]
    if not above:
        return steps[0]
    later = [s for s in steps if s > above[-1]]
    return later[0] if later else None


def speed(
    setting: Setting, encoder: FunctionEncoder, repeats: int, control_rls: bool = False
) -> dict[str, Any]:
    """Full episodes per second: the bare env and the online wrapper at its default cadence, side by side
    (with ``control_rls``, also the wrapper as the control study's RLS context configures it)."""

    def bare() -> gym.Env:
        return gym.make(
            setting.env_id, n_example_points=0, task_change_every=setting.speed_episode_steps // 2
        )

    candidates = {
        "bare": bare(),
        "online, full stream (today)": FunctionEncodingWrapper(bare(), encoder, source="online"),
        "online, β=0.95 + uncertainty": FunctionEncodingWrapper(
            bare(), encoder, source="online", forgetting=0.95, uncertainty=True
        ),
    }
    if control_rls:
        # What benchmarks.control's fe_online_rls context costs: a sample every step, a solve every 5.
        from benchmarks.control import RLS

        candidates["online, the control study's RLS (β=0.9, a solve every 5 steps)"] = (
            FunctionEncodingWrapper(bare(), encoder, source="online", **RLS)
        )
    actions = (
        np.random.default_rng(0)
        .uniform(
            candidates["bare"].action_space.low,
            candidates["bare"].action_space.high,
            (setting.speed_episode_steps, *candidates["bare"].action_space.shape),
        )
        .astype(np.float32)
    )

    def clocked(env: gym.Env, n: int = 2) -> tuple[float, float]:
        """(wall, process CPU) seconds of n episodes: CPU time leaves out the time others' processes
        held the cores, the steadier measure of what the wrapper costs on a shared machine."""

        def episodes() -> None:
            for _ in range(n):
                env.reset()
                for action in actions:
                    env.step(action)

        env.reset(seed=0)
        return _timing.clocks(episodes)

    n = 2
    times = _timing.interleaved(
        {name: lambda env=env: clocked(env, n) for name, env in candidates.items()},
        repeats,
        shuffle_seed=0,
    )
    out: dict[str, Any] = {"episode_steps": setting.speed_episode_steps}
    for clock, prefix in ((0, ""), (1, "cpu_")):
        rates = {name: [n / pair[clock] for pair in values] for name, values in times.items()}
        per_repeat = {
            name: [v / b for v, b in zip(values, rates["bare"], strict=True)]
            for name, values in rates.items()
            if name != "bare"
        }
        out[f"{prefix}episodes_per_second"] = {name: _timing.median(v) for name, v in rates.items()}
        out[f"{prefix}ratio_to_bare"] = {name: _timing.median(v) for name, v in per_repeat.items()}
        out[f"{prefix}ratio_to_bare_all_repeats"] = per_repeat
    return out


def study(setting: Setting, repeats: int) -> dict[str, Any]:
    encoder = load_pretrained(setting.env_id).eval()
    wrappers = {
        run: {
            name: FunctionEncodingWrapper(
                make_env(setting, run == "changing"), encoder, source="online", uncertainty=True, **options
            )
            for name, options in STREAMS.items()
        }
        for run in ("changing", "stationary")
    }
    per_episode, diverged = [], 0
    with torch.no_grad():
        for episode in range(setting.episodes):
            result = run_episode(setting, wrappers, encoder, seed=episode)
            if result is None:
                diverged += 1
                continue
            per_episode.append(episode_metrics(setting, encoder, result))
    return {
        "setting": asdict(setting),
        "episodes_used": len(per_episode),
        "episodes_diverged": diverged,
        "streams": STREAMS,
        **summarise(setting, per_episode),
        "speed": speed(setting, encoder, repeats),
    }


def plot(results: dict[str, Any], path: Path) -> None:
    plt = _output.pyplot()
    envs = [k for k in results if k.startswith("fe/")]
    fig, axes = plt.subplots(len(envs), 3, figsize=(15, 3.8 * len(envs)), squeeze=False)
    for row, env_id in enumerate(envs):
        result = results[env_id]
        steps = np.maximum(result["steps_since_change"], 0.5)  # s = 0 drawn at 0.5 on the log axis
        for name, entry in result["estimators"].items():
            style = "--" if "window" in name else (":" if "cadence" in name else "-")
            axes[row][0].plot(steps, entry["held_out_mse"]["ratio"], style, label=name)
            axes[row][1].plot(steps, entry["coefficient_error"]["after_change"], style, label=name)
            if "coverage_90" in entry:
                axes[row][2].plot(steps, entry["coverage_90"]["after_change"], style, label=name)
        axes[row][0].axhline(RECOVERY_RATIO, color="k", lw=0.8)
        axes[row][0].axvline(GOALS["recovery_steps"], color="k", lw=0.8)
        axes[row][0].set_yscale("log")
        axes[row][0].set_ylabel("held-out MSE / stationary level")
        axes[row][1].set_yscale("log")
        axes[row][1].set_ylabel("‖c − c*‖ / ‖c*‖ (batch solve)")
        axes[row][2].axhspan(*GOALS["coverage_90"], color="g", alpha=0.15)
        axes[row][2].set_ylabel("coverage of the 90 % intervals")
        for ax in axes[row]:
            ax.set_xscale("log")
            ax.set_xlabel("steps since the task change")
            ax.set_title(env_id, fontsize=9)
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    _output.save_figure(fig, path, dpi=100)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="seconds, for tests")
    parser.add_argument("--envs", nargs="+", choices=list(SETTINGS), default=list(SETTINGS))
    parser.add_argument("--out", help="default: benchmarks/results/nonstationary.json (or _speed.json)")
    parser.add_argument("--speed-only", action="store_true", help="only the speed, side by side")
    parser.add_argument("--repeats", type=int, help="speed rounds (default: 5, 2 with --quick)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    settings = QUICK if args.quick else SETTINGS
    repeats = args.repeats or (2 if args.quick else 5)
    if args.speed_only:
        speed_only(args, settings, repeats)
        return
    args.out = args.out or str(_output.RESULTS / "nonstationary.json")
    results: dict[str, Any] = {
        "machine": _output.machine(),
        "command": _output.command("benchmarks.nonstationary"),
        "quick": args.quick,
        "goals": GOALS,
    }
    for name in args.envs:
        setting = settings[name]
        results[setting.env_id] = study(setting, repeats=repeats)
        print(report(setting.env_id, results[setting.env_id]), flush=True)
    _output.write_json(args.out, results)
    plot(results, Path(args.out).with_suffix(".png"))
    print(f"wrote {args.out} and {Path(args.out).with_suffix('.png')}")


def speed_only(args: argparse.Namespace, settings: dict[str, Setting], repeats: int) -> None:
    """The speed measurement of ``study`` alone, with the control study's RLS context beside it."""
    out = args.out or str(_output.RESULTS / "nonstationary_speed.json")
    results: dict[str, Any] = {
        "machine": _output.machine(),
        "command": _output.command("benchmarks.nonstationary"),
        "quick": args.quick,
        "goal": GOALS["online_speed_ratio"],
        "load_average_before": list(os.getloadavg()),
    }
    for name in args.envs:
        setting = settings[name]
        encoder = load_pretrained(setting.env_id).eval()
        results[setting.env_id] = speed(setting, encoder, repeats, control_rls=True)
        for candidate, ratio in results[setting.env_id]["ratio_to_bare"].items():
            cpu = results[setting.env_id]["cpu_ratio_to_bare"][candidate]
            print(
                f"{setting.env_id} {candidate}: {ratio:.2f}x the bare env (CPU time: {cpu:.2f}x)", flush=True
            )
    results["load_average_after"] = list(os.getloadavg())
    _output.write_json(out, results)
    print(f"wrote {out}")


def report(env_id: str, result: dict[str, Any]) -> str:
    lines = [f"{env_id}: {result['episodes_used']} episodes ({result['episodes_diverged']} diverged)"]
    for name, entry in result["estimators"].items():
        mse, coverage = entry["held_out_mse"], entry.get("coverage_90", {})
        late = coverage.get(f"from_{GOALS['recovery_steps']}_steps_after")
        late = "n/a" if late is None else f"{late:.2f}"
        lines.append(
            f"  {name:30s} stationary MSE {mse['stationary'][-1]:.3g}, back within {RECOVERY_RATIO}x of it "
            f"after {mse['recovery_steps']} steps (one-step MSE: {entry['one_step_mse']['recovery_steps']})"
            + (f"; 90 % coverage {coverage['stationary']:.2f}, {late} after" if coverage else "")
        )
    for name, ratio in result["speed"]["ratio_to_bare"].items():
        lines.append(f"  speed {name}: {ratio:.2f}x the bare env")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
