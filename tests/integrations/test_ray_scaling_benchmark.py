"""benchmarks/ray_scaling.py runs (--quick) and writes every figure it documents."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("ray", reason="the Ray tests need the extra: pip install 'fe-envs[ray]'")

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "ray_scaling.py"


def positive(value) -> bool:
    return isinstance(value, int | float) and math.isfinite(value) and value > 0


def test_quick_run_writes_rates_ratios_and_the_equality_of_the_datasets(tmp_path):
    out = tmp_path / "ray_scaling.json"
    completed = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert completed.returncode == 0, completed.stderr[-3000:]
    result = json.loads(out.read_text())
    assert result["meta"]["quick"] is True and result["meta"]["load_average_1min_before"] >= 0
    sampling, collection = result["sampling"], result["collection"]
    assert set(sampling["median_env_steps_per_s"]) == {"vector_env", "env_runners_1", "env_runners_2"}
    assert set(collection["median_functions_per_s"]) == {"in_process", "ray_1", "ray_2"}
    rates = [*sampling["median_env_steps_per_s"].values(), *collection["median_functions_per_s"].values()]
    for value in (*rates, sampling["speedup_2_vs_1_runners"], collection["speedup_2_vs_1_workers"]):
        assert positive(value)
    assert collection["datasets_identical_k1_k2"] is True
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ray_scaling.json"]
