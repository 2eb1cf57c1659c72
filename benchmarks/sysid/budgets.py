"""The comparison at each data budget side by side, and the goals of issue 29, from the result files.

Usage:
    python -m benchmarks.sysid.budgets [--results benchmarks/results]

Reads ``sysid.json`` (``--budget equal_data``: every model on 10 functions × (200 + 200) points a step)
and ``sysid_paper_data.json`` (or, while that run is unfinished, ``sysid_paper_data_partial.json``),
writes their summaries into ``sysid.json`` under ``budgets`` (the old keys are left as they are) and the
table into ``sysid_budgets.md``. Run it again after either result is rewritten.

JSON key ``budgets``: {name: {file, partial, seeds, steps_trained, paper_steps, per_step (functions,
fe_examples, queries, transformer_examples, transformer_queries, points_per_step), evaluation_examples,
models: {name: {label, test_mse, test_mse_new_states, ood_mse (medians over seeds), converged,
last_fifth_gain, steps_trained}}, goals: {name: {what, value, target, met}}}}
"""

from __future__ import annotations

import argparse
import json
import os
from typing import Any

from benchmarks import _output
from benchmarks._output import RESULTS
from benchmarks.sysid.config import CONTROLS

PAPER_STEPS = 1000
# The goals of issue 29, each a ratio that must not exceed its target.
GOALS = {
    "inner_product_to_transformer": ("FE (inner product) held-out MSE / transformer's", 0.8),
    "inner_product_to_transformer_new_states": ("the same at new states", 0.8),
    "least_squares_to_transformer": ("FE (least squares) held-out MSE / transformer's", 0.5),
    "least_squares_to_transformer_new_states": ("the same at new states", 0.5),
    "best_fe_rollout_100_to_mlp": ("best FE's 100-step rollout error / MLP's", 0.5),
}


def budget_summary(payload: dict[str, Any], file: str) -> dict[str, Any]:
    """One budget's data per step, length, per-model figures and goals, from its result payload."""
    scale, models = payload["scale"], payload["models"]

    def median(name: str, key: str) -> float:
        return models[name][f"{key}_summary"]["median"]

    rows = {
        name: {
            "label": m["label"],
            "test_mse": median(name, "test_mse"),
            "test_mse_new_states": median(name, "test_mse_new_states"),
            "ood_mse": median(name, "ood_mse"),
            "converged": m["converged"]["converged"],
            "last_fifth_gain": m["converged"]["last_fifth_gain"],
            # Older results (every run 1,000 steps) did not record it: their curves' last step.
            "steps_trained": m.get("steps_trained", [m["curve"]["steps"][-1]] * len(m["test_mse"])),
        }
        for name, m in models.items()
    }
    rollout = payload["rollout"]["error_at_horizon_to_mlp"]
    fe_design = [n for n in models if n.startswith("fe_") and n not in CONTROLS]
    best = min(fe_design, key=lambda n: rollout[n])
    values = {
        "inner_product_to_transformer": median("fe_inner_product", "test_mse")
        / median("transformer", "test_mse"),
        "inner_product_to_transformer_new_states": median("fe_inner_product", "test_mse_new_states")
        / median("transformer", "test_mse_new_states"),
        "least_squares_to_transformer": median("fe_least_squares", "test_mse")
        / median("transformer", "test_mse"),
        "least_squares_to_transformer_new_states": median("fe_least_squares", "test_mse_new_states")
        / median("transformer", "test_mse_new_states"),
        "best_fe_rollout_100_to_mlp": rollout[best],
    }
    goals = {
        key: {"what": what, "value": values[key], "target": target, "met": bool(values[key] <= target)}
        for key, (what, target) in GOALS.items()
    }
    goals["best_fe_rollout_100_to_mlp"]["model"] = best
    tf_points = scale["tf_examples"] + scale["tf_queries"]
    return {
        "file": file,
        "partial": bool(payload["meta"].get("partial", False)),
        "seeds": payload["seeds"],
        "steps_trained": max(max(r["steps_trained"]) for r in rows.values()),
        "paper_steps": PAPER_STEPS,
        "per_step": {
            "functions": scale["functions_per_step"],
            "fe_examples": scale["n_examples"],
            "queries": scale["n_queries"],
            "transformer_examples": scale["tf_examples"],
            "transformer_queries": scale["tf_queries"],
            "points_per_step": {
                "fe": scale["functions_per_step"] * (scale["n_examples"] + scale["n_queries"]),
                "transformer": scale["functions_per_step"] * tf_points,
                "paper_fe": 100 * (5000 + 45_000),
            },
        },
        "evaluation_examples": {"fe": scale["eval_examples"], "transformer": scale["tf_examples"]},
        "models": rows,
        "goals": goals,
        **({f"at_{PAPER_STEPS}_steps": at} if (at := at_paper_steps(payload)) else {}),
        **({"evaluation_examples_study": study} if (study := examples_table(payload)) else {}),
    }


def at_paper_steps(payload: dict[str, Any]) -> dict[str, Any]:
    """Held-out MSE (median over seeds) of every model at the paper's 1,000 steps, per evaluation count."""
    key = f"at_{PAPER_STEPS}_steps"
    return {
        name: {count: scores[count]["test_summary"]["median"] for count in scores}
        for name, m in payload["models"].items()
        if (scores := m.get(key))
    }


def examples_table(payload: dict[str, Any]) -> dict[str, Any]:
    """Held-out MSE (median over seeds) per model and number of evaluation examples after training."""
    study = payload.get("evaluation_examples")
    if not study:
        return {}
    return {
        "counts": study["counts"],
        "models": {
            name: {
                count: {
                    split: entry[count][f"{split}_summary"]["median"]
                    for split in ("test", "new_states", "ood")
                }
                for count in entry
                if count != "label"
            }
            for name, entry in study["models"].items()
        },
    }


def markdown(budgets: dict[str, dict[str, Any]]) -> str:
    names = list(budgets)
    lines = [
        "System identification at two data budgets (held-out MSE in Δobs / training std, median over seeds;",
        "*steps* is the run's length beside the paper's 1,000).",
        "",
        "| budget | per step | FE evaluated on | steps (paper 1,000) | seeds | partial |",
        "|---|---|---|---|---|---|",
    ]
    for name in names:
        b, p = budgets[name], budgets[name]["per_step"]
        lines.append(
            f"| {name} | {p['functions']} functions × (FE {p['fe_examples']:,} examples + {p['queries']:,} "
            f"queries; transformer {p['transformer_examples']} + {p['transformer_queries']}) | "
            f"{b['evaluation_examples']['fe']:,} examples | {b['steps_trained']:,} | {len(b['seeds'])} | "
            f"{'yes' if b['partial'] else 'no'} |"
        )
    lines += [
        "",
        "| model | "
        + " | ".join(f"{n}: held out | new states | OOD | converged (last-fifth gain)" for n in names)
        + " |",
        "|---|" + "---|---|---|---|" * len(names),
    ]
    every = list(dict.fromkeys(m for b in budgets.values() for m in b["models"]))
    for model in every:
        cells = []
        for name in names:
            r = budgets[name]["models"].get(model)
            cells.append(
                "– | – | – | –"
                if r is None
                else f"{r['test_mse']:.4f} | {r['test_mse_new_states']:.4f} | {r['ood_mse']:.4f} | "
                f"{'yes' if r['converged'] else 'no'} ({r['last_fifth_gain']:.1%})"
            )
        label = next(b["models"][model]["label"] for b in budgets.values() if model in b["models"])
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "| goal | target | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    for key, (what, target) in GOALS.items():
        cells = []
        for name in names:
            g = budgets[name]["goals"][key]
            cells.append(f"{g['value']:.3f} ({'met' if g['met'] else 'missed'})")
        lines.append(f"| {what} | ≤ {target} | " + " | ".join(cells) + " |")
    for name in names:
        study = budgets[name].get("evaluation_examples_study")
        if not study:
            continue
        counts = [str(c) for c in study["counts"]]
        lines += [
            "",
            f"{name}: held-out MSE with more evaluation examples per function (the same functions and "
            "queries; the transformer at its own examples):",
            "",
            "| model | " + " | ".join(f"{c} examples" for c in counts) + " |",
            "|---|" + "---|" * len(counts),
        ]
        for model, scores in study["models"].items():
            cells = [f"{scores[c]['test']:.4f}" if c in scores else "–" for c in counts]
            if model in ("transformer", "mlp"):
                own = next(iter(scores))
                cells = [f"{scores[own]['test']:.4f} (at {own})"] + ["″"] * (len(counts) - 1)
            lines.append(f"| {budgets[name]['models'][model]['label']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--results", default=str(RESULTS))
    args = parser.parse_args(argv)
    files = {"equal_data": "sysid.json", "paper_data": "sysid_paper_data.json"}
    if not os.path.exists(os.path.join(args.results, files["paper_data"])):
        files["paper_data"] = "sysid_paper_data_partial.json"
    budgets = {}
    for name, file in files.items():
        path = os.path.join(args.results, file)
        if os.path.exists(path):
            with open(path) as f:
                budgets[name] = budget_summary(json.load(f), file)
    main_path = os.path.join(args.results, "sysid.json")
    with open(main_path) as f:
        payload = json.load(f)
    payload["budgets"] = budgets
    _output.write_json(main_path, payload)
    _output.write_text(os.path.join(args.results, "sysid_budgets.md"), markdown(budgets))
    print(f"wrote the budgets {sorted(budgets)} into {main_path} and sysid_budgets.md")
    return budgets


if __name__ == "__main__":
    main()
