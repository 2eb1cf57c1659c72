"""Command line of ``python -m benchmarks.sysid`` (see the package docstring)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from typing import Any

import torch

import benchmarks.sysid
from benchmarks import _output
from benchmarks._output import RESULTS
from benchmarks.sysid.cache import RunCache
from benchmarks.sysid.config import (
    ALL_LABELS,
    BUDGET_MODELS,
    BUDGETS,
    CONTROLS,
    SCALES,
    budget_scale,
    load_data,
    max_evaluation_examples,
    query_start,
)
from benchmarks.sysid.report import write_figures
from benchmarks.sysid.training import ABLATIONS, run_ablation, run_main, train_seed


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Runs the comparison or an ablation (or redraws a result) and writes its files; returns the payload."""
    parser = argparse.ArgumentParser(description=benchmarks.sysid.__doc__.split("\n")[0])
    parser.add_argument("--scale", choices=sorted(SCALES), default="cpu")
    parser.add_argument("--device", default="cpu", help="torch device, e.g. cuda")
    parser.add_argument("--seeds", type=int, default=3, help="number of seeds (0, 1, ...)")
    parser.add_argument("--steps", type=int, default=None, help="override the scale's number of steps")
    parser.add_argument(
        "--points",
        type=int,
        default=None,
        help="override the scale's number of shared (state, action) inputs per function (the paper had "
        "200,000; the cpu scale 20,000)",
    )
    parser.add_argument(
        "--ablation",
        choices=sorted(ABLATIONS),
        default=None,
        help="run this ablation (over k or over example points) instead",
    )
    parser.add_argument(
        "--budget",
        choices=sorted(BUDGETS),
        default="equal_data",
        help="data per step: equal_data (the scale's, every model alike) or paper_data (the FE on the "
        "paper's 5,000 examples per function, the transformer on 200, trained until converged; "
        "benchmarks.sysid.config.BUDGETS)",
    )
    parser.add_argument(
        "--models",
        default=None,
        help="comma-separated subset of the comparison's models (mlp is always included); default: the "
        f"budget's ({', '.join(f'{b}: {len(m)} models' for b, m in BUDGET_MODELS.items())}), controls "
        f"{', '.join(CONTROLS)} included",
    )
    parser.add_argument(
        "--eval-examples",
        default=None,
        metavar="1000,5000",
        help="also score every FE with each of these numbers of evaluation examples per held-out function "
        "(JSON key evaluation_examples); 'max' is every input outside the evaluation queries",
    )
    parser.add_argument(
        "--partial",
        action="store_true",
        help="write the result from the unfinished runs' checkpoints as they are, marked partial",
    )
    parser.add_argument("--out-dir", default=str(RESULTS))
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest on a busy CPU)")
    parser.add_argument(
        "--cache-dir",
        default=str(_output.ROOT / "runs" / "sysid_cache"),
        help="trained models of finished (scale, model, seed, steps) runs, loaded instead of retrained; "
        "'' keeps none",
    )
    parser.add_argument(
        "--train-seeds",
        default=None,
        metavar="0,2",
        help="only train these seeds into the cache and write no result (run several in parallel, then "
        "once without this to collect them)",
    )
    parser.add_argument(
        "--replot",
        metavar="JSON",
        default=None,
        help="redraw the figure (and table) of a result file, without training",
    )
    args = parser.parse_args(argv)
    if args.replot:
        with open(args.replot) as f:
            payload = json.load(f)
        write_figures(payload, args.replot[: -len(".json")])
        return payload
    asked = (args.models or ",".join(BUDGET_MODELS[args.budget])).split(",")
    names = ["mlp"] + [n for n in ALL_LABELS if n in asked and n != "mlp"]
    unknown = set(asked) - set(ALL_LABELS)
    if unknown:
        parser.error(f"unknown model(s) {sorted(unknown)}; choose from {list(ALL_LABELS)}")
    torch.set_num_threads(args.threads)
    try:
        scale = budget_scale(args.scale, args.budget)
    except ValueError as error:
        parser.error(str(error))
    if args.points is not None:
        needed = max(scale.eval_examples, query_start(scale)) + scale.eval_queries
        if args.points < needed:
            parser.error(
                f"--points must be at least {needed} at --scale {args.scale} (its evaluation draws "
                f"{scale.eval_examples} examples and {scale.eval_queries} queries from the inputs); "
                f"got {args.points}"
            )
        scale = dataclasses.replace(scale, n_points=args.points)
    points_tag = f"_{args.points}points" if args.points is not None else ""  # in the file names
    start, load_start = time.perf_counter(), os.getloadavg()[0]
    seeds = list(range(args.seeds))
    data, collect_s = load_data(scale, args.device, args.cache_dir or None)
    n_steps = args.steps or (scale.ablation_steps if args.ablation else scale.n_steps)
    budget_tag = "" if args.budget == "equal_data" else f"_{args.budget}"
    cache = RunCache(args.cache_dir or None, f"{args.scale}_{scale.n_points}points{budget_tag}")
    counts = None
    if args.eval_examples:
        most = max_evaluation_examples(data, scale)
        counts = [most if c == "max" else int(c) for c in args.eval_examples.split(",")]
        if max(counts) > most:
            parser.error(f"--eval-examples: at most {most} inputs lie outside the evaluation queries")
    if args.train_seeds is not None:
        if args.ablation:
            parser.error("--train-seeds trains the comparison's models, not an ablation")
        for seed in (int(s) for s in args.train_seeds.split(",")):
            train_seed(data, scale, seed, args.device, n_steps, names, cache, args.partial)
        print(f"trained seeds {args.train_seeds} into {args.cache_dir}")
        return {}
    if args.ablation:
        result = run_ablation(args.ablation, data, scale, seeds, args.device, n_steps)
    else:
        result = run_main(data, scale, seeds, args.device, n_steps, names, cache, counts, args.partial)
    # Only the default run of a scale writes the canonical file names; variants say what they changed.
    suffix = ("" if args.scale == "cpu" else f"_{args.scale}") + budget_tag
    suffix += (f"_{n_steps}steps" if args.steps else "") + points_tag
    default_names = ["mlp"] + [n for n in ALL_LABELS if n in BUDGET_MODELS[args.budget] and n != "mlp"]
    suffix += "" if args.ablation or names == default_names else "_" + "-".join(names)
    suffix += "_partial" if args.partial else ""
    stem = os.path.join(args.out_dir, (f"ablation_{args.ablation}" if args.ablation else "sysid") + suffix)
    meta = {
        **_output.machine(),
        "torch_threads": torch.get_num_threads(),
        "device": args.device,
        "scale": args.scale,
        "n_steps": n_steps,
        "budget": args.budget,
        "partial": args.partial,
        "load_average_start": load_start,
        "load_average_end": os.getloadavg()[0],
        "command": _output.command("benchmarks.sysid", argv),
        "wall_s": round(time.perf_counter() - start, 1),
        "collect_s": round(collect_s, 1),
    }
    payload = {
        "meta": meta,
        "scale": dataclasses.asdict(scale),
        "data": {
            "train_functions": int(data.y["train"].shape[0]),
            "test_functions": int(data.y["test"].shape[0]),
            "ood_functions": int(data.y["ood"].shape[0]),
            "points_per_function": int(data.x.shape[0]),
            "y_std": data.y_std.tolist(),
        },
        "seeds": seeds,
        **({"ablation_steps": n_steps} if args.ablation else {}),
        **result,
    }
    _output.write_json(stem + ".json", payload)
    write_figures(payload, stem)
    print(f"wrote {stem}.json ({meta['wall_s']:.0f} s)")
    return payload


if __name__ == "__main__":
    main()
