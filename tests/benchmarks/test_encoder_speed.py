"""python -m benchmarks.encoder_speed runs from the command line and writes every figure it documents."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
STEP_VARIANTS = {"mlp", "fe_inner_product", "fe_least_squares", "fe_residual", "mlp_param_matched"}


def positive(value) -> bool:
    return isinstance(value, int | float) and math.isfinite(value) and value > 0


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("encoder_speed") / "x.json"
    completed = subprocess.run(
        [sys.executable, "-m", "benchmarks.encoder_speed", "--quick", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert completed.returncode == 0, completed.stderr[-3000:]
    return json.loads(out.read_text()), completed.stdout


@pytest.mark.slow
def test_meta_records_the_machine_and_the_settings(quick_run):
    meta = quick_run[0]["meta"]
    assert meta["quick"] is True and meta["torch_threads"] == 1
    for key in ("date", "torch", "numpy", "python", "cpu"):
        assert isinstance(meta[key], str) and meta[key], key
    assert positive(meta["wall_s"])


@pytest.mark.slow
def test_training_step_has_every_variant_and_ratio(quick_run):
    configs = quick_run[0]["training_step"]
    assert configs
    for config in configs:
        for key in ("seconds", "cpu_seconds", "parameters", "macs_per_point"):
            assert set(config[key]) == STEP_VARIANTS, key
            assert all(positive(v) for v in config[key].values()), (key, config[key])
        for key in ("ratio_to_mlp", "cpu_ratio_to_mlp"):
            assert set(config[key]) == STEP_VARIANTS - {"mlp"}, key
            assert all(positive(v) for v in config[key].values()), (key, config[key])
        # The basis output layer is m·k wide against the MLP's m: more work per point, by construction.
        assert config["macs_per_point"]["fe_inner_product"] > config["macs_per_point"]["mlp"]


@pytest.mark.slow
def test_coefficients_cover_both_methods_layouts_and_sizes(quick_run):
    rows = quick_run[0]["coefficients"]["results"]
    assert {(r["layout"], r["method"], r["n_points"]) for r in rows} == {
        (layout, method, d)
        for layout in ("shared", "per_output")
        for method in ("inner_product", "least_squares")
        for d in (1000, 10000)
    }
    assert all(positive(r["seconds"]) and positive(r["cpu_seconds"]) for r in rows)


@pytest.mark.slow
def test_authors_comparison_is_measured_or_says_why_not(quick_run):
    authors = quick_run[0]["authors_library"]
    if "skipped" in authors:
        assert isinstance(authors["skipped"], str) and authors["skipped"]
        return
    assert len(authors["seeds"]) >= 3
    for row in authors["seeds"] + [authors["median"]]:
        numbers = {k: v for k, v in row.items() if k not in ("seed", "curve")}
        assert numbers and all(positive(v) for v in numbers.values()), numbers


@pytest.mark.slow
def test_summary_is_printed(quick_run):
    assert "training step" in quick_run[1] and "compute_coefficients" in quick_run[1]


def test_a_missing_authors_library_is_skipped_with_a_reason(tmp_path):
    from benchmarks.encoder_speed_authors import import_authors_library

    library, reason = import_authors_library(str(tmp_path / "absent"))
    assert library is None and "pip install --no-deps --target" in reason
