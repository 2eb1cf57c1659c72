"""scripts/pacman_outcomes.py: a finished DQN run's final evaluation played again and its episodes classed."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.agents.test_agents import DQN_TINY, run_agent, tiny_encoder

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "pacman_outcomes.py"


def test_the_replay_matches_the_summary_and_the_classes_cover_every_goal(tmp_path):
    work = tmp_path / "work"
    flags = ["--env-id", "fe/MsPacmanGoal-v1", "--obs-type", "ram", "--context", "fe", "--head", "psi"]
    flags += ["--encoder-path", tiny_encoder(tmp_path, "fe/MsPacmanGoal-v1"), "--n-example-points", "16"]
    flags += [*DQN_TINY, "--save-model", "--relabel-goals", "4", "--seed", "1"]
    summary, _ = run_agent("dqn.py", tmp_path / "agent", flags)
    (work / "runs").mkdir(parents=True)
    (tmp_path / "agent" / "runs").rename(work / "runs" / "fe__1")  # the study's layout
    finished = tmp_path / "finished"
    finished.mkdir()
    (finished / "fe__1.json").write_text(json.dumps(summary))
    out = tmp_path / "outcomes.json"
    command = [sys.executable, str(SCRIPT), "--work-dir", str(work), "--finished", str(finished)]
    done = subprocess.run([*command, "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    run = json.loads(out.read_text())["runs"]["fe__1"]
    for split, goals in (("train", 108), ("test", 36)):
        result = run[split]
        assert result["success_rate"] == pytest.approx(summary["eval"][split]["success_rate"])
        shares = result["success_rate"] + result["caught_rate"] + result["time_limit_rate"]
        assert shares == pytest.approx(1.0)
        assert sum(b["goals"] for b in result["success_rate_by_path_steps"].values()) == goals
