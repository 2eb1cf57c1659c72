"""Zero-shot goal-reaching Ms. Pac-Man: DQN with no context, the true goal (oracle) and the function encoding.

Usage:
    python -m benchmarks.pacman [--scale tiny|cpu|paper] [--seeds N] [--jobs 2]
                                [--out-dir benchmarks/results] [--work-dir DIR] [--replot RESULT.json]

Runs ``agents/dqn.py`` on fe/MsPacmanGoal-v0 with the paper's DQN settings (lr 5e-4, γ 0.9, Polyak 0.95,
batch 128, Boltzmann exploration at temperature 0.1: the agent's defaults plus ``--exploration
boltzmann``) once per variant and seed, as niced subprocesses with one torch thread, at most ``--jobs``
at a time:

- ``none``: no task information (``--head plain``; with no context ``psi`` is ``plain``).
- ``oracle``: the scaled true goal appended, the paper's value head (``--head psi``).
- ``fe_plain``: the function encoding of the goal reward, Q-values from the concatenation.
- ``fe_psi``: the same encoding with the paper's head Q(s, a, c) = Σ_k ψ_{a,k}(s, c) c̃_k.

Observations are the RAM at ``--scale tiny`` and ``cpu`` and 4 × 84 × 84 frames at ``--scale paper``
(Nature CNN, a 50,000-transition buffer; on pixels every context, the oracle's included, goes beside
the frames in a Dict observation). The agent evaluates its greedy policy every ``eval_every``
steps on the training goals (``train``) and the held-out goals (``test``); this script reads the final
evaluation (success rate, final Chebyshev distance in pixels, return) and the curves from its JSON
summary. The agent has no hindsight relabelling, which the paper's 0.92 rests on (docs/agents.md).

Outputs, in ``--out-dir``: pacman.json, pacman.png (success rate and final distance against steps,
median over seeds with the min–max range shaded, one column per split) and pacman.md (the table, the
command, the paper's numbers). File names get ``_<scale>`` except at ``--scale cpu``. The runs' logs go
to ``--work-dir`` (default: a temporary folder, deleted at the end).

JSON keys (pacman.json): as tag.json (see benchmarks.tag), with metrics success_rate, final_distance
and return per split, and no ``reference``.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from benchmarks._agent_runs import (
    collect_variant,
    finish,
    main_arguments,
    run_agents,
    shell_line,
    work_folder,
)
from benchmarks._output import command, machine, write_json, write_text
from benchmarks._report import plot_curves, results_table

PACMAN_AGENT = ["agents/dqn.py", "--env-id", "fe/MsPacmanGoal-v0", "--exploration", "boltzmann"]
PIXELS = ["--obs-type", "pixels", "--buffer-size", "50000", "--hidden-size", "512", "--n-layers", "1"]

# name: (label, the variant's own flags)
PACMAN_VARIANTS: dict[str, tuple[str, list[str]]] = {
    "none": ("DQN (no context)", ["--context", "none", "--head", "plain"]),
    "oracle": ("DQN + true goal, ψ head", ["--context", "oracle", "--head", "psi"]),
    "fe_plain": ("DQN + FE, plain head", ["--context", "fe", "--head", "plain", "--n-example-points", "400"]),
    "fe_psi": ("DQN + FE, ψ head", ["--context", "fe", "--head", "psi", "--n-example-points", "400"]),
}


@dataclass(frozen=True)
class Scale:
    obs_type: str
    """ram or pixels"""
    total_timesteps: int
    """environment steps per run"""
    learning_starts: int
    """uniform random actions before the first gradient step"""
    eval_every: int
    """evaluate every so many environment steps"""
    eval_episodes: int
    """episodes per split and evaluation (one per evaluation env)"""
    seeds: int
    """default number of seeds"""
    max_episode_steps: int | None = None
    """override of the 50-step limit (tiny only)"""
    buffer_size: int | None = None
    """override of the replay buffer size (tiny only)"""


SCALES = {
    "tiny": Scale("ram", 300, 100, 150, 2, 1, max_episode_steps=10, buffer_size=1_000),
    "cpu": Scale("ram", 20_000, 2_000, 4_000, 10, 3),
    "paper": Scale("pixels", 250_000, 5_000, 10_000, 10, 5),
}

PACMAN_PAPER = {
    "steps": 250_000,
    "seeds": 5,
    "success_rate": {"DQN+FE": 0.92, "DQN+Trans": 0.89, "FB": 0.73, "DQN+HER": 0.62, "FE ablation": 0.28},
    "final_distance_px": {"DQN+FE": 8, "DQN+HER": 27},
    "note": "pixels, every sample relabelled with 40 random goals (read from the paper's figure)",
}

METRICS = {"success_rate": ("success", 2), "final_distance": ("distance (px)", 1), "return": ("return", 1)}


def agent_command(scale: Scale) -> list[str]:
    cmd = PACMAN_AGENT + (PIXELS if scale.obs_type == "pixels" else ["--obs-type", "ram"])
    cmd += ["--total-timesteps", str(scale.total_timesteps), "--learning-starts", str(scale.learning_starts),
            "--eval-every", str(scale.eval_every), "--eval-episodes", str(scale.eval_episodes)]  # fmt: skip
    if scale.max_episode_steps is not None:
        cmd += ["--max-episode-steps", str(scale.max_episode_steps)]
    if scale.buffer_size is not None:
        cmd += ["--buffer-size", str(scale.buffer_size)]
    return cmd


def write_figure_and_table(payload: dict, out_dir: Path, suffix: str) -> None:
    plot_curves(
        payload["variants"],
        ["train", "test"],
        {"success_rate": "success rate", "final_distance": "final distance (px)"},
        f"fe/MsPacmanGoal-v0 ({payload['scale']['obs_type']}), DQN, {len(payload['seeds'])} seeds "
        "(median, min–max)",
        out_dir / f"pacman{suffix}.png",
    )
    write_text(out_dir / f"pacman{suffix}.md", markdown(payload, suffix))


def main() -> None:
    args = main_arguments(__doc__.splitlines()[0], list(SCALES)).parse_args()
    if args.replot:
        payload = json.loads(Path(args.replot).read_text())
        scale_name = payload["meta"]["scale"]
        write_figure_and_table(payload, Path(args.out_dir), "" if scale_name == "cpu" else f"_{scale_name}")
        return
    scale = SCALES[args.scale]
    seeds = list(range(1, (args.seeds or scale.seeds) + 1))
    suffix = "" if args.scale == "cpu" else f"_{args.scale}"
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    work_dir, temporary = work_folder(args.work_dir)
    cmd = agent_command(scale)

    load_start = os.getloadavg()
    start = time.time()
    summaries = run_agents(
        [(n, s, cmd + extra) for s in seeds for n, (_, extra) in PACMAN_VARIANTS.items()], work_dir, args.jobs
    )
    wall = time.time() - start

    splits = ["train", "test"]
    variants = {
        name: collect_variant(summaries[name], splits, list(METRICS), label, extra)
        for name, (label, extra) in PACMAN_VARIANTS.items()
    }
    payload = {
        "meta": {
            **machine(),
            "scale": args.scale,
            "jobs": args.jobs,
            "command": command("benchmarks.pacman"),
            "wall_s": wall,
            "load_average_start": load_start,
            "load_average_end": os.getloadavg(),
        },
        "scale": asdict(scale),
        "seeds": seeds,
        "agent_command": shell_line(cmd),
        "variants": variants,
        "paper": PACMAN_PAPER,
    }
    write_json(str(out_dir / f"pacman{suffix}.json"), payload)
    write_figure_and_table(payload, out_dir, suffix)
    finish(work_dir, temporary)
    print(f"wrote {out_dir / f'pacman{suffix}.json'} ({wall:.0f} s)")


def markdown(payload: dict, suffix: str) -> str:
    variants, meta, scale = payload["variants"], payload["meta"], payload["scale"]
    steps = variants["fe_psi"]["steps"]
    sps = [s for v in variants.values() for s in v["sps"]]

    def med(name: str, split: str, metric: str) -> float:
        return variants[name]["final"][split][f"{metric}_summary"]["median"]

    ours = "; ".join(
        f"{variants[n]['label']} {med(n, 'train', 'success_rate'):.2f} / {med(n, 'test', 'success_rate'):.2f}"
        f" ({med(n, 'train', 'final_distance'):.0f} / {med(n, 'test', 'final_distance'):.0f} px)"
        for n in variants
    )
    observations = (
        "RAM bytes (128) instead of the paper's stacked frames"
        if scale["obs_type"] == "ram"
        else "stacked frames, as in the paper"
    )
    return f"""# Zero-shot goal-reaching Ms. Pac-Man: DQN with and without the function encoding

fe/MsPacmanGoal-v0 ({scale["obs_type"]} observations; a goal position resampled every episode, success =
Chebyshev distance ≤ 6 px at the episode's end, ≤ 50 steps), DQN with the paper's settings,
{len(payload["seeds"])} seeds ({", ".join(map(str, payload["seeds"]))}), {steps:,} environment steps per run.
Final evaluation: greedy actions, {scale["eval_episodes"]} episodes per split, on the 108 training goals
(`train`) and the 36 held-out goals (`test`). Cells: median [min, max] over seeds.

{results_table(variants, ["train", "test"], METRICS)}

![success rate and final distance against steps](pacman{suffix}.png)

Every run:

```bash
{payload["agent_command"]} --seed S --context none|oracle|fe --head plain|psi   # fe: --n-example-points 400
```

produced by `{meta["command"]}` in {meta["wall_s"] / 60:.1f} min on a shared {meta["cpu_count"]}-core CPU \
machine ({meta.get("cpu", "unknown CPU")}), {meta["jobs"]} run(s) at a time, `nice 10`, one torch \
thread each; load average {meta["load_average_start"][0]:.1f} at the start, \
{meta["load_average_end"][0]:.1f} at the end; \
{min(sps):.0f}–{max(sps):.0f} steps/s per run. `--learning-starts {scale["learning_starts"]}` (uniform \
random actions before the first update) is the only setting changed from the agent's defaults besides the \
budget and the evaluation schedule.

## Against the paper

The paper (pixels, 250,000 steps, 5 seeds, every sample relabelled with 40 random goals): success DQN+FE
0.92, DQN+transformer 0.89, FB 0.73, DQN+HER 0.62, its FE ablation 0.28; final distance about 8 px for
DQN+FE and 27 px for HER. Here, success `train` / `test` (final distance): {ours}.

This is a **small** budget and the comparison is not like for like:

- **Budget.** {steps / 250_000:.1%} of the paper's steps and {len(payload["seeds"])} seeds instead of 5;
  at 50,000 steps (docs/agents.md, one seed) every variant's final success rate was 0. With
  {scale["eval_episodes"]} evaluation episodes per split, a success rate of
  {1 / scale["eval_episodes"]:.2f} is one episode: the success column cannot separate the variants here,
  the final distance says a little more.
- **No relabelling.** The paper relabels every sampled transition with 40 random goals, which turns each
  step into 40 goal-reaching examples; this agent learns only from the goal of the episode it is in,
  about one goal per 50 steps. It is the largest difference from the paper's setup, and likely the
  main reason for the gap to 0.92 (untested here: the agent has no relabelling).
- **Observations.** {observations}.
"""


if __name__ == "__main__":
    main()
