"""Zero-shot goal-reaching Ms. Pac-Man: DQN + FE against DQN + HER, the oracle, the ablation and no context.

Usage:
    python -m benchmarks.pacman [--scale tiny|cpu|v2|paper] [--seeds N] [--jobs 2] [--max-new-runs N]
                                [--out-dir benchmarks/results] [--work-dir DIR] [--replot RESULT.json]
    python -m benchmarks.pacman --evaluate RUN_DIR --out CHECK.json   # a saved model, both modes

Runs ``agents/dqn.py`` on fe/MsPacmanGoal-v1 with the paper's DQN protocol (its defaults for this env:
lr 5e-4, γ 0.9, batch 128, cycles of 100 steps + 40 gradient steps + one soft target update τ 0.05,
Boltzmann TD target and exploration at temperature 0.1, every sampled transition relabelled with 40
training goals) and one change of ours, the Huber TD loss (``--loss huber``): with the paper's squared
loss the Q-values diverged on RAM (``fe_mse``, ``oracle_mse``: one seed each, the record). Each variant
and seed is a niced subprocess with one torch thread, at most ``--jobs`` at a time:

- ``none``: no task information (plain head).
- ``oracle``: the scaled true goal appended, the paper's ψ head; relabelled like the others. It sees
  the goal: a reference, not zero-shot.
- ``fe``: the function encoding of the goal's reward from 400 example points, the paper's ψ head
  Q(s, a, c) = Σ_k ψ_{a,k}(s, c) c̃_k (the paper's DQN + FE).
- ``fe_plain``: the same encoding, Q from the concatenation (our ablation of the ψ head; the paper's
  "FE ablation" replaced the encoder's basis by an MLP reward model, which is not built here).
- ``fe_mse``, ``oracle_mse``: ``fe`` and ``oracle`` with the paper's squared TD loss, one seed.
- ``her``: ``agents/her_dqn.py``, Stable-Baselines3's DQN with ``HerReplayBuffer`` on the goal-observed
  view (``GoalObservationWrapper``), Boltzmann exploration as above, at SB3's default learning rate
  1e-4: it sees the goal, as the paper's DQN + HER did (its other differences from the paper's
  baseline: agents/her_dqn.py). ``her_paper_lr``, at the paper's 5e-4, one seed: the record of its
  divergence (TD loss 0.15 at 6k steps, 2e6 at 250k).
- ``fe_gamma97``: ``fe`` with γ 0.97 instead of 0.9, one seed at the cpu scale (ours: most misses are
  far goals that ran out of time, benchmarks/results/pacman_outcomes.json).

- ``transformer``: a transformer over the goal's 196 example points (a 14 × 14 grid) in place of the
  encoder, trained by the TD loss (``--context transformer``; the paper's DQN + Trans), ψ head. At
  ``paper`` (and ``tiny``) scale only: on this CPU a gradient step costs 26 times the FE's, about 5 h
  a seed on RAM (benchmarks/results/pacman_relabel_speed.json).

Scales: ``cpu`` is the paper's budget on RAM observations (250,000 steps, 3 seeds, 5 for ``fe``) on
fe/MsPacmanGoal-v1 (4-frame steps; the study in pacman.json); ``v2`` the same budget on
fe/MsPacmanGoal-v2, the paper's 12-frame step, with the paper's DQN choices (``V2_FLAGS``: a 1e6-step
replay, learning from the first cycle; unset, dqn.py gives v2 the paper's target-network weights, 40
goals drawn without replacement, training episodes that go on past the goal) and ``her_ours``, HER's
future goals in dqn.py itself; ``paper`` the v1 variants on 4 × 84 × 84 frames with the Nature CNN (a
GPU's job); ``tiny`` a smoke test. Each run evaluates every training goal (``train``) and every
held-out goal (``test``) every ``eval_every`` steps in two modes: greedy, one episode per goal (the
env is deterministic given the goal), and the paper's, the Boltzmann policy at the training
temperature, ``--eval-boltzmann-episodes`` (3 at v2; v1's runs are greedy only, as recorded)
episodes per goal (``train_boltzmann``, ``test_boltzmann``). Every variant plays the same goals.
**The study's goals are read on the paper's mode**; both are reported, for agents/her_dqn.py (SB3's)
too.

A study can be spread over several sittings: finished runs' summaries are kept in
``<out-dir>/finished/pacman<suffix>/`` (committed, so a later session skips them), runs checkpoint
into ``--work-dir`` and a stopped run resumes from its checkpoint; ``--max-new-runs N`` starts at
most N runs this sitting. The result files are written from the finished runs, with ``complete``
false and the missing runs listed until every run is in.

Outputs, in ``--out-dir``: pacman.json, pacman.png (success rate and final distance against steps,
median over seeds with the min–max range shaded, one column per split) and pacman.md (the table,
the commands, the paper's numbers). File names get ``_<scale>`` except at ``--scale cpu``.

JSON keys (pacman.json): as tag.json (see benchmarks.tag), with metrics success_rate, final_distance
and return per split, ``seeds`` per variant, ``complete`` and ``missing``, and no ``reference``.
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
from benchmarks._report import intervals_markdown, plot_curves, results_table, task_intervals

ENV_ID = "fe/MsPacmanGoal-v1"
V2_ID = "fe/MsPacmanGoal-v2"
# The paper's DQN at v2 where it is a flag with another default (the rest are v2's defaults in dqn.py);
# the Huber loss and gradient clipping stay ours (docs/ms_pacman.md says why).
V2_FLAGS = ["--buffer-size", "1000000"]  # and the scale's --learning-starts 0
SPLITS = ["train", "test"]
SAMPLED = ["train_boltzmann", "test_boltzmann"]
# The paper's DQN, squared TD loss included: on RAM its Q-values diverge (docs/results.md).
PAPER_DQN = ["agents/dqn.py", "--env-id", ENV_ID, "--exploration", "boltzmann"]
# Ours: the same with the Huber TD loss (Nature DQN's), which stays stable.
DQN = [*PAPER_DQN, "--loss", "huber"]
HER = ["agents/her_dqn.py", "--env-id", ENV_ID, "--exploration", "boltzmann"]
PIXELS = ["--obs-type", "pixels", "--buffer-size", "50000", "--hidden-size", "512", "--n-layers", "1"]
FE = ["--context", "fe", "--n-example-points", "400"]


@dataclass(frozen=True)
class Variant:
    label: str
    agent: list[str]
    """the agent script and the flags shared with its other variants"""
    flags: list[str]
    """the variant's own flags"""
    main: bool = False
    """the paper's method: the scale's ``main_seeds`` seeds instead of its ``seeds``"""
    seeds: int | None = None
    """a fixed number of seeds (a diagnostic), whatever the scale or --seeds say"""
    scales: tuple[str, ...] | None = None
    """the scales that run it (None: every scale)"""


VARIANTS: dict[str, Variant] = {
    "fe": Variant(
        "DQN + FE, ψ head, Huber loss (the paper's method, our loss)", DQN, FE + ["--head", "psi"], main=True
    ),  # fmt: skip
    # At the paper's lr (5e-4) SB3's DQN + HER diverges here (her_paper_lr); at SB3's default it learns.
    "her": Variant("DQN + HER, lr 1e-4 (sees the goal)", HER, ["--learning-rate", "1e-4"]),
    "oracle": Variant(
        "DQN + true goal, ψ head, Huber loss (sees the goal)", DQN, ["--context", "oracle", "--head", "psi"]
    ),
    "fe_plain": Variant("DQN + FE, plain head, Huber loss (ablation)", DQN, FE + ["--head", "plain"]),
    "none": Variant("DQN (no context), Huber loss", DQN, ["--context", "none", "--head", "plain"]),
    # The paper's settings exactly (squared TD loss): one seed each, the record of their divergence.
    "fe_mse": Variant(
        "DQN + FE, ψ head, squared loss (the paper's settings)", PAPER_DQN, FE + ["--head", "psi"], seeds=1
    ),  # fmt: skip
    "oracle_mse": Variant(
        "DQN + true goal, ψ head, squared loss (the paper's settings)",
        PAPER_DQN,
        ["--context", "oracle", "--head", "psi"],
        seeds=1,
    ),  # fmt: skip
    "her_paper_lr": Variant("DQN + HER, the paper's lr 5e-4 (sees the goal)", HER, [], seeds=1),
    # HER inside dqn.py: the oracle's network, loss and input, relabelled with the transition's own goal
    # and 39 goals reached later in its episode instead of 40 training goals.
    "her_ours": Variant(
        "DQN + HER (ours: future goals), ψ head, Huber loss (sees the goal)",
        DQN,
        ["--context", "oracle", "--head", "psi", "--relabel", "future"],
        scales=("v2",),
    ),
    # Ours, a lever: the misses are far goals out of time (pacman_outcomes.json); a longer horizon than γ
    # 0.9's ten steps. One seed, at the cpu scale.
    "fe_gamma97": Variant(
        "DQN + FE, ψ head, Huber loss, γ 0.97 (ours, one seed)",
        DQN,
        FE + ["--head", "psi", "--gamma", "0.97"],
        seeds=1,
        scales=("cpu",),
    ),
    # A GPU's job: 5 gradient steps/s on one CPU thread, about 5 h a seed on RAM (pacman_relabel_speed.json).
    "transformer": Variant(
        "DQN + transformer context, ψ head, Huber loss (the paper's DQN + Trans)",
        DQN,
        ["--context", "transformer", "--n-example-points", "196", "--head", "psi"],
        scales=("tiny", "paper"),
    ),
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
    """evaluation envs stepped together (every goal is played once per evaluation)"""
    seeds: int
    """default number of seeds"""
    main_seeds: int
    """default number of seeds of the paper's method (``fe``)"""
    max_episode_steps: int | None = None
    """override of the 50-step limit (tiny only)"""
    buffer_size: int | None = None
    """override of the replay buffer size (tiny only)"""
    env_id: str = ENV_ID
    """the env the variants run on (v2: with ``V2_FLAGS``)"""


SCALES = {
    "tiny": Scale("ram", 300, 100, 150, 16, 1, 1, max_episode_steps=10, buffer_size=1_000),
    "cpu": Scale("ram", 250_000, 5_000, 25_000, 16, 3, 5),
    "v2": Scale("ram", 250_000, 0, 25_000, 16, 3, 5, env_id=V2_ID),
    "paper": Scale("pixels", 250_000, 5_000, 25_000, 16, 5, 5),
}

PACMAN_PAPER = {
    "steps": 250_000,
    "seeds": 5,
    "success_rate": {"DQN+FE": 0.92, "DQN+Trans": 0.89, "FB": 0.73, "DQN+HER": 0.62, "FE ablation": 0.28},
    "final_distance_px": {"DQN+FE": 8, "DQN+HER": 27},
    "note": "pixels, every sample relabelled with 40 random goals (read from the paper's figure)",
}

# The comparisons the README and docs/results.md state, each with a paired interval over goals (from
# summaries that record each goal's success: those written before that have none, and get no intervals).
PACMAN_COMPARISONS = [("fe", "oracle"), ("fe", "her"), ("fe", "fe_plain"), ("fe", "none"), ("oracle", "none")]
EVALUATION = {
    "goals_read_on": "boltzmann",
    "boltzmann": "train_boltzmann / test_boltzmann: the Boltzmann policy at the training temperature (0.1), "
    "--eval-boltzmann-episodes episodes per goal (the paper's evaluation)",
    "greedy": "train / test: greedy actions, one episode per goal (the meaning these keys always had)",
}
METRICS = {"success_rate": ("success", 2), "final_distance": ("distance (px)", 1), "return": ("return", 1)}


def budget_flags(scale: Scale, dqn: bool) -> list[str]:
    """The scale's flags for one agent (``dqn``: agents/dqn.py, else agents/her_dqn.py)."""
    flags = ["--obs-type", "ram"]
    if scale.obs_type == "pixels":
        # Frames are big: a 50k buffer (2.8 GB), and HER's is not put into its checkpoints.
        flags = (
            list(PIXELS)
            if dqn
            else ["--obs-type", "pixels", "--buffer-size", "50000", "--no-save-replay-buffer"]
        )
    flags += ["--total-timesteps", str(scale.total_timesteps), "--learning-starts",
              str(scale.learning_starts), "--eval-every", str(scale.eval_every),
              "--eval-episodes", str(scale.eval_episodes)]  # fmt: skip
    if scale.max_episode_steps is not None:
        flags += ["--max-episode-steps", str(scale.max_episode_steps)]
    if scale.buffer_size is not None:
        flags += ["--buffer-size", str(scale.buffer_size)]
    return flags


def variant_command(variant: Variant, scale: Scale) -> list[str]:
    """The variant's command at the scale (v1's lines unchanged, so finished runs are recognised)."""
    dqn = variant.agent is not HER
    command = variant.agent + budget_flags(scale, dqn) + variant.flags
    if scale.env_id == ENV_ID:
        return command
    return [scale.env_id if a == ENV_ID else a for a in command] + (V2_FLAGS if dqn else [])


def variant_seeds(variant: Variant, scale: Scale, seeds: int | None) -> list[int]:
    count = variant.seeds or seeds or (scale.main_seeds if variant.main else scale.seeds)
    return list(range(1, count + 1))


def scale_variants(scale_name: str) -> dict[str, Variant]:
    """The variants the scale runs."""
    return {name: v for name, v in VARIANTS.items() if v.scales is None or scale_name in v.scales}


def jobs_spec(scale_name: str, seeds: int | None) -> list[tuple[str, int, list[str]]]:
    """Every (variant, seed, command) of a scale, seed by seed, so that a partial study has balanced seeds."""
    scale, variants = SCALES[scale_name], scale_variants(scale_name)
    per_variant = {name: variant_seeds(v, scale, seeds) for name, v in variants.items()}
    top = max(len(s) for s in per_variant.values())
    return [
        (name, seed, variant_command(variants[name], scale))
        for seed in range(1, top + 1)
        for name in variants
        if seed in per_variant[name]
    ]


def write_figure_and_table(payload: dict, out_dir: Path, suffix: str) -> None:
    plot_curves(
        payload["variants"],
        ["train", "test"],
        {"success_rate": "success rate", "final_distance": "final distance (px)"},
        f"{payload['scale'].get('env_id', ENV_ID)} ({payload['scale']['obs_type']}), median over seeds,"
        " min–max shaded" + ("" if payload["complete"] else " (PARTIAL)"),
        out_dir / f"pacman{suffix}.png",
    )
    write_text(out_dir / f"pacman{suffix}.md", markdown(payload, suffix))


def main() -> None:
    parser = main_arguments(__doc__.splitlines()[0], list(SCALES))
    parser.add_argument(
        "--evaluate", metavar="RUN_DIR", help="evaluate a dqn.py run's saved model, both modes"
    )
    parser.add_argument("--out", help="--evaluate: the JSON file to write")
    parser.add_argument("--boltzmann-episodes", type=int, default=3, help="--evaluate: episodes per goal")
    args = parser.parse_args()
    if args.evaluate:
        if not args.out:
            parser.error("--evaluate needs --out FILE.json")
        write_json(args.out, evaluate_saved(Path(args.evaluate), args.boltzmann_episodes))
        return
    if args.replot:
        payload = json.loads(Path(args.replot).read_text())
        scale_name = payload["meta"]["scale"]
        write_figure_and_table(payload, Path(args.out_dir), "" if scale_name == "cpu" else f"_{scale_name}")
        return
    scale = SCALES[args.scale]
    suffix = "" if args.scale == "cpu" else f"_{args.scale}"
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    work_dir, temporary = work_folder(args.work_dir)
    spec = jobs_spec(args.scale, args.seeds)
    elsewhere = {name: v.scales for name, v in VARIANTS.items() if name not in scale_variants(args.scale)}
    for name in set(args.only.split(",")) & set(elsewhere) if args.only else ():
        parser.error(f"--only: {name} runs at --scale {' or '.join(elsewhere[name])} only, not {args.scale}")
    only = only_variants(parser, args.only, scale_variants(args.scale))

    load_start = os.getloadavg()
    start = time.time()
    finished = out_dir / "finished" / f"pacman{suffix}"
    summaries = run_agents(
        spec, work_dir, args.jobs, finished_dir=finished, max_new=args.max_new_runs, only=only
    )
    wall = time.time() - start

    missing = missing_runs(spec, summaries)
    variants = {}
    for name, variant in scale_variants(args.scale).items():
        if summaries.get(name):
            # Both evaluation modes where every seed's summary has them (older summaries: greedy only).
            sampled = all(SAMPLED[0] in (s["eval"] or {}) for s in summaries[name].values())
            variants[name] = collect_variant(summaries[name], SPLITS + SAMPLED * sampled, list(METRICS),
                                             variant.label, variant.flags)  # fmt: skip
            variants[name]["seeds"] = sorted(summaries[name])
            variants[name]["command"] = shell_line(variant_command(variant, scale))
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
        "seeds": sorted({seed for _, seed, _ in spec}),
        "complete": not missing,
        "missing": missing,
        "agent_command": shell_line(DQN + budget_flags(scale, dqn=True)),
        "variants": variants,
        "evaluation": EVALUATION,
        "intervals": task_intervals(
            {name: summaries[name] for name in variants},
            ["train", "test"],
            "success/goal_",
            PACMAN_COMPARISONS,
        ),
        "intervals_boltzmann": task_intervals(
            {name: summaries[name] for name, v in variants.items() if SAMPLED[0] in v["final"]},
            SAMPLED,
            "success/goal_",
            PACMAN_COMPARISONS,
        ),
        "paper": PACMAN_PAPER,
    }
    write_json(str(out_dir / f"pacman{suffix}.json"), payload)
    if variants:
        write_figure_and_table(payload, out_dir, suffix)
    finish(work_dir, temporary)
    state = "complete" if not missing else f"PARTIAL, {len(missing)} runs missing"
    print(f"wrote {out_dir / f'pacman{suffix}.json'} ({state}; {wall:.0f} s)")


def evaluate_saved(run_dir: Path, episodes: int) -> dict:
    """A finished dqn.py run's model (``run_dir``: its ``dqn.cleanrl_model`` and ``checkpoint.pt``, whose
    arguments rebuild the network and the envs) evaluated on every goal of its env's splits in both modes,
    at the run's evaluation seed and temperature."""
    import dataclasses

    import gymnasium as gym
    import torch

    from benchmarks.pacman_relabel_speed import load_dqn
    from fe_envs import rl
    from fe_envs.rl import goals

    dqn = load_dqn()
    saved = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    known = {f.name for f in dataclasses.fields(dqn.Args)}
    agent_args = dqn.Args(**{k: v for k, v in saved["args"].items() if k in known})
    encoder, _ = rl.load_run_encoder(agent_args)
    probe = gym.vector.SyncVectorEnv([rl.make_env(agent_args.env_id, agent_args, encoder, {})])
    base_space, dims = rl.observation_layout(probe)
    q_network = dqn.Agent(base_space, dims[1], int(probe.single_action_space.n), agent_args)
    q_network.load_state_dict(torch.load(run_dir / "dqn.cleanrl_model", weights_only=True))
    q_network.eval()
    start = time.time()
    result = goals.evaluate_goal_policy(
        rl.goal_evaluations(agent_args, encoder),
        lambda t, g: goals.q_policy(q_network, dims, torch.device("cpu"), t, g),
        agent_args.seed + rl.EVAL_SEED_OFFSET,
        agent_args.temperature,
        episodes,
        int(saved["global_step"]),
    )
    headline = {split: {k: v for k, v in m.items() if "/" not in k} for split, m in result.items()}
    return {
        "meta": {**machine(), "command": command("benchmarks.pacman"), "wall_s": time.time() - start},
        "run_dir": str(run_dir),
        "global_step": int(saved["global_step"]),
        "args": saved["args"],
        "evaluation": EVALUATION,
        "summary": headline,
        "eval": result,
    }


def sampled_table(variants: dict) -> str:
    """The paper's evaluation mode, for the variants whose summaries have it."""
    sampled = {name: v for name, v in variants.items() if SAMPLED[0] in v["final"]}
    if not sampled:
        return "\nNo run of this study has the Boltzmann evaluation (written before it existed).\n"
    return f"""
The paper's evaluation (the one the goals are read on): the Boltzmann policy at the training temperature
0.1, several episodes per goal (`train_boltzmann`, `test_boltzmann`):

{results_table(sampled, SAMPLED, METRICS)}
"""


def markdown(payload: dict, suffix: str) -> str:
    variants, meta, scale = payload["variants"], payload["meta"], payload["scale"]

    def med(name: str, split: str, metric: str) -> float:
        return variants[name]["final"][split][f"{metric}_summary"]["median"]

    ours = "; ".join(
        f"{variants[n]['label']} {med(n, 'train', 'success_rate'):.2f} / {med(n, 'test', 'success_rate'):.2f}"
        f" ({med(n, 'train', 'final_distance'):.0f} / {med(n, 'test', 'final_distance'):.0f} px)"
        for n in variants
    )
    commands = "\n".join(
        f"{v['command']} --seed S   # {name}, seeds {v['seeds']}" for name, v in variants.items()
    )
    sps = [s for v in variants.values() for s in v["sps"]]
    partial = (
        ""
        if payload["complete"]
        else f"\n**PARTIAL**: {len(payload['missing'])} runs of the study are not in yet "
        f"({', '.join(payload['missing'])}); the cells below hold the runs that are.\n"
    )
    observations = (
        "RAM bytes (128) instead of the paper's stacked frames"
        if scale["obs_type"] == "ram"
        else "stacked frames, as in the paper"
    )
    intervals = ""
    if payload.get("intervals", {}).get("iqm"):
        labels = {name: variant["label"] for name, variant in variants.items()}
        table = intervals_markdown(payload["intervals"], labels, ["train", "test"], tasks="goals")
        intervals = f"""
## Success: IQM and paired intervals over seeds x goals

Through `fe_envs.evaluation`: each variant's IQM of the (seed, goal) successes with a stratified
bootstrap 95 % interval, and each comparison's paired difference (one draw of goals for both). Variants
with at least {payload["intervals"]["min_seeds"]} seeds whose summaries record each goal's success.

{table}
"""
    return f"""# Zero-shot goal-reaching Ms. Pac-Man: DQN + FE and its baselines

{scale.get("env_id", ENV_ID)} ({scale["obs_type"]} observations; a goal position per episode, success =
Chebyshev distance ≤ 6 px at the episode's end, ≤ 50 steps; a capture ends the episode at a cost that
never beats trying),
{scale["total_timesteps"]:,} environment steps per run. Final evaluation, greedy: every training goal
(`train`) and held-out goal (`test`) once per seed, the same goals for every variant. Cells: median
[min, max] over seeds.
{partial}
{results_table(variants, ["train", "test"], METRICS)}
{sampled_table(variants)}
![success rate and final distance against steps](pacman{suffix}.png)
{intervals}
Every run (`python -m benchmarks.pacman` adds `--torch-threads 1 --save-model` and its own paths):

```bash
{commands}
```

Each run: a niced process with one torch thread on a shared {meta["cpu_count"]}-core CPU machine \
({meta.get("cpu", "unknown CPU")}), {min(sps):.0f}–{max(sps):.0f} steps/s (its wall time is in the table; \
the machine's load varied). These files were last written by `{meta["command"]}`.

## Against the paper

The paper (pixels, 250,000 steps, 5 seeds, every sample relabelled with 40 random goals): success DQN+FE
0.92, DQN+transformer 0.89, FB 0.73, DQN+HER 0.62, its FE ablation 0.28; final distance about 8 px for
DQN+FE and 27 px for HER. Here, success `train` / `test` (final distance): {ours}.

Differences from the paper's setup: {observations}; the paper's evaluation protocol is not published
(here every goal once per seed, greedy); the HER baseline is Stable-Baselines3's (its own exploration
and target, see agents/her_dqn.py); no transformer or FB baseline; our ablation drops the ψ head,
where the paper's replaced the basis by an MLP reward model.
"""


if __name__ == "__main__":
    main()
