"""Zero-shot tag: PPO with no context, the one-hot runner id (oracle) and the function encoding (fe).

Usage:
    python -m benchmarks.tag [--scale tiny|cpu|paper] [--seeds N] [--jobs 2] [--out-dir benchmarks/results]
                             [--work-dir DIR] [--replot RESULT.json]

Runs ``agents/ppo_continuous.py`` (the transformer context: ``agents/ppo_transformer.py``) on fe/TagPO-v1
(league v1: 121 training and 24 held-out runners) with the paper's hyperparameters (the tag command line of
docs/agents.md: lr 1e-4, γ 0.9, λ 0.95, vf 0.25, ent 0, 4×128 tanh, context again at the last hidden layer, 10
envs × 200 steps, 4 minibatches, no normalisation, a constant learning rate and an unclipped value loss) once
per context and seed, as niced subprocesses with one torch thread, at most ``--jobs`` at a time. Each run
evaluates its deterministic policy (the Gaussian mean) every ``eval_every`` updates against every training
runner (``train``) and every held-out runner (``test``), ``eval_rounds`` episodes each with fixed reset seeds,
and the reference taggers on exactly those episodes; this script reads the final evaluation and the curve from
the agent's JSON summary. Only the number of steps, the evaluation schedule and the number of seeds change
with ``--scale``. A study can be spread over several sittings, as benchmarks.pacman's (finished runs kept in
``<out-dir>/finished/tag<suffix>/``, ``--max-new-runs``, resumed checkpoints, partial results marked).

Outputs, in ``--out-dir``: tag.json, tag.png (evaluation return against steps, median over seeds with
the min–max range shaded, one panel per split) and tag.md (the table, the command, the paper's
numbers). File names get ``_<scale>`` except at ``--scale cpu``, so that only the default run writes
the canonical files. The runs' TensorBoard logs and checkpoints go to ``--work-dir`` (default: a
temporary folder, deleted at the end).
``--replot`` redraws the figure and the table of a result file without running anything.

JSON keys (tag.json):
    meta: date, python, platform, cpu, cpu_count, numpy, gymnasium, torch, scale, jobs, command,
        wall_s, load_average_start, load_average_end
    scale: the budget used (see ``Scale``)
    seeds: the seeds
    agent_command: the agent's command line shared by every run (context and seed excepted; the
        transformer variant runs agents/ppo_transformer.py with the same flags)
    variants: {name: {label, args (the variant's own flags), steps, wall_time_s, sps (per seed),
        wall_time_summary, final: {split: {metric: per-seed list, <metric>_summary: {median, min, max}}},
        curve: {steps, <split>: {metric: seeds × steps}}}}
    complete, missing: whether every run of the study is in, and the runs that are not
    reference: {tagger: {split: {per_seed, return_summary}}}: the hand-made taggers of
        fe_envs/assets/tag/README.md on exactly the final evaluation's episodes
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
    missing_runs,
    only_variants,
    run_agents,
    shell_line,
    work_folder,
)
from benchmarks._output import command, machine, write_json, write_text
from benchmarks._report import fmt_summary, intervals_markdown, plot_curves, results_table, task_intervals
from benchmarks._timing import summary

ENV_ID = "fe/TagPO-v1"
TAG_AGENT = [
    "agents/ppo_continuous.py", "--env-id", ENV_ID,
    "--num-envs", "10", "--num-steps", "200", "--num-minibatches", "4", "--learning-rate", "1e-4",
    "--gamma", "0.9", "--gae-lambda", "0.95", "--vf-coef", "0.25", "--ent-coef", "0",
    "--hidden-size", "128", "--n-layers", "4", "--context-skip", "--no-norm-obs", "--no-norm-reward",
    "--no-anneal-lr", "--no-clip-vloss",
]  # fmt: skip

# The transformer context changes the algorithm: its own file, the same flags (cleanrl's precedent).
TAG_SCRIPTS = {"transformer": "agents/ppo_transformer.py"}

# name: (label, the variant's own flags)
TAG_VARIANTS: dict[str, tuple[str, list[str]]] = {
    "fe": ("PPO + FE (paper's method)", ["--context", "fe", "--n-example-points", "200"]),
    "oracle": ("PPO + one-hot runner id", ["--context", "oracle"]),
    "none": ("PPO (no context)", ["--context", "none"]),
    # Mini-batches of whole episodes: each then needs the transformer on its own episodes' example sets,
    # not on nearly all 40 of the rollout's (about 3x the env steps/s); the other variants keep random steps.
    "transformer": (
        "PPO + transformer context",
        ["--context", "transformer", "--n-example-points", "200", "--episode-minibatches"],
    ),
    # Ours: each training episode's coefficients shifted by N(0, 0.5²) per (standardised) dimension, against
    # the policy memorising the 121 training runners' coefficient vectors. Retired (below).
    "fe_noise": (
        "PPO + FE, context noise 0.5 (ours, one seed)",
        ["--context", "fe", "--n-example-points", "200", "--context-noise", "0.5"],
    ),
    # Ours: the 256 coefficients through one learned linear layer to 8 features before the networks (the
    # transformer's context is 20 wide), against the same memorising. Retired (below).
    "fe_bottleneck": (
        "PPO + FE, context bottleneck 8 (ours, one seed)",
        ["--context", "fe", "--n-example-points", "200", "--context-bottleneck", "8"],
    ),
    # Ours: the coefficients solved with λ 0.1 instead of 1e-3. On the probe (scripts/tag_coefficient_probe.py
    # --regularization 0.1) the held-out runners' anchors read back better (R² 0.93 against 0.81) and 16
    # principal components hold 52 % of the variance (against 29 %): fewer directions to memorise.
    "fe_lambda": (
        "PPO + FE, coefficients at λ 0.1 (ours)",
        ["--context", "fe", "--n-example-points", "200", "--encoder-regularization", "0.1"],
    ),
    # A control for the transformer's mini-batches of whole episodes: the same for FE. Retired (below).
    "fe_episode_minibatches": (
        "PPO + FE, mini-batches of whole episodes (control, one seed)",
        ["--context", "fe", "--n-example-points", "200", "--episode-minibatches"],
    ),
}
# Records: variants run at the cpu scale only, at this many seeds whatever --seeds says (levers tried and
# reported, and controls; fe_noise's first seed did not help on held-out runners, docs/results.md).
TAG_RECORD_SEEDS = {"fe_noise": 1, "fe_bottleneck": 1, "fe_episode_minibatches": 1}
# Retired records: their flags left agents/ppo_continuous.py after the git tag `one-seed-records`, which
# reproduces them (--episode-minibatches went with the transformer to agents/ppo_transformer.py). Their
# finished summaries are still read and reported; they are never started.
TAG_RETIRED = frozenset({"fe_noise", "fe_bottleneck", "fe_episode_minibatches"})


# The comparisons the README and docs/results.md state, each with a paired interval over runners.
TAG_COMPARISONS = [
    ("fe", "none"), ("fe", "oracle"), ("fe_lambda", "none"), ("fe_lambda", "oracle"), ("fe_lambda", "fe"),
    ("transformer", "none"), ("transformer", "oracle"), ("transformer", "fe_lambda"), ("transformer", "fe"),
]  # fmt: skip


def scale_variants(scale_name: str) -> dict[str, tuple[str, list[str]]]:
    """The variants the scale runs (records at the cpu scale only)."""
    return {n: v for n, v in TAG_VARIANTS.items() if n not in TAG_RECORD_SEEDS or scale_name == "cpu"}


@dataclass(frozen=True)
class Scale:
    total_timesteps: int
    """environment steps per run"""
    eval_every: int
    """evaluate every so many PPO updates (of 2000 steps)"""
    eval_episodes: int
    """evaluation envs stepped together"""
    eval_rounds: int
    """episodes per runner of each split and evaluation (every runner is played equally often)"""
    seeds: int
    """default number of seeds"""


SCALES = {
    "tiny": Scale(total_timesteps=2_000, eval_every=1, eval_episodes=16, eval_rounds=1, seeds=2),
    "cpu": Scale(total_timesteps=1_000_000, eval_every=25, eval_episodes=16, eval_rounds=2, seeds=3),
    "paper": Scale(total_timesteps=1_000_000, eval_every=25, eval_episodes=16, eval_rounds=2, seeds=5),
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
        f"{ENV_ID}, PPO, median over seeds, min–max shaded" + ("" if payload["complete"] else " (PARTIAL)"),
        out_dir / f"tag{suffix}.png",
    )
    write_text(out_dir / f"tag{suffix}.md", markdown(payload, suffix))


def main() -> None:
    parser = main_arguments(__doc__.splitlines()[0], list(SCALES))
    args = parser.parse_args()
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
        "--eval-episodes", str(scale.eval_episodes), "--eval-rounds", str(scale.eval_rounds),
    ]  # fmt: skip

    load_start = os.getloadavg()
    start = time.time()
    variants_run = scale_variants(args.scale)
    spec = [
        (name, seed, [TAG_SCRIPTS.get(name, agent_cmd[0]), *agent_cmd[1:], *extra])
        for seed in seeds
        for name, (_, extra) in variants_run.items()
        if seed <= TAG_RECORD_SEEDS.get(name, seed)
    ]
    finished = out_dir / "finished" / f"tag{suffix}"
    only = only_variants(parser, args.only, variants_run)
    only = (set(variants_run) if only is None else only) - TAG_RETIRED
    summaries = run_agents(
        spec, work_dir, args.jobs, finished_dir=finished, max_new=args.max_new_runs, only=only
    )
    wall = time.time() - start

    missing = missing_runs(spec, summaries)
    splits, metrics = ["train", "test"], ["return"]
    variants = {}
    for name, (label, extra) in variants_run.items():
        if summaries.get(name):
            variants[name] = collect_variant(summaries[name], splits, metrics, label, extra)
            variants[name]["seeds"] = sorted(summaries[name])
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
        "complete": not missing,
        "missing": missing,
        "agent_command": shell_line(agent_cmd),
        "variants": variants,
        "reference": references(summaries, splits),
        "intervals": task_intervals(
            {name: summaries[name] for name in variants}, splits, "return/runner_", TAG_COMPARISONS
        ),
        "paper": TAG_PAPER,
    }
    write_json(str(out_dir / f"tag{suffix}.json"), payload)
    if variants:
        write_figure_and_table(payload, out_dir, suffix)
    finish(work_dir, temporary)
    state = "complete" if not missing else f"PARTIAL, {len(missing)} runs missing"
    print(f"wrote {out_dir / f'tag{suffix}.json'} ({state}; {wall:.0f} s)")


def references(summaries: dict, splits: list[str]) -> dict:
    """The reference taggers' returns on each seed's final evaluation episodes, per split.

    Every variant of a seed plays the same episodes, so their references must agree; a mismatch
    means the runs did not share the protocol and is an error, not something to average over.

    Returns:
        {reference name: {split: {"per_seed": {seed: return}, "return_summary": median/min/max}}}
    """
    found: dict[str, dict[str, dict[int, float]]] = {}
    for name, runs in summaries.items():
        for seed, run in runs.items():
            for split in splits:
                for key, value in run["eval"][split].items():
                    if not key.startswith("reference/"):
                        continue
                    per_seed = found.setdefault(key.removeprefix("reference/"), {}).setdefault(split, {})
                    if seed in per_seed and abs(per_seed[seed] - value) > 1e-9:
                        raise ValueError(
                            f"{name} seed {seed} {split}: reference {key} {value} differs from another "
                            f"variant's {per_seed[seed]} on the same seed: the runs did not play the same "
                            "episodes"
                        )
                    per_seed[seed] = float(value)
    return {
        ref: {
            split: {
                "per_seed": {str(s): v for s, v in sorted(per.items())},
                "return_summary": summary(list(per.values())),
            }
            for split, per in by_split.items()
        }
        for ref, by_split in found.items()
    }


def markdown(payload: dict, suffix: str) -> str:
    variants, meta, scale = payload["variants"], payload["meta"], payload["scale"]
    table = results_table(variants, ["train", "test"], {"return": ("return", 2)})
    reference = "\n".join(
        f"| {name} | {fmt_summary(by_split['train']['return_summary'])} | "
        f"{fmt_summary(by_split['test']['return_summary'])} |"
        for name, by_split in payload["reference"].items()
    )

    def med(name: str, split: str) -> str:
        return (
            f"{variants[name]['final'][split]['return_summary']['median']:.2f}" if name in variants else "—"
        )

    ours = "; ".join(f"{variants[n]['label']} {med(n, 'train')} / {med(n, 'test')}" for n in variants)
    sps = [s for v in variants.values() for s in v["sps"]]
    partial = (
        ""
        if payload["complete"]
        else f"\n**PARTIAL**: {len(payload['missing'])} runs of the study are not in yet "
        f"({', '.join(payload['missing'])}); the cells below hold the runs that are.\n"
    )
    encoder = (variants.get("fe", {}).get("encoder") or {}).get("path", "?")
    if "fe_envs/" in encoder:  # the repository's path, not the machine's
        encoder = "fe_envs/" + encoder.rsplit("fe_envs/", 1)[1]
    intervals = ""
    if payload.get("intervals", {}).get("iqm"):
        labels = {name: variant["label"] for name, variant in variants.items()}
        intervals = f"""
## IQM and paired intervals over seeds x runners

Through `fe_envs.evaluation`: each variant's IQM over (seed, runner) final returns with a stratified
bootstrap 95 % interval (runners resampled, then seeds within each runner); each comparison's IQM
difference with a paired interval (one draw of runners for both variants), the share of runners whose
mean over seeds is higher, and the probability of improvement. Variants with at least
{payload["intervals"]["min_seeds"]} seeds.

{intervals_markdown(payload["intervals"], labels, ["train", "test"], tasks="runners")}
"""
    return f"""# Zero-shot tag: PPO with and without the function encoding

{ENV_ID} (1 tagger = the ego, 1 runner from a frozen league, each seeing only its own position), PPO
with the paper's hyperparameters (constant learning rate, unclipped value loss), \
{scale["total_timesteps"]:,} environment steps per run. Final evaluation: the deterministic policy, \
every runner of each split played {scale["eval_rounds"]} times per seed (50 steps each, fixed reset \
seeds), the same episodes for every variant. Cells: median [min, max] over seeds of the mean episode \
return.
{partial}
{table}

![evaluation return against steps](tag{suffix}.png)
{intervals}

Every run:

```bash
{payload["agent_command"]} --seed S --context none|oracle|fe|transformer
# fe, fe_lambda, transformer: --n-example-points 200; fe_lambda: --context fe --encoder-regularization 0.1;
# transformer: agents/ppo_transformer.py in place of agents/ppo_continuous.py, --episode-minibatches;
# the one-seed records: benchmarks/tag.py (TAG_VARIANTS)
```

Each run: a niced process with one torch thread on a shared {meta["cpu_count"]}-core CPU machine \
({meta.get("cpu", "unknown CPU")}), {min(sps):.0f}–{max(sps):.0f} steps/s (its wall time is in the table; \
the machine's load varied). These files were last written by `{meta["command"]}`. The \
`oracle` context is the one-hot runner id (the paper's OHE); a held-out runner's id was never seen in \
training. `fe` uses the shipped tag encoder (`{encoder}`), `fe_lambda` the same with the coefficients \
solved at λ 0.1 instead of the trained 1e-3 (`--encoder-regularization 0.1`); `transformer` is trained \
with the RL loss (fe_envs.rl.learned_context), its mini-batches made of whole episodes (the others' of \
random steps).

Reference taggers on exactly the final evaluation's episodes (median [min, max] over seeds):

| tagger | `train` | `test` |
|---|---|---|
{reference}

## Against the paper

The paper (1e6 steps, 5 seeds): PPO+FE about −3 and stable; PPO without context peaks near −3.5 and then
degrades to about −6; PPO+FE and PPO+OHE are the best, PPO+transformer converges much slower. Here,
`train` / `test` medians: {ours}.

Not directly comparable: the paper's 10 runners came from PPO self-play and its ego met the same
runners it trained against (our `test` column has no counterpart in its figure); this league was
trained by evolution strategies (fe_envs/assets/tag/README.md), so returns are on another scale; and
the paper's curve may be of training returns, ours are of fixed evaluation episodes.
"""


if __name__ == "__main__":
    main()
