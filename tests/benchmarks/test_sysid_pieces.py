"""The pieces behind benchmarks.sysid's new figures: orthonormal initialisation, convergence, the probe."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from benchmarks import cosine_similarity as cosine
from benchmarks.sysid.training import converged, steps_to
from fe_envs.encoder import FunctionEncoder


@pytest.mark.parametrize("layout", ["shared", "per_output"])
def test_orthonormalize_gives_the_identity_gram_matrix_without_a_ridge(layout):
    torch.manual_seed(0)
    encoder = FunctionEncoder(3, 2, 6, layout=layout, hidden_size=32, n_layers=2)
    xs = torch.randn(400, 3)
    assert encoder.orthonormality_gap(xs) > 1e-3
    encoder.orthonormalize_(xs, ridge=0.0)
    assert encoder.orthonormality_gap(xs) < 1e-8


def test_orthonormalize_with_a_ridge_shrinks_only_weak_directions():
    torch.manual_seed(0)
    encoder = FunctionEncoder(3, 1, 6, layout="per_output", hidden_size=32, n_layers=2)
    xs = torch.randn(400, 3)
    encoder.orthonormalize_(xs, ridge=0.01)
    with torch.no_grad():
        g = encoder.basis(encoder.normalize_x(xs))[:, 0]
        eigenvalues = torch.linalg.eigvalsh(g.T @ g / len(xs))
    # G (G + ρ λ_max I)⁻¹ has eigenvalues λ / (λ + ρ λ_max) < 1, the strongest at 1 / (1 + ρ).
    assert float(eigenvalues.max()) == pytest.approx(1 / 1.01, rel=1e-4)
    assert float(eigenvalues.min()) > 0


def test_orthonormalize_on_an_orthonormal_basis_under_inner_product_matches_least_squares():
    torch.manual_seed(0)
    encoder = FunctionEncoder(2, 1, 5, method="inner_product", hidden_size=32, n_layers=2)
    xs = torch.randn(300, 2)
    ys = torch.sin(xs[:, :1]) + xs[:, 1:] ** 2
    encoder.orthonormalize_(xs, ridge=0.0)
    inner = encoder.compute_coefficients(xs, ys, method="inner_product")
    least = encoder.compute_coefficients(xs, ys, method="least_squares")
    assert torch.allclose(inner, least, atol=1e-3)


def test_orthonormalize_needs_as_many_points_as_basis_functions():
    encoder = FunctionEncoder(2, 1, 8, hidden_size=16, n_layers=1)
    with pytest.raises(ValueError, match="at least 8 points"):
        encoder.orthonormalize_(torch.randn(5, 2))
    with pytest.raises(ValueError, match="ridge"):
        encoder.orthonormalize_(torch.randn(20, 2), ridge=-1.0)


def test_converged_reads_the_last_fifth_of_the_median_curve():
    steps = [1, 20, 40, 60, 80, 100]
    flat = [[1.0, 0.5, 0.3, 0.2, 0.2, 0.199]] * 3
    falling = [[1.0, 0.8, 0.6, 0.4, 0.3, 0.2]] * 3
    assert converged(steps, flat)["converged"] is True
    assert converged(steps, falling) == {"last_fifth_gain": pytest.approx(1 / 3), "converged": False}
    assert steps_to(steps, falling, 0.5) == 60 and steps_to(steps, falling, 0.1) is None


def test_linear_probe_r2_is_one_for_a_linear_target_and_near_zero_for_noise():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(120, 5))
    targets = np.stack([x @ rng.normal(size=5) for _ in range(14)], axis=1)
    exact = cosine.probe_r2(x[:80], targets[:80], x[80:], targets[80:])
    assert min(exact["r2"].values()) > 0.99
    noise = rng.normal(size=(120, 14))
    assert cosine.probe_r2(x[:80], noise[:80], x[80:], noise[80:])["r2_median"] < 0.2


def fake_data(n_test: int = 5, n_points: int = 120, seed: int = 0):
    """A Data of random functions on random inputs, the shapes of the Half-Cheetah comparison."""
    from benchmarks.sysid.config import N_IN, N_OUT, N_TASK, Data

    g = torch.Generator().manual_seed(seed)
    y = {split: torch.randn(n_test, n_points, N_OUT, generator=g) for split in ("train", "test", "ood")}
    task = {split: 1 + 0.1 * torch.rand(n_test, N_TASK, generator=g) for split in y}
    return Data(
        torch.randn(n_points, N_IN, generator=g),
        y,
        task,
        torch.zeros(N_IN),
        torch.ones(N_IN),
        torch.ones(N_OUT),
        torch.ones(N_TASK),
        torch.ones(N_TASK),
    )


def test_linear_combinations_are_combinations_of_two_held_out_functions():
    from benchmarks.sysid.transfer import COEFFICIENT_RANGE, SPLIT, add_linear_combinations

    data = fake_data()
    add_linear_combinations(data, 6)
    combined, test = data.y[SPLIT], data.y["test"]
    assert combined.shape == (6, *test.shape[1:]) and torch.isnan(data.task[SPLIT]).all()
    basis = test.reshape(test.shape[0], -1).T.double()
    for row in combined:
        weights = torch.linalg.lstsq(basis, row.reshape(-1, 1).double()).solution.squeeze(1)
        used = weights.abs() > 1e-6
        assert int(used.sum()) == 2
        assert all(COEFFICIENT_RANGE[0] <= float(w) <= COEFFICIENT_RANGE[1] for w in weights[used])


def test_paper_scale_builds_the_papers_architectures_and_takes_a_step():
    import dataclasses

    from benchmarks.sysid.config import LABELS, SCALES
    from benchmarks.sysid.models import build_model
    from benchmarks.sysid.training import train_lockstep

    paper = SCALES["paper"]
    assert (paper.n_steps, paper.n_basis, paper.n_examples, paper.n_functions) == (1000, 100, 5000, 200)
    # The paper's networks, with batches small enough for a CPU test.
    small = dataclasses.replace(
        paper,
        functions_per_step=2,
        n_examples=40,
        n_queries=40,
        tf_examples=20,
        tf_queries=20,
        eval_examples=40,
        eval_queries=40,
        curve_functions=2,
        curve_queries=20,
        eval_chunk=2,
    )
    data = fake_data(n_test=3, n_points=200)
    models = [build_model(name, data, small, 0, "cpu") for name in LABELS]
    configs = {m.name: m.config for m in models}
    assert configs["fe_inner_product"]["hidden_size"] == 700 and configs["fe_inner_product"]["n_basis"] == 100
    assert configs["mlp"]["hidden_size"] == 1000 and configs["transformer"]["d_model"] == 200
    record = train_lockstep(models, small, 1, 0, curves=True, log="paper smoke")
    assert all(np.isfinite(record[m.name]["test"]).all() for m in models)


def test_new_state_queries_are_states_no_model_trained_on_with_the_true_deltas():
    import gymnasium as gym

    from benchmarks.sysid.config import SCALES, load_data
    from benchmarks.sysid.training import new_state_queries

    scale = SCALES["tiny"]
    data, _ = load_data(scale, "cpu")
    x, y = new_state_queries(data, scale)
    assert x.shape == (scale.eval_queries, 23) and y.shape == (
        data.task["test"].shape[0],
        scale.eval_queries,
        17,
    )
    seen = {row.tobytes() for row in data.x[:, :17].numpy()}
    assert not any(row.tobytes() in seen for row in x[:, :17].numpy())
    env = gym.make("fe/HalfCheetahHiP-v0", n_example_points=0).unwrapped
    for i in (0, data.task["test"].shape[0] - 1):
        env.set_hidden_params(data.task["test"][i].double().numpy())
        truth = env.simulate_transitions(x.double().numpy())
        np.testing.assert_allclose(y[i].numpy(), truth, rtol=1e-3, atol=1e-4)
    env.close()


def test_new_state_queries_of_a_dataset_that_covers_the_whole_pool_are_simulated_states():
    from benchmarks.sysid.config import SCALES, load_data
    from benchmarks.sysid.training import new_state_queries
    from fe_envs.envs.half_cheetah_hip import load_state_pool

    scale = SCALES["tiny"]
    data, _ = load_data(scale, "cpu")
    qpos, qvel = load_state_pool()
    states = torch.as_tensor(np.concatenate([qpos[:, 1:], qvel], axis=1), dtype=data.x.dtype)
    covering = dataclasses.replace(data, x=torch.cat([states, torch.zeros(len(states), 6)], dim=1))
    x, _ = new_state_queries(covering, scale)
    seen = {row.tobytes() for row in covering.x[:, :17].numpy()}
    assert x.shape == (scale.eval_queries, 23)
    assert not any(row.tobytes() in seen for row in x[:, :17].numpy())


def test_points_changes_the_inputs_and_names_the_files(tmp_path):
    root = Path(__file__).resolve().parents[2]
    command = [sys.executable, "-m", "benchmarks.sysid", "--scale", "tiny", "--out-dir", str(tmp_path)]
    too_few = subprocess.run(command + ["--points", "150"], cwd=root, capture_output=True, text=True)
    assert too_few.returncode == 2 and "--points must be at least 200" in too_few.stderr
    assert "got 150" in too_few.stderr
    args = ["--points", "250", "--seeds", "1", "--models", "fe_least_squares", "--cache-dir", str(tmp_path)]
    done = subprocess.run(command + args, cwd=root, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    payload = json.loads((tmp_path / "sysid_tiny_250points_mlp-fe_least_squares.json").read_text())
    assert payload["data"]["points_per_function"] == 250 and payload["scale"]["n_points"] == 250
    assert sorted(p.name for p in tmp_path.glob("*.pt"))[0].startswith("tiny_250points_")
