"""benchmarks.control end to end at a tiny budget: SB3 trains wrapped, every split is evaluated on the same
tasks for every context, the report's statistics and the shipped policies re-evaluate."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]

pytest.importorskip("stable_baselines3")
pytest.importorskip("rliable")


@pytest.mark.slow
def test_a_tiny_pendulum_study_runs_reports_and_reloads(tmp_path):
    command = [sys.executable, "-m", "benchmarks.control", "--study", "pendulum_sac", "--seeds", "1"]
    command += ["--contexts", "none", "fe", "--steps", "150", "--out", str(tmp_path)]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, (done.stdout + done.stderr)[-3000:]

    runs = {p.stem: json.loads(p.read_text()) for p in (tmp_path / "runs").glob("*.json")}
    assert set(runs) == {f"pendulum_sac-{c}-s1" for c in ("none", "fe")}
    tasks = None
    for run in runs.values():
        assert run["steps"] == 150 and run["curve"]["steps"][-1] == 150
        assert set(run["final"]) == {"train", "test", "ood"}
        for split in run["final"].values():
            assert len(split["returns"]) == 50 and np.isfinite(split["returns"]).all()
        # Every context met the same tasks of every split.
        these = {s: v["tasks"] for s, v in run["final"].items()}
        tasks = tasks or these
        assert these == tasks
    assert not (tmp_path / "checkpoints" / "pendulum_sac-fe-s1").exists()  # removed once finished

    report = json.loads((tmp_path / "control.json").read_text())["studies"]["pendulum_sac"]
    assert set(report["iqm"]) == {"none", "fe"}
    assert set(report["comparisons"]) == {"fe - none"}
    fe_none = report["comparisons"]["fe - none"]["test"]
    assert fe_none["low"] <= fe_none["difference"] <= fe_none["high"]
    assert (tmp_path / "pendulum_sac.png").stat().st_size > 0
    assert "| fe | 1 |" in (tmp_path / "control.md").read_text()

    # A second invocation skips the finished runs.
    again = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert again.stdout.count("finished, skipped") == 2, again.stdout[-2000:]

    # The shipped policy of a run gives its recorded returns again.
    sys.path.insert(0, str(ROOT))
    from benchmarks.control import STUDIES, load_policy, make_wrap
    from fe_envs.evaluation import evaluate

    policy = load_policy("pendulum_sac-fe-s1", tmp_path)
    study = STUDIES["pendulum_sac"]
    again = evaluate(policy, study.env_id, "test", wrap=make_wrap(study, "fe"), n_tasks=3)
    np.testing.assert_allclose(again.returns, runs["pendulum_sac-fe-s1"]["final"]["test"]["returns"][:3])
