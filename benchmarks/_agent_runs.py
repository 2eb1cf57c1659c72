"""Launching the agents as benchmark runs: niced subprocesses, resumable, their JSON summaries gathered.

Used by ``benchmarks.tag`` and ``benchmarks.pacman``: each run is ``python agents/<agent>.py ... --seed S
--summary-path ...``; ``collect_variant`` turns one variant's summaries over seeds into the result
layout those benchmarks write (final metrics per split, wall times, learning curves).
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
from pathlib import Path
from typing import Any

from benchmarks._output import RESULTS, ROOT, write_text
from benchmarks._timing import summary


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
            write_text(command_path, " ".join(argv))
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


def collect_variant(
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
            final[split][f"{metric}_summary"] = summary(values)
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
        "wall_time_summary": summary(walls),
        "sps": [float(r["sps"]) for r in runs],
        "encoder": runs[0].get("encoder"),
        "final": final,
        "curve": curve,
    }


def shell_line(cmd: list[str]) -> str:
    """An agent's command line as a reader would type it."""
    return "python " + " ".join(cmd)


def main_arguments(description: str, scales: list[str]) -> argparse.ArgumentParser:
    """The options every agent benchmark takes (``--scale`` among ``scales``, default ``cpu``)."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--scale", choices=scales, default="cpu")
    parser.add_argument("--seeds", type=int, default=None, help="number of seeds (default: the scale's)")
    parser.add_argument("--jobs", type=int, default=2, help="runs at the same time")
    parser.add_argument("--out-dir", default=str(RESULTS))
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
    """Deletes the runs' folder if it was temporary."""
    if temporary:
        shutil.rmtree(work_dir, ignore_errors=True)
