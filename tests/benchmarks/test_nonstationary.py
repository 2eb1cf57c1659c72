"""benchmarks.nonstationary end to end at a tiny size: every estimator is measured after the task change,
the windows recover within their width, the JSON and the figure are written."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_a_tiny_run_measures_every_estimator_after_the_change(tmp_path):
    out = tmp_path / "nonstationary.json"
    command = [sys.executable, "-m", "benchmarks.nonstationary", "--quick", "--out", str(out)]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, (done.stdout + done.stderr)[-3000:]
    assert (tmp_path / "nonstationary.png").stat().st_size > 0

    sys.path.insert(0, str(ROOT))
    from benchmarks.nonstationary import QUICK, STREAMS

    results = json.loads(out.read_text())
    assert results["goals"]["recovery_steps"] == 50
    for setting in QUICK.values():
        result = results[setting.env_id]
        assert result["episodes_used"] + result["episodes_diverged"] == setting.episodes
        grid = result["steps_since_change"]
        assert grid[0] == 0 and grid[-1] <= setting.after
        names = set(STREAMS) | {f"window W={w}" for w in setting.windows}
        assert set(result["estimators"]) == names
        for name, entry in result["estimators"].items():
            mse = entry["held_out_mse"]
            assert len(mse["after_change"]) == len(mse["stationary"]) == len(grid)
            assert np.isfinite(mse["after_change"]).all() and min(mse["stationary"]) > 0
            np.testing.assert_allclose(np.divide(mse["after_change"], mse["stationary"]), mse["ratio"])
            if name in STREAMS:  # the wrapper's estimators report standard errors, the windows do not
                coverage = entry["coverage_90"]
                assert 0 <= coverage["stationary"] <= 1 and len(coverage["after_change"]) == len(grid)
            else:
                assert "coverage_90" not in entry
        # W steps after the change a window of W transitions holds only the new task's; at the change it
        # held none, and its error is well above the stationary twin's.
        for w in setting.windows:
            ratio = dict(
                zip(grid, result["estimators"][f"window W={w}"]["held_out_mse"]["ratio"], strict=True)
            )
            assert ratio[0] > 1.5 * ratio[max(s for s in grid if s <= w)]
        speed = result["speed"]["ratio_to_bare"]
        assert set(speed) == {"online, full stream (today)", "online, β=0.95 + uncertainty"}
        assert all(0 < v < 1.5 for v in speed.values())


@pytest.mark.slow
def test_speed_only_measures_the_wrappers_side_by_side_with_the_bare_env(tmp_path):
    out = tmp_path / "speed.json"
    command = [
        sys.executable,
        "-m",
        "benchmarks.nonstationary",
        "--speed-only",
        "--quick",
        "--envs",
        "pendulum",
    ]
    done = subprocess.run(
        command + ["--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, (done.stdout + done.stderr)[-3000:]
    results = json.loads(out.read_text())
    assert results["goal"] == 0.7 and "--speed-only" in results["command"]
    speed = results["fe/PendulumHiP-v0"]
    assert set(speed["episodes_per_second"]) == {"bare", *speed["ratio_to_bare"]}
    assert len(speed["ratio_to_bare"]) == 3  # today's, RLS with uncertainty, the control study's RLS
    for clock in ("", "cpu_"):  # wall and process CPU time, both from the same interleaved episodes
        assert speed[f"{clock}ratio_to_bare"].keys() == speed["ratio_to_bare"].keys()
        for name, ratios in speed[f"{clock}ratio_to_bare_all_repeats"].items():
            assert len(ratios) == 2 and all(0 < r < 1.5 for r in ratios), name
