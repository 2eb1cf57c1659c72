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
        timeout=1200,  # a hang guard: eight tiny runs take 4-5 min alone, 10+ on a machine shared by jobs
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
        check_variant(result, metrics, len(result["seeds"]))
    assert (out_dir / f"{stem}.png").stat().st_size > 10_000
    table = (out_dir / f"{stem}.md").read_text()
    assert table.count("\n| ") >= len(variants) + 1 and "Against the paper" in table
    return payload


@pytest.mark.slow
def test_tag_tiny_partial_then_complete(tmp_path):
    """A sitting limited to one run writes a partial result; the next one finishes the rest, reusing it."""
    out = tmp_path / "out"
    run("tag", out, "--work-dir", str(tmp_path / "work"), "--max-new-runs", "1")
    partial = json.loads((out / "tag_tiny.json").read_text())
    assert partial["complete"] is False and len(partial["missing"]) == 9
    assert set(partial["variants"]) == {"fe"} and partial["variants"]["fe"]["seeds"] == [1]
    finished = out / "finished" / "tag_tiny"
    stamp = (finished / "fe__1.json").stat().st_mtime_ns

    run("tag", out, "--work-dir", str(tmp_path / "work"))
    variants = {"none", "oracle", "fe", "transformer", "fe_lambda"}
    payload = check_outputs(out, "tag_tiny", variants, ("return",))
    assert payload["complete"] is True and payload["missing"] == []
    assert (finished / "fe__1.json").stat().st_mtime_ns == stamp  # reused, not run again
    assert len(list(finished.glob("*.json"))) == 10
    # The references were played on the same episodes by every variant of a seed (else it raises).
    for by_split in payload["reference"].values():
        assert set(by_split) == set(SPLITS)
        assert all(len(by_split[split]["per_seed"]) == 2 for split in SPLITS)
    assert "PARTIAL" not in (out / "tag_tiny.md").read_text()


@pytest.mark.slow
def test_pacman_tiny(tmp_path):
    run("pacman", tmp_path)
    variants = {
        "none",
        "oracle",
        "fe_plain",
        "fe",
        "her",
        "fe_mse",
        "oracle_mse",
        "her_paper_lr",
        "transformer",
    }
    payload = check_outputs(tmp_path, "pacman_tiny", variants, ("success_rate", "final_distance", "return"))
    assert payload["complete"] is True


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["fe", "her", "transformer"])
def test_pacman_paper_scale_runs_on_frames_with_the_nature_cnn(tmp_path, variant):
    """--scale paper is a GPU's job; here its commands run for a few steps with the budget overridden."""
    from benchmarks.pacman import PIXELS, SCALES, VARIANTS, variant_command

    cmd = variant_command(VARIANTS[variant], SCALES["paper"])
    assert ["--obs-type", "pixels"] == cmd[cmd.index("--obs-type") : cmd.index("--obs-type") + 2]
    assert "250000" in cmd and (variant != "fe" or all(flag in cmd for flag in PIXELS))
    tiny = ["--total-timesteps", "40", "--learning-starts", "20", "--buffer-size", "200", "--eval-every", "0"]
    tiny += ["--max-episode-steps", "5", "--gradient-steps", "2", "--train-frequency", "10"]
    summary_path = tmp_path / "summary.json"
    completed = subprocess.run(
        [sys.executable, *cmd, *tiny, "--runs-dir", str(tmp_path), "--summary-path", str(summary_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert completed.returncode == 0, completed.stderr[-3000:]
    summary = json.loads(summary_path.read_text())
    assert summary["global_step"] == 40 and summary["args"]["obs_type"] == "pixels"
    assert set(summary["eval"]) == {"train", "test"}


def test_the_pacman_transformer_runs_only_where_its_cost_is_affordable():
    from benchmarks.pacman import jobs_spec

    def variants(scale: str) -> set[str]:
        return {name for name, _, _ in jobs_spec(scale, None)}

    assert "transformer" in variants("paper") and "transformer" in variants("tiny")
    assert "transformer" not in variants("cpu")  # about 5 h a seed on one CPU thread
    assert {"fe", "her", "oracle", "fe_plain", "none"} <= variants("cpu")


def test_the_tag_records_run_at_the_cpu_scale_only():
    from benchmarks.tag import TAG_RECORD_SEEDS, TAG_VARIANTS, scale_variants

    assert set(scale_variants("cpu")) == set(TAG_VARIANTS)
    for scale in ("tiny", "paper"):
        assert set(scale_variants(scale)) == set(TAG_VARIANTS) - set(TAG_RECORD_SEEDS)
    assert {"none", "oracle", "fe", "transformer"} <= set(scale_variants("paper"))


def test_the_retired_tag_records_keep_their_results_and_lose_their_flags():
    import benchmarks.tag as tag
    from benchmarks._output import ROOT

    agent = (ROOT / "agents" / "ppo_continuous.py").read_text()
    # The flags left the agent after git tag one-seed-records (which reproduces the runs).
    for name in tag.TAG_RETIRED:
        flag = next(a for a in tag.TAG_VARIANTS[name][1] if a.startswith(("--context-", "--episode-")))
        assert flag.removeprefix("--").replace("-", "_") not in agent
        assert (ROOT / "benchmarks" / "results" / "finished" / "tag" / f"{name}__1.json").exists()
