"""Zero-shot tag: PPO with no context, the one-hot runner id (oracle) and the function encoding (fe).

Usage:
    python -m benchmarks.tag [--scale tiny|cpu|paper] [--seeds N] [--jobs 2] [--out-dir benchmarks/results]
                             [--work-dir DIR] [--replot RESULT.json]

Runs ``agents/ppo_continuous.py`` on fe/TagPO-v0 with the paper's hyperparameters (the tag command line of
docs/agents.md: lr 1e-4, γ 0.9, λ 0.95, vf 0.25, ent 0, 4×128 tanh, context again at the last hidden
layer, 10 envs × 200 steps, 4 minibatches, no normalisation, a constant learning rate and an unclipped
value loss) once per context and seed, as niced
subprocesses with one torch thread, at most ``--jobs`` at a time. Each run evaluates its greedy policy
(the Gaussian mean) every ``eval_every`` updates against the training runners (``train``) and the
held-out runners (``test``); the agent's JSON summary holds those evaluations, and this script reads
the final one and the curve from it. Only the number of steps, the evaluation schedule and the number
of seeds change with ``--scale``.

Outputs, in ``--out-dir``: tag.json, tag.png (evaluation return against steps, median over seeds with
the min–max range shaded, one panel per split) and tag.md (the table, the command, the paper's
numbers). File names get ``_<scale>`` except at ``--scale cpu``, so that only the default run writes
the canonical files. The runs' TensorBoard logs and summaries go to ``--work-dir`` (default: a
temporary folder, deleted at the end); a finished run found there with the same command line is reused.
``--replot`` redraws the figure and the table of a result file without running anything.

JSON keys (tag.json):
    meta: date, python, platform, cpu, cpu_count, numpy, gymnasium, torch, scale, jobs, command,
        wall_s, load_average_start, load_average_end
    scale: the budget used (see ``Scale``)
    seeds: the seeds
    agent_command: the agent's command line shared by every run (context and seed excepted)
    variants: {name: {label, args (the variant's own flags), steps, wall_time_s, sps (per seed),
        wall_time_summary, final: {split: {metric: per-seed list, <metric>_summary: {median, min, max}}},
        curve: {steps, <split>: {metric: seeds × steps}}}}
    reference: returns of hand-made taggers against the same league (fe_envs/assets/tag/README.md)
    paper: the paper's numbers, for comparison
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

TAG_AGENT = [
    "agents/ppo_continuous.py", "--env-id", "fe/TagPO-v0",
    "--num-envs", "10", "--num-steps", "200", "--num-minibatches", "4", "--learning-rate", "1e-4",
    "--gamma", "0.9", "--gae-lambda", "0.95", "--vf-coef", "0.25", "--ent-coef", "0",
    "--hidden-size", "128", "--n-layers", "4", "--context-skip", "--no-norm-obs", "--no-norm-reward",
    "--no-anneal-lr", "--no-clip-vloss",
]  # fmt: skip

# name: (label, the variant's own flags)
TAG_VARIANTS: dict[str, tuple[str, list[str]]] = {
    "none": ("PPO (no context)", ["--context", "none"]),
    "oracle": ("PPO + one-hot runner id", ["--context", "oracle"]),
    "fe": ("PPO + FE", ["--context", "fe", "--n-example-points", "200"]),
}


@dataclass(frozen=True)
class Scale:
    total_timesteps: int
    """environment steps per run"""
    eval_every: int
    """evaluate every so many PPO updates (of 2000 steps)"""
    eval_episodes: int
    """episodes per split and evaluation (one per evaluation env)"""
    seeds: int
    """default number of seeds"""


SCALES = {
    "tiny": Scale(total_timesteps=2_000, eval_every=1, eval_episodes=2, seeds=2),
    "cpu": Scale(total_timesteps=100_000, eval_every=5, eval_episodes=10, seeds=3),
    "paper": Scale(total_timesteps=1_000_000, eval_every=25, eval_episodes=10, seeds=5),
}

# Means over runners of 50-step returns of hand-made taggers (fe_envs/assets/tag/README.md).
TAG_REFERENCE = {
    "stays at the centre (knows nothing)": {"train": -3.12, "test": -2.89},
    "heads for the runner's region (needs its identity)": {"train": -1.14, "test": -1.36},
    "pursues, seeing the runner": {"train": -1.86, "test": -2.09},
}

TAG_PAPER = {
    "steps": 1_000_000,
    "seeds": 5,
    "ppo_fe_return": "≈ −3, stable",
    "ppo_return": "peaks ≈ −3.5, then degrades to ≈ −6",
    "note": "PPO+FE and PPO+OHE best; PPO+transformer converges much slower (read from the paper's figure)",
}


def write_figure_and_table(payload: dict, out_dir: Path, suffix: str) -> None:
    plot_curves(
        payload["variants"],
        ["train", "test"],
        {"return": "evaluation return"},
        f"fe/TagPO-v0, PPO, {len(payload['seeds'])} seeds (median, min–max)",
        out_dir / f"tag{suffix}.png",
    )
    write_text(out_dir / f"tag{suffix}.md", markdown(payload, suffix))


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
    agent_cmd = TAG_AGENT + [
        "--total-timesteps", str(scale.total_timesteps), "--eval-every", str(scale.eval_every),
        "--eval-episodes", str(scale.eval_episodes),
    ]  # fmt: skip

    load_start = os.getloadavg()
    start = time.time()
    spec = [(name, seed, agent_cmd + extra) for seed in seeds for name, (_, extra) in TAG_VARIANTS.items()]
    summaries = run_agents(spec, work_dir, args.jobs)
    wall = time.time() - start

    splits, metrics = ["train", "test"], ["return"]
    variants = {
        name: collect_variant(summaries[name], splits, metrics, label, extra)
        for name, (label, extra) in TAG_VARIANTS.items()
    }
    payload = {
        "meta": {
            **machine(),
            "scale": args.scale,
            "jobs": args.jobs,
            "command": command("benchmarks.tag"),
            "wall_s": wall,
            "load_average_start": load_start,
            "load_average_end": os.getloadavg(),
        },
        "scale": asdict(scale),
        "seeds": seeds,
        "agent_command": shell_line(agent_cmd),
        "variants": variants,
        "reference": TAG_REFERENCE,
        "paper": TAG_PAPER,
    }
    write_json(str(out_dir / f"tag{suffix}.json"), payload)
    write_figure_and_table(payload, out_dir, suffix)
    finish(work_dir, temporary)
    print(f"wrote {out_dir / f'tag{suffix}.json'} ({wall:.0f} s)")


def markdown(payload: dict, suffix: str) -> str:
    variants, meta = payload["variants"], payload["meta"]
    fe, none, oracle = (variants[n]["final"] for n in ("fe", "none", "oracle"))
    steps = variants["fe"]["steps"]
    table = results_table(variants, ["train", "test"], {"return": ("return", 2)})
    reference = "\n".join(
        f"| {name} | {values['train']:.2f} | {values['test']:.2f} |" for name, values in TAG_REFERENCE.items()
    )

    def med(final: dict, split: str) -> float:
        return final[split]["return_summary"]["median"]

    sps = [s for v in variants.values() for s in v["sps"]]
    return f"""# Zero-shot tag: PPO with and without the function encoding

fe/TagPO-v0 (1 tagger = the ego, 1 runner from a frozen league, each seeing only its own position), PPO
with the paper's hyperparameters, {len(payload["seeds"])} seeds ({", ".join(map(str, payload["seeds"]))}), \
{steps:,} environment steps per run. Final evaluation: the deterministic policy, \
{payload["scale"]["eval_episodes"]} episodes per split (50 steps each), on the 11 training runners (`train`) \
and the 5 held-out runners (`test`). Cells: median [min, max] over seeds of the mean episode return.

{table}

![evaluation return against steps](tag{suffix}.png)

Every run:

```bash
{payload["agent_command"]} --seed S --context none|oracle|fe   # fe: --n-example-points 200
```

produced by `{meta["command"]}` in {meta["wall_s"] / 60:.1f} min on a shared {meta["cpu_count"]}-core CPU \
machine ({meta.get("cpu", "unknown CPU")}), {payload["meta"]["jobs"]} run(s) at a time, `nice 10`, one torch \
thread each; load average {meta["load_average_start"][0]:.1f} at the start, \
{meta["load_average_end"][0]:.1f} at the end; {min(sps):.0f}–{max(sps):.0f} steps/s per run. The \
`oracle` context is the one-hot runner id (the paper's OHE); a held-out runner's id was never seen in \
training. `fe` uses the shipped tag encoder (`{(variants["fe"]["encoder"] or {}).get("path", "?")}`) with \
200 example points per reset.

Reference taggers against the same league (means over runners, from `fe_envs/assets/tag/README.md`):

| tagger | `train` | `test` |
|---|---|---|
{reference}

## Against the paper

The paper (1e6 steps, 5 seeds): PPO+FE about −3 and stable; PPO without context peaks near −3.5 and then
degrades to about −6; PPO+FE and PPO+OHE are the best. Here, after {steps:,} steps, the medians are
PPO+FE {med(fe, "train"):.2f} / {med(fe, "test"):.2f}, one-hot {med(oracle, "train"):.2f} / \
{med(oracle, "test"):.2f}, no context {med(none, "train"):.2f} / {med(none, "test"):.2f} (`train` / `test`).

The numbers are not directly comparable:

- **Budget.** {steps / 1e6:.1%} of the paper's steps, {len(payload["seeds"])} seeds instead of 5; the
  paper's curves still move at this point, and its no-context PPO degrades only later, so nothing here
  says whether that happens with this league.
- **League.** The paper's 10 runners came from PPO self-play over 500 league rounds; this league's 16
  runners (11 train, 5 held out) were trained by evolution strategies, each pulled towards its own cell of
  a 4 × 4 grid, so that knowing the runner is worth about 2 return units (the reference table). Returns
  on the two leagues are on different scales. The paper's ego meets the same runners it trained
  against; our `test` column (held-out runners) has no counterpart in its figure.
- **Episodes.** Our evaluation episodes are 50 steps with deterministic actions and fixed evaluation
  seeds; the paper's league used 25-step episodes and its ego 50, and its curve may be of training
  returns: absolute values need not match even with the same policy quality.
"""


if __name__ == "__main__":
    main()
