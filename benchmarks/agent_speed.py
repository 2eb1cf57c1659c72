"""Training speed: our PPO against Stable-Baselines3's at matched settings, on our cheetah and on stock v5.

Usage:
    python -m benchmarks.agent_speed [--steps 20480] [--rounds 3] [--out benchmarks/results/agent_speed.json]
                                     [--rows ours sb3 sb3_v5 ours_before] [--before REV]

Each run is its own process with one torch thread, started as a user would start it (``python
agents/ppo_continuous.py ...``, or SB3's ``PPO.learn`` in a fresh interpreter). A run's cost per step is
marginal: each configuration runs at ``steps`` and at ``2 * steps`` env steps, and the difference of the
two processes' CPU seconds, divided by ``steps``, is what one more step costs: start-up, imports and the
final evaluation cancel. The rounds interleave every configuration (the machine is shared), and the
result is the median over rounds; ratios are taken within a round. Settings are cleanrl's (and the
agent's) defaults: one env, 2,048-step rollouts, 10 epochs of 32 mini-batches, γ 0.99, GAE λ 0.95,
64 x 64 tanh networks, observation and reward normalisation.

Rows:
- ``ours``: agents/ppo_continuous.py on fe/HalfCheetahHiP-v0, ``--context none``;
- ``sb3``: SB3's PPO on fe/HalfCheetahHiP-v0 (through VecNormalize), the same settings;
- ``sb3_v5``: the same on HalfCheetah-v5, so the env's share of the cost is visible;
- ``ours_before``: agents/ppo_continuous.py as it was at git revision ``--before`` (written to a temporary
  folder and run with today's fe_envs), so that a speed-up of the agent is measured side by side.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import textwrap

import numpy as np

from benchmarks import _output

ENV_ID = "fe/HalfCheetahHiP-v0"

SB3_SCRIPT = textwrap.dedent(
    """
    import sys
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize
    import fe_envs

    env_id, steps = sys.argv[1], int(sys.argv[2])
    torch.set_num_threads(1)
    gym.register_envs(fe_envs)
    env = VecNormalize(make_vec_env(env_id, n_envs=1, seed=1), norm_obs=True, norm_reward=True, gamma=0.99)
    model = PPO(
        "MlpPolicy", env, n_steps=2048, batch_size=64, n_epochs=10, learning_rate=3e-4, gamma=0.99,
        gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5, seed=1, device="cpu",
        policy_kwargs={"net_arch": [64, 64], "activation_fn": torch.nn.Tanh},
    )
    model.learn(total_timesteps=steps)
    """
)


ROWS = ("ours", "sb3", "sb3_v5", "ours_before")


def agent_at(rev: str, folder: str) -> str:
    """agents/ppo_continuous.py as it was at git revision ``rev``, written into ``folder``."""
    done = subprocess.run(
        ["git", "show", f"{rev}:agents/ppo_continuous.py"], cwd=_output.ROOT, capture_output=True, text=True
    )
    if done.returncode != 0:
        raise SystemExit(
            f"--before {rev}: git cannot show agents/ppo_continuous.py there: {done.stderr.strip()}"
        )
    path = os.path.join(folder, "ppo_continuous.py")
    with open(path, "w") as file:
        file.write(done.stdout)
    return path


def command(name: str, steps: int, runs_dir: str, before: str | None = None) -> list[str]:
    """The process of configuration ``name`` at ``steps`` env steps (``before``: the old agent's path)."""
    if name in ("ours", "ours_before"):
        script = before if name == "ours_before" else "agents/ppo_continuous.py"
        return [
            sys.executable, script, "--env-id", ENV_ID, "--context", "none",
            "--total-timesteps", str(steps), "--eval-every", "0", "--eval-episodes", "1",
            "--torch-threads", "1", "--runs-dir", runs_dir,
        ]  # fmt: skip
    env_id = {"sb3": ENV_ID, "sb3_v5": "HalfCheetah-v5"}[name]
    return [sys.executable, "-c", SB3_SCRIPT, env_id, str(steps)]


def cpu_seconds(cmd: list[str]) -> float:
    """User + system CPU seconds of one process (and its children), which must exit 0."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    with tempfile.TemporaryFile("w+") as errors:  # a file, not a pipe: a full pipe would block the run
        process = subprocess.Popen(cmd, cwd=_output.ROOT, env=env, stdout=subprocess.DEVNULL, stderr=errors)
        _, status, usage = os.wait4(process.pid, 0)
        code = os.waitstatus_to_exitcode(status)
        if code != 0:
            errors.seek(0)
            raise RuntimeError(f"{' '.join(cmd[:3])} failed (exit {code}): {errors.read()[-2000:]}")
    return usage.ru_utime + usage.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_480, help="env steps of the short run (the long: 2x)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", default=str(_output.RESULTS / "agent_speed.json"))
    parser.add_argument("--rows", nargs="+", choices=ROWS, default=["ours", "sb3", "sb3_v5"])
    parser.add_argument(
        "--before",
        default="c2d18eeaea03f5d673d0d43ad6cc5c05fc89b01e",
        help="git revision of ours_before (default: the "
        "last commit before the rollout's bookkeeping was sped up)",
    )
    args = parser.parse_args()
    if args.steps < 2048 or args.rounds < 1:
        parser.error(
            f"expected --steps >= 2048 (one rollout) and --rounds >= 1; received {args.steps}, {args.rounds}"
        )
    names = list(dict.fromkeys(args.rows))
    per_step: dict[str, list[float]] = {name: [] for name in names}
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as runs_dir:
        before = agent_at(args.before, runs_dir) if "ours_before" in names else None
        for round_ in range(args.rounds):
            for name in rng.permutation(names):
                short = cpu_seconds(command(name, args.steps, runs_dir, before))
                long = cpu_seconds(command(name, 2 * args.steps, runs_dir, before))
                per_step[name].append((long - short) / args.steps)
                print(
                    f"round {round_ + 1}: {name} {1 / per_step[name][-1]:.0f} steps per CPU second",
                    flush=True,
                )
    pairs = {  # ratio name: (numerator's row, denominator's row), each a speed (> 1: the first is faster)
        "ours_over_sb3": ("ours", "sb3"),
        "sb3_fe_over_sb3_v5": ("sb3", "sb3_v5"),
        "ours_over_ours_before": ("ours", "ours_before"),
    }
    ratios = {
        ratio: [slow / fast for fast, slow in zip(per_step[a], per_step[b], strict=True)]
        for ratio, (a, b) in pairs.items()
        if a in per_step and b in per_step
    }
    payload = {
        "meta": {**_output.machine(), "command": _output.command("benchmarks.agent_speed")},
        "steps": args.steps,
        "rounds": args.rounds,
        "before": args.before if "ours_before" in names else None,
        "steps_per_cpu_second": {n: float(np.median([1 / c for c in v])) for n, v in per_step.items()},
        "cpu_seconds_per_step": per_step,
        "ratios": {name: {"median": float(np.median(v)), "rounds": v} for name, v in ratios.items()},
        "notes": (
            "speed ratios (> 1: faster): ours_over_sb3 is our PPO's steps per CPU second over SB3's on the "
            "same env; sb3_fe_over_sb3_v5 is SB3's on fe/HalfCheetahHiP-v0 over SB3's on HalfCheetah-v5 "
            "(the env's share); ours_over_ours_before is today's agent over the one at git revision `before`"
        ),
    }
    _output.write_json(args.out, payload)
    print({name: round(r["median"], 3) for name, r in payload["ratios"].items()}, f"-> {args.out}")


if __name__ == "__main__":
    main()
