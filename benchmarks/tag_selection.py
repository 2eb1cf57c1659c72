"""Tag on league v2: every choice made on validation runners, then the held-out runners once (issue 28).

``fe/TagPO-v2`` has three sets of runners: training, validation (two orbits of the square's symmetries,
none near a training runner) and held out (six orbits). Two stages:

1. ``--stage select``: each method's candidates, the same number of RL runs per method (4 candidates x
   ``--seeds``), every run evaluated on the training and validation runners only (``--eval-splits train
   validation``: no selection run ever plays a held-out runner). Per method, the candidate with the
   highest mean final validation return over its seeds is chosen (`select`, which reads nothing else).
   FE: the least-squares λ (1e-3 as trained, 1e-2, 0.1, 1; coefficient statistics refit at each λ) at
   the paper's example count, 10,000 examples a reset (fixed inputs: about 10 ms a reset). The
   transformer: width and learning rate, at the paper's 200 examples.
2. ``--stage final``: the chosen FE and transformer, each also at the other's example count where it
   fits (FE at 200; the transformer at 1,000: at 10,000 one forward pass takes 1.5 s on CPU,
   ``benchmarks/tag_context_cost.py``), the paper's FE as it is (λ as trained, 10,000 examples), the
   one-hot runner id and no context, ``--seeds`` seeds each (5 for the issue), evaluated on every split;
   the held-out comparisons with per-runner paired bootstrap intervals.

Both stages are resumable and spread over sittings like ``benchmarks.tag`` (``--work-dir``,
``--max-new-runs``); ``tag_selection.json`` says what is finished. A run is the tag study's agent
(``benchmarks.tag.TAG_AGENT``, the paper's PPO settings) at 1e6 steps: 7-50 minutes on one core here.

Usage::

    python -m benchmarks.tag_selection --stage select --work-dir runs/tag_v2 --jobs 2
    python -m benchmarks.tag_selection --stage final --seeds 5 --work-dir runs/tag_v2 --jobs 2
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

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
from benchmarks._output import command, machine, write_json
from benchmarks._report import task_intervals
from benchmarks.tag import SCALES, TAG_AGENT, TAG_SCRIPTS

ENV_ID = "fe/TagPO-v2"
SELECTION_SPLITS = ("train", "validation")
FE_10K = ["--context", "fe", "--n-example-points", "10000", "--example-inputs", "fixed"]
LR_3E4 = ["--learning-rate", "3e-4"]
TRANSFORMER_200 = ["--context", "transformer", "--episode-minibatches", "--n-example-points", "200"]

# method: {candidate: the candidate's own flags}; the same number of candidates for every method.
CANDIDATES: dict[str, dict[str, list[str]]] = {
    "fe": {
        "fe_lambda_1e-3": FE_10K,
        "fe_lambda_1e-2": [*FE_10K, "--encoder-regularization", "0.01"],
        "fe_lambda_1e-1": [*FE_10K, "--encoder-regularization", "0.1"],
        "fe_lambda_1": [*FE_10K, "--encoder-regularization", "1"],
    },
    "transformer": {
        "transformer_w64_lr1e-4": [*TRANSFORMER_200],
        "transformer_w64_lr3e-4": [*TRANSFORMER_200, *LR_3E4],
        "transformer_w128_lr1e-4": [*TRANSFORMER_200, "--transformer-d-model", "128"],
        "transformer_w32_lr3e-4": [*TRANSFORMER_200, "--transformer-d-model", "32", *LR_3E4],
    },
}  # fmt: skip


def script_of(flags: list[str]) -> str:
    return TAG_SCRIPTS["transformer"] if "transformer" in flags else TAG_AGENT[0]


def agent_command(scale_name: str, splits: tuple[str, ...] | None) -> list[str]:
    """The tag study's agent on v2 at a scale; ``splits`` limits the evaluation splits played."""
    scale = SCALES[scale_name]
    cmd = [TAG_AGENT[0], "--env-id", ENV_ID, *TAG_AGENT[3:]]
    cmd += [
        "--total-timesteps", str(scale.total_timesteps), "--eval-every", str(scale.eval_every),
        "--eval-episodes", str(scale.eval_episodes), "--eval-rounds", str(scale.eval_rounds),
    ]  # fmt: skip
    return cmd + (["--eval-splits", *splits] if splits else [])


def selection_spec(scale_name: str, seeds: list[int]) -> list[tuple[str, int, list[str]]]:
    """Every selection run: (candidate, seed, command); validation and training runners only."""
    base = agent_command(scale_name, SELECTION_SPLITS)
    return [
        (name, seed, [script_of(flags), *base[1:], *flags])
        for seed in seeds
        for candidates in CANDIDATES.values()
        for name, flags in candidates.items()
    ]


def select(summaries: dict[str, dict[int, dict]]) -> dict[str, Any]:
    """Per method, the candidate with the highest mean final validation return (ties: the first listed).

    Reads ``summary["eval"]["validation"]["return"]`` and nothing else of a run. A method is chosen only
    when every candidate has the same seeds finished (equal budgets).
    """
    out: dict[str, Any] = {}
    for method, candidates in CANDIDATES.items():
        seeds = [sorted(summaries.get(name, {})) for name in candidates]
        validation = {
            name: [float(summaries[name][s]["eval"]["validation"]["return"]) for s in sorted(summaries[name])]
            for name in candidates
            if summaries.get(name)
        }
        means = {name: float(np.mean(v)) for name, v in validation.items()}
        complete = bool(seeds[0]) and all(s == seeds[0] for s in seeds)
        out[method] = {
            "validation_return": validation,
            "validation_mean": means,
            "seeds": seeds[0] if complete else None,
            "chosen": max(means, key=means.get) if complete else None,
        }
    return out


def final_variants(chosen: dict[str, str]) -> dict[str, tuple[str, list[str]]]:
    """The final stage's variants: (label, flags)."""
    fe, transformer = CANDIDATES["fe"][chosen["fe"]], CANDIDATES["transformer"][chosen["transformer"]]
    paper = CANDIDATES["fe"]["fe_lambda_1e-3"]

    def at(flags: list[str], n: str) -> list[str]:
        i = flags.index("--n-example-points")
        return [*flags[: i + 1], n, *flags[i + 2 :]]

    fe_name, tf_name = chosen["fe"], chosen["transformer"]
    return {
        "fe_selected": (f"PPO + FE, chosen on validation ({fe_name}, 10,000 examples)", fe),
        "fe_selected_200": (f"PPO + FE, {fe_name} at 200 examples", at(fe, "200")),
        "fe_paper": ("PPO + FE (paper's method: λ as trained, 10,000 examples)", paper),
        "transformer_selected": (f"PPO + transformer, chosen on validation ({tf_name})", transformer),
        "transformer_selected_1000": (f"PPO + transformer, {tf_name} at 1,000", at(transformer, "1000")),
        "oracle": ("PPO + one-hot runner id", ["--context", "oracle"]),
        "none": ("PPO (no context)", ["--context", "none"]),
    }  # fmt: skip


FINAL_COMPARISONS = [
    ("fe_selected", "oracle"), ("fe_selected", "none"), ("fe_selected", "transformer_selected"),
    ("fe_selected_200", "transformer_selected"), ("fe_paper", "none"), ("transformer_selected", "none"),
    ("fe_selected", "fe_selected_200"), ("transformer_selected_1000", "transformer_selected"),
]  # fmt: skip


def main() -> None:
    parser = main_arguments(__doc__.splitlines()[0], list(SCALES))
    parser.add_argument("--stage", choices=["select", "final"], required=True)
    args = parser.parse_args()
    seeds = list(range(1, (args.seeds or SCALES[args.scale].seeds) + 1))
    suffix = "" if args.scale == "cpu" else f"_{args.scale}"
    out_dir = Path(args.out_dir)
    out_path = out_dir / f"tag_selection{suffix}.json"
    payload = json.loads(out_path.read_text()) if out_path.exists() else {}
    work_dir, temporary = work_folder(args.work_dir)
    finished = out_dir / "finished" / f"tag_selection{suffix}"
    start = time.time()
    if args.stage == "select":
        spec = selection_spec(args.scale, seeds)
        names = [name for candidates in CANDIDATES.values() for name in candidates]
        summaries = run_agents(
            spec, work_dir, args.jobs, finished, args.max_new_runs, only_variants(parser, args.only, names)
        )
        payload["selection"] = {
            "scale": asdict(SCALES[args.scale]),
            "agent_command": shell_line(agent_command(args.scale, SELECTION_SPLITS)),
            "candidates": CANDIDATES,
            "missing": missing_runs(spec, summaries),
            **select(summaries),
        }
    else:
        selection = payload.get("selection", {})
        chosen = {method: selection.get(method, {}).get("chosen") for method in CANDIDATES}
        if None in chosen.values() or selection.get("missing"):
            parser.error(f"the selection is not finished ({out_path}): run --stage select first")
        variants = final_variants(chosen)
        base = agent_command(args.scale, None)
        spec = [
            (name, seed, [script_of(flags), *base[1:], *flags])
            for seed in seeds
            for name, (_, flags) in variants.items()
        ]
        summaries = run_agents(
            spec, work_dir, args.jobs, finished, args.max_new_runs, only_variants(parser, args.only, variants)
        )
        splits = ["train", "validation", "test"]
        payload["final"] = {
            "seeds": seeds,
            "missing": missing_runs(spec, summaries),
            "variants": {
                name: collect_variant(summaries[name], splits, ["return"], label, flags)
                for name, (label, flags) in variants.items()
                if summaries.get(name)
            },
            "intervals": task_intervals(
                {name: summaries[name] for name in variants if summaries.get(name)},
                ["test"],
                "return/runner_",
                FINAL_COMPARISONS,
            ),
        }
    payload["meta"] = {
        **machine(),
        "command": command("benchmarks.tag_selection"),
        "wall_s": time.time() - start,
    }
    write_json(str(out_path), payload)
    finish(work_dir, temporary)
    print(f"wrote {out_path}")


if __name__ == "__main__":
    main()
