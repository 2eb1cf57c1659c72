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


def run_agents(
    jobs_spec: list[tuple[str, int, list[str]]],
    work_dir: Path,
    jobs: int,
    finished_dir: Path | None = None,
    max_new: int | None = None,
    only: set[str] | None = None,
) -> dict:
    """Runs ``python <cmd> --seed S`` for every (variant, seed, cmd), ``jobs`` at a time, resumably.

    A study may be spread over several sittings:

    - a run whose summary is in ``finished_dir`` (default ``work_dir``) beside a ``.cmd`` file holding
      the same command line (``python <cmd> --seed S``, no paths) is finished and not run again;
    - every run checkpoints (``--save-model``) into ``work_dir/runs/<variant>__<seed>``; a run stopped
      there continues from its latest checkpoint (``--resume``) instead of starting afresh;
    - ``max_new`` starts at most that many unfinished runs this sitting, in ``jobs_spec`` order, and
      ``only`` (variant names) starts only those variants' runs; finished runs of any variant are read.

    Each process is niced and limited to one thread. Returns {variant: {seed: summary}} for the runs
    that are finished; the caller says which are missing.
    """
    finished_dir = Path(finished_dir or work_dir)
    finished_dir.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    summaries: dict[str, dict[int, dict]] = {}
    pending = []
    for variant, seed, cmd in jobs_spec:
        summary_path = finished_dir / f"{variant}__{seed}.json"
        line = shell_line([*cmd, "--seed", str(seed)])
        command_path = summary_path.with_suffix(".cmd")
        if summary_path.exists() and command_path.exists() and command_path.read_text().strip() == line:
            summaries.setdefault(variant, {})[seed] = json.loads(summary_path.read_text())
            print(f"finished before: {variant} seed {seed} ({summary_path})", flush=True)
        else:
            pending.append((variant, seed, cmd, summary_path, line))
    if only is not None:
        pending = [job for job in pending if job[0] in only]
    if max_new is not None:
        pending = pending[:max_new]
    running: list[tuple[str, int, subprocess.Popen, Path, Path, str, Any]] = []
    while pending or running:
        while pending and len(running) < jobs:
            variant, seed, cmd, summary_path, line = pending.pop(0)
            name = f"{variant}__{seed}"
            runs_dir, partial = work_dir / "runs" / name, work_dir / f"{name}.json"
            argv = [sys.executable, *cmd, "--seed", str(seed), "--torch-threads", "1", "--save-model",
                    "--runs-dir", str(runs_dir), "--summary-path", str(partial)]  # fmt: skip
            checkpoint = latest_checkpoint(runs_dir, work_dir / f"{name}.cmd", line)
            if checkpoint is not None:
                argv += ["--resume", str(checkpoint)]
            write_text(work_dir / f"{name}.cmd", line)
            log = open(work_dir / f"{name}.log", "a")  # noqa: SIM115 (closed when it ends)
            how = f"resume ({checkpoint})" if checkpoint else "start"
            print(f"[{time.strftime('%H:%M:%S')}] {how} {variant} seed {seed}", flush=True)
            process = subprocess.Popen(
                argv, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, preexec_fn=lambda: os.nice(10)
            )
            running.append((variant, seed, process, partial, summary_path, line, log))
        time.sleep(0.2)
        for item in list(running):
            variant, seed, process, partial, summary_path, line, log = item
            if process.poll() is None:
                continue
            running.remove(item)
            log.close()
            if process.returncode != 0:
                for other in running:
                    other[2].kill()
                tail = Path(log.name).read_text()[-3000:]
                raise RuntimeError(f"{variant} seed {seed} failed (exit {process.returncode}):\n{tail}")
            result = json.loads(partial.read_text())
            write_text(summary_path, json.dumps(result, separators=(",", ":")) + "\n")  # kept in git: compact
            write_text(summary_path.with_suffix(".cmd"), line)
            summaries.setdefault(variant, {})[seed] = result
            wall = result["wall_time_s"]
            print(f"[{time.strftime('%H:%M:%S')}] done  {variant} seed {seed} ({wall:.0f} s)", flush=True)
    return summaries


def latest_checkpoint(runs_dir: Path, command_path: Path, line: str) -> Path | None:
    """The newest ``checkpoint.pt`` under ``runs_dir`` if it was written by the same command line."""
    if not command_path.exists() or command_path.read_text().strip() != line:
        return None
    found = sorted(runs_dir.glob("*/checkpoint.pt"), key=lambda p: p.stat().st_mtime)
    return found[-1] if found else None


def missing_runs(jobs_spec: list[tuple[str, int, list[str]]], summaries: dict) -> list[str]:
    """``"<variant> seed <S>"`` for every run of ``jobs_spec`` that has no summary yet."""
    return [f"{v} seed {s}" for v, s, _ in jobs_spec if s not in summaries.get(v, {})]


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
        "--work-dir", default=None, help="keep the runs' logs and checkpoints here (a stopped run resumes)"
    )
    parser.add_argument(
        "--max-new-runs", type=int, default=None, help="start at most this many unfinished runs this sitting"
    )
    parser.add_argument(
        "--only", default=None, metavar="A,B", help="start only these variants' runs this sitting"
    )
    return parser


def only_variants(parser: argparse.ArgumentParser, only: str | None, variants) -> set[str] | None:
    """The variant names of ``--only A,B`` (None: all); an unknown name is a usage error that lists them."""
    if only is None:
        return None
    names = set(only.split(","))
    unknown = sorted(names - set(variants))
    if unknown:
        parser.error(f"--only: unknown variant(s) {unknown}; choose from {list(variants)}")
    return names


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
