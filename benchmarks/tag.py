"""Zero-shot tag: PPO with no context, the one-hot runner id (oracle) and the function encoding (fe).

Usage:
    python benchmarks/tag.py [--scale tiny|cpu|paper] [--seeds N] [--jobs 2] [--out-dir benchmarks/results]
                             [--work-dir DIR] [--replot RESULT.json]

Runs ``agents/ppo_continuous.py`` on fe/TagPO-v0 with the paper's hyperparameters (the tag command line of
docs/agents.md: lr 1e-4, γ 0.9, λ 0.95, vf 0.25, ent 0, 4×128 tanh, context again at the last hidden
layer, 10 envs × 200 steps, 4 minibatches, no normalisation) once per context and seed, as niced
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

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _timing import machine, median, save_figure, write_json  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

TAG_AGENT = [
    "agents/ppo_continuous.py", "--env-id", "fe/TagPO-v0",
    "--num-envs", "10", "--num-steps", "200", "--num-minibatches", "4", "--learning-rate", "1e-4",
    "--gamma", "0.9", "--gae-lambda", "0.95", "--vf-coef", "0.25", "--ent-coef", "0",
    "--hidden-size", "128", "--n-layers", "4", "--context-skip", "--no-norm-obs", "--no-norm-reward",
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


# ---------------------------------------------------------------------------------------------------------
# Shared with benchmarks/pacman.py: run agent subprocesses, gather their summaries, plot, tabulate.


def summary_stats(values: list[float]) -> dict[str, float]:
    return {"median": median(values), "min": float(min(values)), "max": float(max(values))}


def run_agents(jobs_spec: list[tuple[str, int, list[str]]], work_dir: Path, jobs: int) -> dict:
    """Runs ``python <cmd> --seed S --summary-path ...`` for every (variant, seed, cmd), ``jobs`` at a time.

    Each process is niced and limited to one thread; a summary already in ``work_dir`` from the same
    command line is reused (so an interrupted benchmark resumes). Returns {variant: {seed: summary}}.
    """
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    pending = list(jobs_spec)
    running: list[tuple[str, int, subprocess.Popen, Path, Any]] = []
    summaries: dict[str, dict[int, dict]] = {}
    while pending or running:
        while pending and len(running) < jobs:
            variant, seed, cmd = pending.pop(0)
            summary_path = work_dir / f"{variant}__{seed}.json"
            argv = [sys.executable, *cmd, "--seed", str(seed), "--torch-threads", "1",
                    "--runs-dir", str(work_dir / "runs"), "--summary-path", str(summary_path)]  # fmt: skip
            command_path = work_dir / f"{variant}__{seed}.cmd"
            if summary_path.exists() and command_path.exists() and command_path.read_text() == " ".join(argv):
                summaries.setdefault(variant, {})[seed] = json.loads(summary_path.read_text())
                print(f"reusing {summary_path}", flush=True)  # a finished run of the same command
                continue
            command_path.write_text(" ".join(argv))
            log = open(work_dir / f"{variant}__{seed}.log", "w")  # noqa: SIM115 (closed when it ends)
            print(f"[{time.strftime('%H:%M:%S')}] start {variant} seed {seed}", flush=True)
            process = subprocess.Popen(
                argv, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, preexec_fn=lambda: os.nice(10)
            )
            running.append((variant, seed, process, summary_path, log))
        time.sleep(0.2)
        for item in list(running):
            variant, seed, process, summary_path, log = item
            if process.poll() is None:
                continue
            running.remove(item)
            log.close()
            if process.returncode != 0:
                for _, _, other, _, _ in running:
                    other.kill()
                tail = Path(log.name).read_text()[-3000:]
                raise RuntimeError(f"{variant} seed {seed} failed (exit {process.returncode}):\n{tail}")
            summaries.setdefault(variant, {})[seed] = json.loads(summary_path.read_text())
            wall = summaries[variant][seed]["wall_time_s"]
            print(f"[{time.strftime('%H:%M:%S')}] done  {variant} seed {seed} ({wall:.0f} s)", flush=True)
    return summaries


def collect(
    summaries: dict[int, dict], splits: list[str], metrics: list[str], label: str, extra: list[str]
) -> dict[str, Any]:
    """One variant's final metrics per split, wall times and learning curves, over its seeds."""
    seeds = sorted(summaries)
    runs = [summaries[s] for s in seeds]
    final: dict[str, dict[str, Any]] = {}
    for split in splits:
        final[split] = {}
        for metric in metrics:
            values = [float(r["eval"][split][metric]) for r in runs]
            final[split][metric] = values
            final[split][f"{metric}_summary"] = summary_stats(values)
    # Every seed evaluates on the same schedule; keep the steps all of them reached.
    steps = sorted(set.intersection(*({h["global_step"] for h in r["eval_history"]} for r in runs)))
    curve: dict[str, Any] = {"steps": steps}
    for split in splits:
        curve[split] = {}
        for metric in metrics:
            rows = []
            for r in runs:
                by_step = {h["global_step"]: float(h[split][metric]) for h in r["eval_history"]}
                rows.append([by_step[s] for s in steps])
            curve[split][metric] = rows
    walls = [float(r["wall_time_s"]) for r in runs]
    return {
        "label": label,
        "args": extra,
        "steps": int(runs[0]["global_step"]),
        "wall_time_s": walls,
        "wall_time_summary": summary_stats(walls),
        "sps": [float(r["sps"]) for r in runs],
        "encoder": runs[0].get("encoder"),
        "final": final,
        "curve": curve,
    }


def plot_curves(
    variants: dict[str, dict], splits: list[str], metrics: dict[str, str], title: str, path: Path
) -> None:
    """Median over seeds against steps, min–max shaded; one column per split, one row per metric."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        len(metrics), len(splits), figsize=(5 * len(splits), 3.3 * len(metrics)), squeeze=False, sharex=True
    )
    for row, (metric, ylabel) in enumerate(metrics.items()):
        for col, split in enumerate(splits):
            ax = axes[row][col]
            for result in variants.values():
                steps = np.asarray(result["curve"]["steps"])
                values = np.asarray(result["curve"][split][metric])
                line = ax.plot(steps, np.median(values, axis=0), label=result["label"])[0]
                ax.fill_between(
                    steps, values.min(axis=0), values.max(axis=0), color=line.get_color(), alpha=0.2
                )
            ax.set_title(f"{split} split")
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
            if row == len(metrics) - 1:
                ax.set_xlabel("environment steps")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def fmt_summary(summary: dict[str, float], digits: int = 2) -> str:
    return f"{summary['median']:.{digits}f} [{summary['min']:.{digits}f}, {summary['max']:.{digits}f}]"


def results_table(variants: dict[str, dict], splits: list[str], metrics: dict[str, tuple[str, int]]) -> str:
    """Markdown table: one row per variant, median [min, max] over seeds of each split × metric."""
    header = ["variant", *(f"`{split}` {name}" for split in splits for name, _ in metrics.values())]
    header += ["steps", "wall per run (median)"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for result in variants.values():
        cells = [result["label"]]
        for split in splits:
            for metric, (_, digits) in metrics.items():
                cells.append(fmt_summary(result["final"][split][f"{metric}_summary"], digits))
        cells += [f"{result['steps']:,}", f"{result['wall_time_summary']['median']:.0f} s"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def shell_line(cmd: list[str]) -> str:
    return "python " + " ".join(cmd)


def main_arguments(description: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--scale", choices=list(SCALES), default="cpu")
    parser.add_argument("--seeds", type=int, default=None, help="number of seeds (default: the scale's)")
    parser.add_argument("--jobs", type=int, default=2, help="runs at the same time")
    parser.add_argument("--out-dir", default=str(ROOT / "benchmarks" / "results"))
    parser.add_argument(
        "--replot", metavar="JSON", default=None, help="redraw the figure and table of a result"
    )
    parser.add_argument(
        "--work-dir", default=None, help="keep the runs' logs and summaries here (and reuse finished ones)"
    )
    return parser


def work_folder(work_dir: str | None) -> tuple[Path, bool]:
    """The folder for the runs, and whether it is temporary (deleted at the end)."""
    if work_dir is not None:
        Path(work_dir).mkdir(parents=True, exist_ok=True)
        return Path(work_dir), False
    return Path(tempfile.mkdtemp(prefix="fe_envs_bench_")), True


def finish(work_dir: Path, temporary: bool) -> None:
    if temporary:
        shutil.rmtree(work_dir, ignore_errors=True)


# ---------------------------------------------------------------------------------------------------------


def write_figure_and_table(payload: dict, out_dir: Path, suffix: str) -> None:
    plot_curves(
        payload["variants"],
        ["train", "test"],
        {"return": "evaluation return"},
        f"fe/TagPO-v0, PPO, {len(payload['seeds'])} seeds (median, min–max)",
        out_dir / f"tag{suffix}.png",
    )
    (out_dir / f"tag{suffix}.md").write_text(markdown(payload, suffix))


def main() -> None:
    args = main_arguments(__doc__.splitlines()[0]).parse_args()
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
        name: collect(summaries[name], splits, metrics, label, extra)
        for name, (label, extra) in TAG_VARIANTS.items()
    }
    payload = {
        "meta": {
            **machine(),
            "scale": args.scale,
            "jobs": args.jobs,
            "command": " ".join(["python", *sys.argv]),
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
