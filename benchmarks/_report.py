"""Figures and Markdown tables of agent benchmark results over seeds (median, min–max)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from benchmarks._output import pyplot, save_figure


def plot_curves(
    variants: dict[str, dict], splits: list[str], metrics: dict[str, str], title: str, path: Path
) -> None:
    """Median over seeds against steps, min–max shaded; one column per split, one row per metric."""
    plt = pyplot()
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
    """``median [min, max]``."""
    return f"{summary['median']:.{digits}f} [{summary['min']:.{digits}f}, {summary['max']:.{digits}f}]"


def results_table(variants: dict[str, dict], splits: list[str], metrics: dict[str, tuple[str, int]]) -> str:
    """Markdown table: one row per variant, median [min, max] over seeds of each split × metric."""
    header = ["variant", *(f"`{split}` {name}" for split in splits for name, _ in metrics.values())]
    header += ["seeds", "steps", "wall per run (median)"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for result in variants.values():
        cells = [result["label"]]
        for split in splits:
            for metric, (_, digits) in metrics.items():
                cells.append(fmt_summary(result["final"][split][f"{metric}_summary"], digits))
        cells += [
            str(len(result["wall_time_s"])),
            f"{result['steps']:,}",
            f"{result['wall_time_summary']['median']:.0f} s",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def per_task_scores(runs: dict[int, dict], split: str, prefix: str) -> np.ndarray | None:
    """(seeds, tasks): each seed's final score on every task of ``split``, read from its summary's
    ``eval[split]`` keys ``<prefix><task>`` (tag: ``return/runner_<i>``), tasks in one order for all.
    None when a summary lacks them."""
    names = None
    rows = []
    for seed in sorted(runs):
        metrics = runs[seed]["eval"][split]
        keys = sorted((k for k in metrics if k.startswith(prefix)), key=lambda k: int(k.rsplit("_", 1)[1]))
        if not keys or (names is not None and keys != names):
            return None
        names = keys
        rows.append([float(metrics[k]) for k in keys])
    return np.asarray(rows)


def task_intervals(
    summaries: dict[str, dict[int, dict]],
    splits: list[str],
    prefix: str,
    comparisons: list[tuple[str, str]],
    min_seeds: int = 3,
) -> dict:
    """IQM over seeds x tasks with a stratified-bootstrap 95 % interval per variant and split, and the
    paired IQM difference (tasks drawn together) for each comparison ``(x, y)``, both through
    ``fe_envs.evaluation``. Variants with fewer than ``min_seeds`` seeds are left out (an interval over
    one seed's tasks says nothing about another seed)."""
    from fe_envs.evaluation import iqm, paired_difference, probability_of_improvement

    scores = {
        name: {split: per_task_scores(runs, split, prefix) for split in splits}
        for name, runs in summaries.items()
        if len(runs) >= min_seeds
    }
    out: dict = {"min_seeds": min_seeds, "iqm": {}, "paired": []}
    for name, by_split in scores.items():
        found = {s: iqm(a) for s, a in by_split.items() if a is not None}
        if found:  # summaries written before the per-task keys existed have none
            out["iqm"][name] = found
    for x, y in comparisons:
        for split in splits:
            a, b = scores.get(x, {}).get(split), scores.get(y, {}).get(split)
            if a is None or b is None:
                continue
            out["paired"].append(
                {"x": x, "y": y, "split": split, **paired_difference(a, b),
                 "probability_of_improvement": probability_of_improvement(a, b)}
            )  # fmt: skip
    return out


def intervals_markdown(
    intervals: dict, labels: dict[str, str], splits: list[str], digits: int = 2, tasks: str = "tasks"
) -> str:
    """Two Markdown tables: each variant's IQM [95 % interval] per split, and the paired comparisons
    (``tasks``: what a task is called in the header, e.g. runners)."""
    f = f".{digits}f"
    lines = ["| variant | " + " | ".join(f"`{s}` IQM [95 % CI]" for s in splits) + " |"]
    lines.append("|" + "---|" * (len(splits) + 1))
    for name, by_split in intervals["iqm"].items():
        cells = [f"{by_split[s]['iqm']:{f}} [{by_split[s]['low']:{f}}, {by_split[s]['high']:{f}}]"
                 if s in by_split else "—" for s in splits]  # fmt: skip
        lines.append(f"| {labels.get(name, name)} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"| comparison | split | IQM difference [95 % CI] | {tasks} better | P(improvement) [95 % CI] |",
    ]
    lines.append("|---|---|---|---|---|")
    for row in intervals["paired"]:
        p = row["probability_of_improvement"]
        lines.append(
            f"| {row['x']} − {row['y']} | `{row['split']}` | {row['difference']:+{f}} [{row['low']:+{f}}, "
            f"{row['high']:+{f}}] | {100 * row['fraction_better']:.0f} % | {p['probability']:.2f} "
            f"[{p['low']:.2f}, {p['high']:.2f}] |"
        )
    return "\n".join(lines)
