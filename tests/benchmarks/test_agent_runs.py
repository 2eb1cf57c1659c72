"""benchmarks._agent_runs: finished runs are skipped, stopped runs resume from their checkpoint."""

import subprocess
import sys
import textwrap

import pytest

from benchmarks._agent_runs import missing_runs, run_agents
from benchmarks._output import ROOT

# A stand-in agent: the first call writes a checkpoint and dies, as a run stopped midway would; a call
# with --resume finishes and writes its summary, recording where it resumed from.
FAKE_AGENT = textwrap.dedent(
    """
    import argparse, json, pathlib, sys
    p = argparse.ArgumentParser()
    for flag in ("--seed", "--torch-threads", "--runs-dir", "--summary-path", "--resume", "--value"):
        p.add_argument(flag)
    p.add_argument("--save-model", action="store_true")
    a = p.parse_args()
    run_dir = pathlib.Path(a.runs_dir) / "run"
    if a.resume is None:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "checkpoint.pt").write_text("step 5")
        sys.exit(3)
    print("resumed")
    summary = {"resumed_from": a.resume, "seed": int(a.seed), "value": a.value, "wall_time_s": 1.0}
    pathlib.Path(a.summary_path).write_text(json.dumps(summary))
    """
)


@pytest.fixture
def agent(tmp_path):
    path = tmp_path / "fake_agent.py"
    path.write_text(FAKE_AGENT)
    return str(path)


def test_a_stopped_run_resumes_from_its_checkpoint_and_a_finished_one_is_skipped(tmp_path, agent):
    work, finished = tmp_path / "work", tmp_path / "finished"
    spec = [("a", 1, [agent, "--value", "x"])]
    with pytest.raises(RuntimeError, match="a seed 1 failed"):
        run_agents(spec, work, jobs=1, finished_dir=finished)
    assert missing_runs(spec, {}) == ["a seed 1"]
    assert not (finished / "a__1.json").exists()

    summaries = run_agents(spec, work, jobs=1, finished_dir=finished)
    assert summaries["a"][1]["resumed_from"] == str(work / "runs" / "a__1" / "run" / "checkpoint.pt")
    assert (finished / "a__1.cmd").read_text() == f"python {agent} --value x --seed 1"
    assert missing_runs(spec, summaries) == []

    stamp = (finished / "a__1.json").stat().st_mtime_ns
    again = run_agents(spec, tmp_path / "elsewhere", jobs=1, finished_dir=finished)
    assert again == summaries and (finished / "a__1.json").stat().st_mtime_ns == stamp


def test_a_changed_command_is_neither_reused_nor_resumed(tmp_path, agent):
    work, finished = tmp_path / "work", tmp_path / "finished"
    with pytest.raises(RuntimeError):
        run_agents([("a", 1, [agent, "--value", "x"])], work, jobs=1, finished_dir=finished)
    # Another command line: the old checkpoint is not its own, so the run starts afresh (and stops).
    with pytest.raises(RuntimeError):
        run_agents([("a", 1, [agent, "--value", "y"])], work, jobs=1, finished_dir=finished)
    assert "resumed" not in (work / "a__1.log").read_text()


def test_max_new_limits_the_runs_started(tmp_path, agent):
    spec = [("a", 1, [agent]), ("a", 2, [agent]), ("b", 1, [agent])]
    assert run_agents(spec, tmp_path / "work", jobs=2, max_new=0) == {}
    assert missing_runs(spec, {}) == ["a seed 1", "a seed 2", "b seed 1"]
    assert not (tmp_path / "work" / "runs").exists()


@pytest.mark.parametrize("bench", ["pacman", "tag"])
def test_only_with_an_unknown_variant_is_a_usage_error_naming_the_choices(bench):
    done = subprocess.run(
        [sys.executable, "-m", f"benchmarks.{bench}", "--only", "fe,nope"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2  # argparse's usage error, before any run starts
    assert "--only: unknown variant(s) ['nope']; choose from ['fe'," in done.stderr


def test_only_with_a_variant_of_another_scale_says_which_scales_run_it():
    done = subprocess.run(
        [sys.executable, "-m", "benchmarks.pacman", "--only", "transformer"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2
    assert "--only: transformer runs at --scale tiny or paper only, not cpu" in done.stderr
