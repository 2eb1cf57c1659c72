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
