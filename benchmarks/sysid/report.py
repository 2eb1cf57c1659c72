"""The figures and the Markdown table of a sysid result."""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmarks._output import pyplot, save_figure, write_text
from benchmarks.sysid.config import CONTROLS, ENV_ID

COLOURS = {
    "mlp": "tab:gray",
    "transformer": "tab:red",
    "fe_inner_product": "tab:blue",
    "fe_inner_product_ortho": "tab:purple",
    "fe_least_squares": "tab:cyan",
    "fe_mlp": "tab:green",
    "oracle": "black",
}
# The equal-data controls share their twin's colour, drawn dashed.
COLOURS.update({name: COLOURS[twin] for name, twin in CONTROLS.items()})


def line_style(model: str) -> str:
    return "--" if model in CONTROLS else "-"


def plot_curves(result: dict[str, Any], path: str, title: str) -> None:
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    panels = (("test_mse", "held-out functions"), ("ood_mse", "OOD functions (every ratio outside training)"))
    for ax, (split, name) in zip(axes, panels, strict=True):
        for model, r in result["models"].items():
            steps, values = r["curve"]["steps"], np.asarray(r["curve"][split])
            ax.plot(steps, np.median(values, 0), label=r["label"], color=COLOURS[model], ls=line_style(model))
            ax.fill_between(steps, values.min(0), values.max(0), color=COLOURS[model], alpha=0.2, lw=0)
        ax.set_yscale("log")
        ax.set_xlabel("gradient step")
        ax.set_ylabel("MSE (Δobs / training std)")
        ax.set_title(name, fontsize=10)
        ax.grid(alpha=0.3, which="both")
    axes[1].legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def plot_rollout(result: dict[str, Any], path: str, title: str) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    rollout = result["rollout"]
    horizons = np.arange(1, rollout["horizon"] + 1)
    for model, r in rollout["models"].items():
        values = np.asarray(r["error"])
        ax.plot(horizons, np.median(values, 0), label=r["label"], color=COLOURS[model], ls=line_style(model))
        ax.fill_between(horizons, values.min(0), values.max(0), color=COLOURS[model], alpha=0.2, lw=0)
    if "chaos_floor" in rollout:
        floor = rollout["chaos_floor"]
        ax.plot(horizons, floor["error"], color="tab:orange", ls="--",
                label=f"true dynamics, start {floor['epsilon_state_std']:g} std off")  # fmt: skip
    ax.set_yscale("log")
    ax.set_xlabel("rollout step (true actions)")
    ax.set_ylabel("state error ((ŝ − s) / std(s))², median")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(
        title + f"; {rollout['functions']} held-out functions × {rollout['starts']} starts", fontsize=8
    )
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def plot_ablation(result: dict[str, Any], path: str, title: str) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.2))
    values, reference = result["values"], result["transformer"]["summary"]
    for name, r in result["models"].items():
        med = [s["median"] for s in r["summary"]]
        low = [s["median"] - s["min"] for s in r["summary"]]
        high = [s["max"] - s["median"] for s in r["summary"]]
        ax.errorbar(
            values, med, yerr=[low, high], marker="o", capsize=3, label=r["label"], color=COLOURS[name]
        )
    ax.axhline(
        reference["median"],
        color=COLOURS["transformer"],
        ls="--",
        label=f"Transformer ({result['transformer']['examples']} examples)",
    )
    ax.axhspan(reference["min"], reference["max"], color=COLOURS["transformer"], alpha=0.1, lw=0)
    ax.set_xscale("log")
    ax.set_xticks(values, [str(v) for v in values])
    ax.minorticks_off()
    ax.set_xlabel("basis functions k (per output)" if result["axis"] == "basis" else "example points")
    ax.set_ylabel(f"held-out MSE after {result['ablation_steps']} steps")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def markdown(payload: dict[str, Any]) -> str:
    def cell(s: dict[str, float]) -> str:
        return f"{s['median']:.4f} [{s['min']:.4f}, {s['max']:.4f}]"

    meta, scale, m = payload["meta"], payload["scale"], payload["models"]
    rollout = payload["rollout"]
    lines = [
        f"System identification on {ENV_ID}, `--scale {meta['scale']}`: {payload['data']['train_functions']} "
        f"training functions, {payload['data']['test_functions']} held-out and "
        f"{payload['data']['ood_functions']} OOD functions, {payload['data']['points_per_function']} shared "
        f"points each; {steps_label(payload)} of {scale['functions_per_step']} functions × "
        f"({scale['n_examples']} examples + {scale['n_queries']} queries; transformer "
        f"{scale['tf_examples']} + {scale['tf_queries']}); FE k = {scale['n_basis']} per "
        f"output, {scale['fe_hidden']}×{scale['n_layers']}; evaluation with {scale['eval_examples']} "
        f"examples (transformer {scale['tf_examples']}) and {scale['eval_queries']} queries per function; "
        f"seeds {payload['seeds']}. MSE in Δobs / std units, median [min, max] over seeds.",
        "",
        "| model | parameters | held-out MSE | OOD MSE | MSE / transformer | held-out MSE at new states "
        f"| converged? (last-fifth gain) | {rollout['horizon']}-step rollout error / MLP "
        "| time per step / MLP (wall) | (CPU time) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in m.items():
        to_tf = (
            f"{r['test_mse_summary']['median'] / m['transformer']['test_mse_summary']['median']:.3f}"
            if "transformer" in m
            else "–"
        )
        lines.append(
            f"| {r['label']} | {r['parameters']:,} | {cell(r['test_mse_summary'])} | "
            f"{cell(r['ood_mse_summary'])} | {to_tf} | "
            f"{cell(r['test_mse_new_states_summary']) if 'test_mse_new_states_summary' in r else '–'} | "
            f"{'yes' if r['converged']['converged'] else 'no'} "
            f"({r['converged']['last_fifth_gain']:.1%}) | {rollout['error_at_horizon_to_mlp'][name]:.3f} | "
            f"{r['time_ratio_to_mlp']['median']:.2f} | "
            f"{r['cpu_time_ratio_to_mlp']['median']:.2f} |"
        )
    if "chaos_floor" in rollout:
        floor = rollout["chaos_floor"]
        lines += [
            "",
            f"Chaos floor: the true simulator started {floor['epsilon_state_std']:g} state stds off the true "
            f"start reaches {floor['at_horizon_to_mlp']:.3f}× the MLP's error at step {rollout['horizon']}: "
            "a model that errs by that much at the first step cannot be expected to do better there.",
        ]
    lines.append(
        "Held-out MSE at new states: the same examples, queries at states of the state pool that no model "
        "trained on (the other columns query the dataset's shared states, held-out functions)."
    )
    transfer = payload["transfer"]["models"]
    lines += [
        "",
        "Transfer types (held-out MSE, median [min, max] over seeds): held-out functions, linear "
        "combinations a·f_i + b·f_j of two held-out functions (a, b uniform in "
        f"{payload['transfer']['coefficient_range']}), out of distribution.",
        "",
        "| model | held out | linear combinations | OOD |",
        "|---|---|---|---|",
    ]
    for r in transfer.values():
        combination = cell(r["linear_combination"]) if "linear_combination" in r else "–"
        lines.append(f"| {r['label']} | {cell(r['held_out'])} | {combination} | {cell(r['ood'])} |")
    lines += [
        "",
        f"Machine: {meta.get('cpu', '?')}, {meta['torch_threads']} torch thread(s), device "
        f"{meta['device']}; wall time {meta['wall_s']:.0f} s. Command: `{meta['command']}`.",
        "",
    ]
    return "\n".join(lines)


def steps_label(payload: dict[str, Any]) -> str:
    """'1000 steps', or for a run that stopped early or is partial '1000 steps (of at most 3000, partial)'."""
    n_steps = payload["meta"]["n_steps"]
    trained = max(
        (max(m.get("steps_trained", [n_steps])) for m in payload.get("models", {}).values()), default=n_steps
    )
    notes = [f"of at most {n_steps}"] if trained != n_steps else []
    notes += ["partial"] if payload["meta"].get("partial") else []
    return f"{trained} steps" + (f" ({', '.join(notes)})" if notes else "")


def write_figures(payload: dict[str, Any], stem: str) -> None:
    """``stem``.png, and for the comparison ``stem``.md, from a result payload."""
    meta = payload["meta"]
    steps = steps_label(payload) if "axis" not in payload else f"{meta['n_steps']} steps"
    title = f"{ENV_ID}, --scale {meta['scale']}, {steps}, {len(payload['seeds'])} seeds"
    if "axis" in payload:
        plot_ablation(payload, stem + ".png", title)
        return
    plot_curves(payload, stem + ".png", title)
    plot_rollout(payload, stem + "_rollout.png", title)
    write_text(stem + ".md", markdown(payload))
