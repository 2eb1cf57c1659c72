"""benchmarks.sysid at the paper's data per step: shared-input losses, evaluation examples, resumable runs."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from benchmarks.sysid import training
from benchmarks.sysid.config import (
    BUDGETS,
    CONTROLS,
    SCALES,
    budget_scale,
    evaluation_examples,
    evaluation_order,
    max_evaluation_examples,
    query_start,
)
from benchmarks.sysid.models import build_model, shared_coefficients, shared_decode, shared_step_loss
from fe_envs.encoder import FunctionEncoder
from fe_envs.encoder.training import step_loss
from tests.benchmarks.test_sysid_pieces import fake_data

ROOT = Path(__file__).resolve().parents[2]


def encoder(method: str, residual: bool) -> FunctionEncoder:
    torch.manual_seed(0)
    module = FunctionEncoder(
        23, 17, 6, layout="per_output", hidden_size=24, n_layers=2, method=method, residual=residual
    )
    module.set_normalization(torch.randn(23), torch.rand(23) + 0.5, torch.rand(17) + 0.5)
    return module


@pytest.mark.parametrize("method", ["inner_product", "least_squares"])
@pytest.mark.parametrize("residual", [False, True])
def test_shared_step_loss_is_the_encoders_step_loss_and_its_gradient(method, residual):
    module = encoder(method, residual)
    x, y = torch.randn(50, 23), torch.randn(4, 50, 17)
    reference = step_loss(module, x.expand(4, -1, -1), y, 20, 30, torch.Generator().manual_seed(5))[0]
    expected = torch.autograd.grad(reference, list(module.parameters()), allow_unused=True)
    shared = shared_step_loss(module, x, y, 20, torch.Generator().manual_seed(5))
    got = torch.autograd.grad(shared, list(module.parameters()), allow_unused=True)
    assert float(shared) == pytest.approx(float(reference), rel=1e-5)
    for a, b in zip(expected, got, strict=True):
        assert (a is None) == (b is None)
        if a is not None:
            torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("method", ["inner_product", "least_squares"])
@pytest.mark.parametrize("residual", [False, True])
def test_shared_encode_and_decode_predict_as_the_encoder(method, residual):
    module = encoder(method, residual)
    x, y, q = torch.randn(60, 23), torch.randn(5, 60, 17), torch.randn(30, 23)
    with torch.no_grad():
        coefficients, _ = module.encode(x.expand(5, -1, -1), y)
        expected = module.decode(q.expand(5, -1, -1), coefficients)
        got = shared_decode(module, q, shared_coefficients(module, x, y))
    torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-5)


def test_shared_step_loss_refuses_the_shared_layout():
    module = FunctionEncoder(23, 17, 4, layout="shared", hidden_size=8, n_layers=1)
    with pytest.raises(ValueError, match="per_output"):
        shared_step_loss(module, torch.randn(10, 23), torch.randn(2, 10, 17), 5, torch.Generator())


def test_more_evaluation_examples_are_nested_and_keep_the_same_queries():
    data = fake_data(n_points=300)
    scale = dataclasses.replace(SCALES["tiny"], eval_examples=150, eval_query_start=100, eval_queries=100)
    order = evaluation_order(data)
    queries = set(order[100:200].tolist())
    assert max_evaluation_examples(data, scale) == 200
    small, large = evaluation_examples(data, scale, 80), evaluation_examples(data, scale, 200)
    assert small.tolist() == large[:80].tolist() == order[:80].tolist()
    assert len(set(large.tolist())) == 200 and not queries & set(large.tolist())
    # Without eval_query_start the queries follow the first eval_examples: the layout of the old runs.
    assert query_start(dataclasses.replace(scale, eval_query_start=None)) == 150
    with pytest.raises(ValueError, match="only 200 of the 300 inputs"):
        evaluation_examples(data, scale, 201)


def test_paper_data_budget_gives_the_fe_the_papers_examples_and_keeps_the_cpu_query_points():
    cpu, paper_data = SCALES["cpu"], budget_scale("cpu", "paper_data")
    assert (paper_data.n_examples, paper_data.eval_examples, paper_data.tf_examples) == (5000, 5000, 200)
    assert query_start(paper_data) == query_start(cpu) == cpu.eval_examples
    assert budget_scale("cpu", "equal_data") == cpu
    with pytest.raises(ValueError, match="not 'paper'"):
        budget_scale("paper", "paper_data")
    assert set(BUDGETS["paper_data"]) == {"cpu", "tiny"}


def test_paper_scale_has_the_papers_inputs_and_functions_per_step():
    paper = SCALES["paper"]
    assert (paper.n_points, paper.n_basis, paper.functions_per_step) == (200_000, 100, 100)
    assert (paper.n_examples, paper.n_queries, paper.tf_examples) == (5000, 45_000, 200)


def test_controls_train_on_the_transformers_data_from_their_twins_initialisation():
    data = fake_data(n_points=300)
    scale = budget_scale("tiny", "paper_data")
    for control, twin in CONTROLS.items():
        a, b = build_model(control, data, scale, 3, "cpu"), build_model(twin, data, scale, 3, "cpu")
        assert (a.n_examples, a.n_queries) == (scale.tf_examples, scale.tf_queries)
        assert (b.n_examples, b.n_queries) == (scale.n_examples, scale.n_queries)
        assert a.eval_examples == b.eval_examples == scale.eval_examples
        for p, q in zip(a.module.parameters(), b.module.parameters(), strict=True):
            assert torch.equal(p, q)
    mlp = build_model("mlp", data, scale, 0, "cpu")
    assert (mlp.n_examples, mlp.n_queries) == (scale.mlp_examples, scale.n_queries)


def small_run(tmp_path: Path):
    data = fake_data(n_points=300)
    scale = dataclasses.replace(budget_scale("tiny", "paper_data"), stop_when_converged=False)
    names = ["mlp", "transformer", "fe_least_squares", "fe_inner_product_equal"]
    return data, scale, names, str(tmp_path / "run.ckpt")


def weights(models) -> list[torch.Tensor]:
    return [p.detach().clone() for m in models for p in m.module.parameters()]


def interrupted(data, scale, names, checkpoint, monkeypatch, after_steps: int) -> None:
    """Runs 6 steps with ``checkpoint`` and kills the run in step ``after_steps`` + 1."""
    step, calls = training._step, []

    def dying(*args, **kwargs):
        calls.append(1)
        if len(calls) > after_steps * len(names):
            raise KeyboardInterrupt
        step(*args, **kwargs)

    first = [build_model(n, data, scale, 0, "cpu") for n in names]
    with monkeypatch.context() as patch:
        patch.setattr(training, "_step", dying)
        with pytest.raises(KeyboardInterrupt):
            training.train_lockstep(first, scale, 6, 0, curves=True, log="first", checkpoint=checkpoint)


def test_a_resumed_lockstep_run_is_the_uninterrupted_run(tmp_path, monkeypatch):
    data, scale, names, checkpoint = small_run(tmp_path)
    whole = [build_model(n, data, scale, 0, "cpu") for n in names]
    expected = training.train_lockstep(whole, scale, 6, 0, curves=True, log="whole")
    interrupted(data, scale, names, checkpoint, monkeypatch, after_steps=4)  # checkpointed after step 3
    resumed = [build_model(n, data, scale, 0, "cpu") for n in names]
    got = training.train_lockstep(resumed, scale, 6, 0, curves=True, log="resumed", checkpoint=checkpoint)
    for a, b in zip(weights(whole), weights(resumed), strict=True):
        torch.testing.assert_close(b, a, rtol=0, atol=0)
    for name in names:
        assert got[name]["steps"] == expected[name]["steps"]
        np.testing.assert_allclose(got[name]["test"], expected[name]["test"], rtol=1e-6)
        assert len(got[name]["wall"]) == 6


def test_partial_takes_the_checkpoint_without_training_and_marks_it(tmp_path):
    data, scale, names, checkpoint = small_run(tmp_path)
    first = [build_model(n, data, scale, 0, "cpu") for n in names]
    training.train_lockstep(first, scale, 3, 0, curves=True, log="first", checkpoint=checkpoint)
    taken = [build_model(n, data, scale, 0, "cpu") for n in names]
    record = training.train_lockstep(
        taken, scale, 6, 0, curves=True, log="partial", checkpoint=checkpoint, partial=True
    )
    for a, b in zip(weights(first), weights(taken), strict=True):
        assert torch.equal(a, b)
    assert all(r["partial"] and len(r["wall"]) == 3 for r in record.values())
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        training.train_lockstep(
            taken, scale, 6, 0, curves=True, log="none", checkpoint=str(tmp_path / "none"), partial=True
        )


def test_a_run_past_the_papers_steps_records_its_snapshot_there(tmp_path, monkeypatch):
    data, scale, names, _ = small_run(tmp_path)
    monkeypatch.setattr(training, "PAPER_STEPS", 2)
    models = [build_model(n, data, scale, 0, "cpu") for n in names]
    record = training.train_lockstep(
        models, scale, 4, 0, curves=False, log="snap", snapshot=lambda m: {"name": m.name}
    )
    assert all(record[n]["at_2_steps"] == {"name": n} for n in names)


def test_the_run_stops_once_every_curve_has_flattened(monkeypatch):
    data = fake_data(n_points=300)
    scale = budget_scale("tiny", "paper_data")
    # Curves that never change: converged at the first curve step past a third of the run.
    monkeypatch.setattr(training, "evaluate", lambda *args, **kwargs: 1.0)
    models = [build_model(n, data, scale, 0, "cpu") for n in ("mlp", "fe_least_squares")]
    record = training.train_lockstep(models, scale, 12, 0, curves=True, log="stop")
    assert record["mlp"]["steps"][-1] == 4 and len(record["mlp"]["wall"]) == 4


def test_a_sparse_curve_is_judged_from_the_point_before_its_last_fifth():
    # 0.8 x 30 = 24 lies between curve points 20 and 30: the gain is measured from 20, not from 30.
    assert training.converged([10, 20, 30], [[1.0, 0.5, 0.4]])["last_fifth_gain"] == pytest.approx(0.2)


def test_held_out_states_are_simulated_when_the_dataset_covers_the_pool():
    from benchmarks.sysid.rollout import held_out_pool_states
    from fe_envs.envs.half_cheetah_hip import load_state_pool

    data = fake_data(n_points=10)
    qpos, qvel = load_state_pool()
    states = torch.as_tensor(np.concatenate([qpos[:, 1:], qvel], axis=1), dtype=torch.float32)
    covering = dataclasses.replace(data, x=torch.cat([states, torch.zeros(len(states), 6)], dim=1))
    held_out = held_out_pool_states(covering)
    assert held_out.shape == states.shape and np.isfinite(held_out).all()
    seen = {row.tobytes() for row in states.numpy()}
    assert not any(row.tobytes() in seen for row in held_out)


@pytest.mark.slow
def test_paper_data_budget_end_to_end_at_tiny_size(tmp_path):
    command = [sys.executable, "-m", "benchmarks.sysid", "--scale", "tiny", "--budget", "paper_data"]
    command += ["--seeds", "1", "--out-dir", str(tmp_path), "--cache-dir", str(tmp_path / "cache")]
    command += ["--eval-examples", "100,max"]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    payload = json.loads((tmp_path / "sysid_tiny_paper_data.json").read_text())
    assert payload["meta"]["budget"] == "paper_data" and payload["scale"]["n_examples"] == 80
    assert set(payload["models"]) == {"mlp", "transformer", "fe_inner_product", "fe_least_squares", *CONTROLS}
    for model in payload["models"].values():
        assert model["steps_trained"][0] >= 4 and model["partial"] is False
        assert "last_fifth_gain" in model["converged"]
    study = payload["evaluation_examples"]
    assert study["counts"] == [100, 200]  # max: the 300 inputs less the 100 queries
    ls = study["models"]["fe_least_squares"]
    assert set(ls) == {"label", "100", "150", "200"}  # and the model's own 150
    assert study["models"]["transformer"].keys() == {"label", "20"}
    assert (tmp_path / "sysid_tiny_paper_data.md").exists()
    assert not list((tmp_path / "cache").glob("*.ckpt"))  # removed once every model is cached


@pytest.mark.slow
def test_the_paper_scale_command_runs_end_to_end_at_a_tiny_size(tmp_path, monkeypatch):
    """``--scale paper`` with the paper's networks, on a few functions and points (the GPU run's path)."""
    from benchmarks.sysid import config
    from benchmarks.sysid.__main__ import main

    paper = config.SCALES["paper"]
    tiny = config.SCALES["tiny"]
    small = dataclasses.replace(
        tiny,
        n_basis=paper.n_basis,
        fe_hidden=paper.fe_hidden,
        n_layers=paper.n_layers,
        mlp_hidden=paper.mlp_hidden,
        tf_d_model=paper.tf_d_model,
        tf_heads=paper.tf_heads,
        tf_layers=paper.tf_layers,
        n_steps=2,
        eval_every=1,
    )
    monkeypatch.setitem(config.SCALES, "paper", small)
    payload = main(["--scale", "paper", "--seeds", "1", "--out-dir", str(tmp_path), "--cache-dir", ""])
    assert payload["meta"]["scale"] == "paper" and (tmp_path / "sysid_paper.json").exists()
    fe = payload["models"]["fe_least_squares"]
    assert fe["config"]["hidden_size"] == 700 and fe["config"]["n_basis"] == 100
    assert all(np.isfinite(m["test_mse"]).all() for m in payload["models"].values())


def payload_with(
    mse: dict[str, tuple[float, float]], rollout: dict[str, float], partial: bool = False
) -> dict:
    """A result payload with the given (held-out, new-state) medians and 100-step rollout ratios."""

    def summary(value: float) -> dict:
        return {"median": value, "min": value, "max": value}

    models = {
        name: {
            "label": name,
            "test_mse": [test],
            "test_mse_summary": summary(test),
            "test_mse_new_states_summary": summary(new),
            "ood_mse_summary": summary(2 * test),
            "converged": {"converged": False, "last_fifth_gain": 0.1},
            "steps_trained": [700],
            "curve": {"steps": [700]},
        }
        for name, (test, new) in mse.items()
    }
    scale = {"functions_per_step": 10, "n_examples": 5000, "n_queries": 1000, "tf_examples": 200}
    scale |= {"tf_queries": 200, "eval_examples": 5000}
    return {
        "meta": {"partial": partial},
        "seeds": [0],
        "scale": scale,
        "models": models,
        "rollout": {"error_at_horizon_to_mlp": rollout},
    }


def test_budget_summary_judges_each_goal_against_its_target():
    from benchmarks.sysid.budgets import budget_summary, markdown

    mse = {
        "mlp": (0.25, 0.26),
        "transformer": (0.1, 0.1),
        "fe_inner_product": (0.08, 0.09),  # 0.8x: met at the target exactly; 0.9x at new states: missed
        "fe_least_squares": (0.04, 0.06),  # 0.4x met, 0.6x missed
        "fe_least_squares_equal": (0.01, 0.01),  # a control: never the best FE of its budget
    }
    rollout = {"mlp": 1.0, "transformer": 0.4, "fe_inner_product": 0.7, "fe_least_squares": 0.55}
    rollout["fe_least_squares_equal"] = 0.1
    summary = budget_summary(payload_with(mse, rollout, partial=True), "x.json")
    goals = summary["goals"]
    assert goals["inner_product_to_transformer"]["met"] is True
    assert goals["inner_product_to_transformer_new_states"]["value"] == pytest.approx(0.9)
    assert goals["inner_product_to_transformer_new_states"]["met"] is False
    assert (
        goals["least_squares_to_transformer"]["met"]
        and not goals["least_squares_to_transformer_new_states"]["met"]
    )
    best = goals["best_fe_rollout_100_to_mlp"]
    assert (best["model"], best["value"], best["met"]) == ("fe_least_squares", 0.55, False)
    assert summary["partial"] is True and summary["steps_trained"] == 700
    assert summary["per_step"]["points_per_step"]["fe"] == 60_000
    table = markdown({"paper_data": summary})
    assert "0.900 (missed)" in table and "| 700 | 1 | yes |" in table
