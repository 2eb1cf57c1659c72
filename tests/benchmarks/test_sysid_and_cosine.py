"""benchmarks.sysid and benchmarks.cosine_similarity run end to end and write what they document."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from fe_envs.encoder.baselines import ExampleTransformer

ROOT = Path(__file__).resolve().parents[2]
MODELS = {
    "mlp",
    "transformer",
    "fe_inner_product",
    "fe_inner_product_ortho",
    "fe_least_squares",
    "fe_mlp",
    "oracle",
}
N_SEEDS = 3


def finite(value) -> bool:
    return isinstance(value, int | float) and math.isfinite(value)


def positive(value) -> bool:
    return finite(value) and value > 0


def run(module: str, out_dir: Path, *args: str) -> None:
    completed = subprocess.run(
        [sys.executable, "-m", f"benchmarks.{module}", "--out-dir", str(out_dir), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert completed.returncode == 0, completed.stderr[-3000:]


def check_summary(summary: dict) -> None:
    assert set(summary) == {"median", "min", "max"}
    assert all(positive(v) for v in summary.values()), summary
    assert summary["min"] <= summary["median"] <= summary["max"]


@pytest.fixture(scope="module")
def sysid_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("sysid")
    run("sysid", out, "--scale", "tiny", "--cache-dir", str(out / "cache"))
    return out


@pytest.fixture(scope="module", params=["basis", "examples"])
def ablation(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(f"ablation_{request.param}")
    run("sysid", out, "--scale", "tiny", "--ablation", request.param, "--cache-dir", "")
    return request.param, out


@pytest.fixture(scope="module")
def cosine_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("cosine")
    run("cosine_similarity", out, "--tiny", "--train")
    return out


@pytest.mark.slow
def test_sysid_json_has_every_model_with_finite_figures(sysid_dir):
    result = json.loads((sysid_dir / "sysid_tiny.json").read_text())
    assert {"meta", "scale", "data", "seeds", "models", "ratios", "paper"} <= set(result)
    assert result["seeds"] == list(range(N_SEEDS))
    assert set(result["models"]) == MODELS
    # The numbers say which code and which settings made them.
    assert set(result["meta"]["git"]) == {"revision", "fe_envs_code_modified"}
    for name, r in result["models"].items():
        assert isinstance(r["parameters"], int) and r["parameters"] > 0, name
        assert r["config"], name
        if name.startswith("fe_"):
            assert {"n_basis", "method", "residual", "gram_penalty"} <= set(r["config"]), name
        for split in ("test", "ood", "test_mse_new_states"):
            key = split if split.endswith("states") else f"{split}_mse"
            assert len(r[key]) == N_SEEDS and all(positive(v) for v in r[key]), name
            check_summary(r[f"{key}_summary"])
        check_summary(r["time_ratio_to_mlp"])
        check_summary(r["cpu_time_ratio_to_mlp"])
        assert all(positive(v) for v in r["seconds_per_step"] + r["cpu_seconds_per_step"]), name
        curve = r["curve"]
        assert curve["steps"][0] == 1 and curve["steps"][-1] == result["meta"]["n_steps"]
        for split in ("test_mse", "ood_mse"):
            values = np.asarray(curve[split])
            assert values.shape == (N_SEEDS, len(curve["steps"])) and np.isfinite(values).all(), name
    # Each model's ratio to the MLP is paired with the MLP's own step, so the MLP's is exactly 1.
    assert result["models"]["mlp"]["time_ratio_to_mlp"]["median"] == 1.0
    ratios = result["ratios"]
    for name in ("fe_inner_product", "fe_least_squares", "fe_mlp"):
        key = f"{name}_to_transformer"
        assert positive(ratios[key]) and positive(ratios["ood"][key]), key
        assert positive(ratios["new_states"][key]), key
    assert result["data"]["train_functions"] > 0 and len(result["data"]["y_std"]) == 17
    for name, r in result["models"].items():
        assert isinstance(r["converged"]["converged"], bool) and finite(r["converged"]["last_fifth_gain"])
        assert r["steps_to_mse_0.5"] is None or r["steps_to_mse_0.5"] in r["curve"]["steps"], name
        if name.startswith("fe_"):
            assert len(r["orthonormality_gap"]) == N_SEEDS and all(
                positive(v) for v in r["orthonormality_gap"]
            )


@pytest.mark.slow
def test_sysid_rollout_has_a_curve_per_model_and_seed_and_the_ratio_to_the_mlp(sysid_dir):
    result = json.loads((sysid_dir / "sysid_tiny.json").read_text())
    rollout = result["rollout"]
    horizon = result["scale"]["rollout_horizon"]
    assert rollout["horizon"] == horizon and set(rollout["models"]) == MODELS
    for name, r in rollout["models"].items():
        curves = np.asarray(r["error"])
        assert curves.shape == (N_SEEDS, horizon) and np.isfinite(curves).all() and (curves > 0).all(), name
        check_summary(r["error_at_horizon_summary"])
    to_mlp = result["ratios"][f"rollout_{horizon}_to_mlp"]
    assert to_mlp == rollout["error_at_horizon_to_mlp"] and to_mlp["mlp"] == 1.0
    assert all(positive(v) for v in to_mlp.values())
    # The true simulator itself, started 1e-3 stds off: errors grow from far below any model's first step.
    floor = np.asarray(rollout["chaos_floor"]["error"])
    assert floor.shape == (horizon,) and np.isfinite(floor).all() and (floor >= 0).all()
    assert floor[0] < min(np.median(r["error"], axis=0)[0] for r in rollout["models"].values())
    assert (sysid_dir / "sysid_tiny_rollout.png").stat().st_size > 0


@pytest.mark.slow
def test_sysid_transfer_table_has_the_three_types(sysid_dir):
    result = json.loads((sysid_dir / "sysid_tiny.json").read_text())
    transfer = result["transfer"]
    assert set(transfer["models"]) == MODELS
    for name, row in transfer["models"].items():
        # Held out and OOD are the comparison's own figures; the oracle has no ratios for a combination.
        assert row["held_out"] == result["models"][name]["test_mse_summary"], name
        assert row["ood"] == result["models"][name]["ood_mse_summary"], name
        assert ("linear_combination" in row) == (name != "oracle"), name
        if name != "oracle":
            check_summary(row["linear_combination"])
    assert all(positive(v) for v in transfer["least_squares_to_inner_product"].values())
    assert "| linear combinations |" in (sysid_dir / "sysid_tiny.md").read_text()


@pytest.mark.slow
def test_sysid_resumes_from_its_cache_with_the_same_figures(sysid_dir, tmp_path):
    first = json.loads((sysid_dir / "sysid_tiny.json").read_text())
    cache = sysid_dir / "cache"
    assert len(list(cache.glob("tiny_*_seed*_4steps.pt"))) == len(MODELS) * N_SEEDS
    # Trained seeds are loaded, not retrained: the same held-out MSE and the same step times.
    run("sysid", tmp_path, "--scale", "tiny", "--cache-dir", str(cache))
    again = json.loads((tmp_path / "sysid_tiny.json").read_text())
    for name in MODELS:
        assert again["models"][name]["test_mse"] == first["models"][name]["test_mse"], name
        assert again["models"][name]["seconds_per_step"] == first["models"][name]["seconds_per_step"], name


@pytest.mark.slow
def test_sysid_writes_the_figure_and_the_table(sysid_dir):
    assert (sysid_dir / "sysid_tiny.png").stat().st_size > 0
    table = (sysid_dir / "sysid_tiny.md").read_text()
    for label in ("MLP", "Transformer", "FE (inner product)", "FE (least squares)", "FE + MLP", "Oracle"):
        assert f"| {label} |" in table, label


@pytest.mark.slow
def test_ablation_json_has_a_value_per_setting_and_seed(ablation):
    axis, out = ablation
    result = json.loads((out / f"ablation_{axis}_tiny.json").read_text())
    assert result["axis"] == axis and positive(result["ablation_steps"])
    values = result["values"]
    assert len(values) >= 2 and result["models"]
    for name, r in result["models"].items():
        assert len(r["test_mse"]) == len(values) == len(r["summary"]) == len(r["configs"]), name
        if axis == "basis":  # each model was built with the k it is filed under
            assert [c["n_basis"] for c in r["configs"]] == values, name
        assert all(len(v) == N_SEEDS and all(positive(x) for x in v) for v in r["test_mse"]), name
        for s in r["summary"]:
            check_summary(s)
    check_summary(result["transformer"]["summary"])
    assert (out / f"ablation_{axis}_tiny.png").stat().st_size > 0


@pytest.mark.slow
def test_cosine_json_covers_every_hidden_parameter(cosine_dir):
    from fe_envs.envs.cheetah_params import NAMES

    result = json.loads((cosine_dir / "cosine_similarity_tiny.json").read_text())
    assert set(result["parameters"]) == set(NAMES)
    n = result["settings"]["values"]
    for name, p in result["parameters"].items():
        for key in ("cosine", "cosine_centred"):
            matrix = np.asarray(p[key])
            assert matrix.shape == (n, n), (name, key)
            assert np.allclose(matrix, matrix.T) and np.allclose(np.diag(matrix), 1.0, atol=1e-5), (name, key)
        assert finite(p["spearman"]) and -1.0 <= p["spearman"] <= 1.0, name
        for key in ("encoding_per_ratio", "encoding_range", "dynamics_per_ratio", "dynamics_range"):
            assert finite(p[key]) and p[key] >= 0, (name, key)
        assert len(p["encoding_distance"]) == len(p["dynamics_distance"]) == len(p["ratios"]) == n
    for key, order in result["ranking"].items():
        assert sorted(order) == sorted(NAMES), key
    assert finite(result["spearman_encoding_vs_dynamics"])
    assert set(result["ranking_agreement"]) == {"per_ratio", "range"}
    assert all(-1.0 <= v <= 1.0 for v in result["ranking_agreement"].values())
    assert result["encoder"]["source"].startswith("trained here")
    assert (cosine_dir / "cosine_similarity_tiny.png").stat().st_size > 0


@pytest.mark.slow
def test_cosine_has_the_untrained_encoder_and_the_linear_probe(cosine_dir):
    from fe_envs.envs.cheetah_params import NAMES

    result = json.loads((cosine_dir / "cosine_similarity_tiny.json").read_text())
    untrained = result["untrained"]
    assert untrained["encoder"]["config"] == result["encoder"]["config"]
    assert set(untrained["parameters"]) == set(NAMES) and finite(untrained["spearman_encoding_vs_dynamics"])
    # Same sweeps, different weights: the encodings differ.
    some = NAMES[0]
    assert untrained["parameters"][some]["cosine"] != result["parameters"][some]["cosine"]
    probe = result["linear_probe"]
    assert set(probe["features"]) == {"trained", "untrained", "example_statistics"}
    for name, f in probe["features"].items():
        assert set(f["r2"]) == set(NAMES) and all(finite(v) and v <= 1.0 for v in f["r2"].values()), name
        assert f["r2_median"] == pytest.approx(float(np.median(list(f["r2"].values())))), name
        assert set(f["small_probe"]["r2"]) == set(NAMES), name
    for name in ("trained", "untrained"):
        assert positive(probe["features"][name]["reconstruction_mse"]), name
    assert probe["features"]["example_statistics"]["dim"] == 34
    for suffix in ("_untrained", "_probe"):
        assert (cosine_dir / f"cosine_similarity_tiny{suffix}.png").stat().st_size > 0


def test_spearman_handles_ties_and_direction():
    from benchmarks import cosine_similarity as cosine

    assert cosine.spearman(np.array([1, 2, 3, 4]), np.array([1, 4, 9, 16])) == pytest.approx(1.0)
    assert cosine.spearman(np.array([1, 2, 3, 4]), np.array([4, 3, 2, 1])) == pytest.approx(-1.0)
    # Ties share their mean rank: ranks of [0, 1, 1, 2] are [0, 1.5, 1.5, 3].
    assert cosine.ranks(np.array([0.0, 1.0, 1.0, 2.0])).tolist() == [0.0, 1.5, 1.5, 3.0]


def test_transformer_predictions_ignore_example_order_and_other_queries():
    torch.manual_seed(0)
    model = ExampleTransformer(23, 17, d_model=16, n_heads=2, n_layers=1, dim_feedforward=32).eval()
    ex_x, ex_y, q_x = torch.randn(2, 30, 23), torch.randn(2, 30, 17), torch.randn(2, 10, 23)
    with torch.no_grad():
        full = model(ex_x, ex_y, q_x)
        shuffled = torch.randperm(30)
        # No positional encodings: the examples are a set.
        assert torch.allclose(model(ex_x[:, shuffled], ex_y[:, shuffled], q_x), full, atol=1e-5)
        # A query's prediction does not depend on which other queries share its batch.
        assert torch.allclose(model(ex_x, ex_y, q_x[:, 3:4]), full[:, 3:4], atol=1e-5)
        model.query_chunk = 4
        assert torch.allclose(model(ex_x, ex_y, q_x), full, atol=1e-5)
