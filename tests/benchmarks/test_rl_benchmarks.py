"""benchmarks.tag and benchmarks.pacman run the agents end to end and write what they document."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SPLITS = ("train", "test")


def finite(value) -> bool:
    return isinstance(value, int | float) and math.isfinite(value)


def run(module: str, out_dir: Path, *args: str) -> None:
    completed = subprocess.run(
        [sys.executable, "-m", f"benchmarks.{module}", "--scale", "tiny", "--out-dir", str(out_dir), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert completed.returncode == 0, (completed.stdout + completed.stderr)[-3000:]


def check_variant(result: dict, metrics: tuple[str, ...], n_seeds: int) -> None:
    assert result["steps"] > 0
    assert len(result["wall_time_s"]) == n_seeds and all(w > 0 for w in result["wall_time_s"])
    curve = result["curve"]
    assert curve["steps"] == sorted(curve["steps"]) and curve["steps"][-1] == result["steps"]
    for split in SPLITS:
        for metric in metrics:
            values = result["final"][split][metric]
            assert len(values) == n_seeds and all(finite(v) for v in values), (split, metric, values)
            summary = result["final"][split][f"{metric}_summary"]
            assert set(summary) == {"median", "min", "max"} and all(finite(v) for v in summary.values())
            assert summary["min"] <= summary["median"] <= summary["max"]
            rows = curve[split][metric]
            assert len(rows) == n_seeds and all(len(row) == len(curve["steps"]) for row in rows)
            assert all(finite(v) for row in rows for v in row)
            # The curve ends at the final evaluation.
            assert [row[-1] for row in rows] == values


def check_outputs(out_dir: Path, stem: str, variants: set[str], metrics: tuple[str, ...]) -> dict:
    payload = json.loads((out_dir / f"{stem}.json").read_text())
    assert {"meta", "scale", "seeds", "agent_command", "variants", "paper"} <= set(payload)
    assert set(payload["variants"]) == variants
    for result in payload["variants"].values():
        check_variant(result, metrics, len(payload["seeds"]))
    assert (out_dir / f"{stem}.png").stat().st_size > 10_000
    table = (out_dir / f"{stem}.md").read_text()
    assert table.count("\n| ") >= len(variants) + 1 and "Against the paper" in table
    return payload


@pytest.mark.slow
def test_tag_tiny_and_resume(tmp_path):
    """Writes its outputs; a second run with the same --work-dir reads the summaries instead of training."""
    work = tmp_path / "work"
    run("tag", tmp_path / "first", "--work-dir", str(work))
    first = check_outputs(tmp_path / "first", "tag_tiny", {"none", "oracle", "fe"}, ("return",))
    assert len(first["seeds"]) == 2
    stamps = {p.name: p.stat().st_mtime_ns for p in work.glob("*.json")}
    assert len(stamps) == 6
    run("tag", tmp_path / "second", "--work-dir", str(work))
    assert {p.name: p.stat().st_mtime_ns for p in work.glob("*.json")} == stamps
    second = json.loads((tmp_path / "second" / "tag_tiny.json").read_text())
    assert second["variants"] == first["variants"]


@pytest.mark.slow
def test_pacman_tiny(tmp_path):
    run("pacman", tmp_path)
    variants = {"none", "oracle", "fe_plain", "fe_psi"}
    check_outputs(tmp_path, "pacman_tiny", variants, ("success_rate", "final_distance", "return"))
