"""python -m benchmarks.encoder_speed_authors compares both methods and writes its JSON."""

import json
import math

import pytest

from benchmarks import encoder_speed_authors


@pytest.mark.slow
def test_both_methods_are_compared_or_skipped_with_a_reason(tmp_path):
    out = tmp_path / "authors.json"
    result = encoder_speed_authors.main(
        ["--steps", "2", "--seeds", "1", "--test-functions", "5", "--out", str(out)]
    )
    assert json.loads(out.read_text()) == json.loads(json.dumps(result))
    for method in ("least_squares", "inner_product"):
        comparison = result[method]
        if "skipped" in comparison:
            assert "pip install" in comparison["skipped"] or comparison["skipped"]
            continue
        assert comparison["config"]["method"] == method
        names = [*comparison["config"]["variants"], "theirs"]
        # Our default is always compared; the library's penalty weight only matters to least squares.
        assert names[0] == "ours_default" and ("ours" in names) == (method == "least_squares")
        for name in names:
            value = comparison["median"][f"{name}_mse"]
            assert math.isfinite(value) and value > 0, (method, name)
        assert comparison["seeds"][0]["curve"][-1]["step"] == 2
