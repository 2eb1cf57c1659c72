"""Training: the encoder learns a function family, generalises, and the residual variant helps."""

import numpy as np
import pytest
import torch

from fe_envs.encoder import FunctionEncoder
from fe_envs.encoder.families import quadratics


def trained(method="least_squares", residual=False, mean_function=False, n_steps=300, seed=0):
    torch.manual_seed(seed)
    encoder = FunctionEncoder(1, 1, n_basis=8, method=method, residual=residual, hidden_size=48, n_layers=2)
    xs, ys, _ = quadratics(500, 100, seed=seed, mean_function=mean_function)
    history = encoder.fit(xs, ys, n_steps=n_steps, progress=False, seed=seed)
    return encoder, history


@pytest.fixture(scope="module")
def quadratic_encoder():
    return trained()


def test_learns_quadratics_to_low_held_out_error(quadratic_encoder):
    encoder, history = quadratic_encoder
    assert len(history) == 300
    assert np.mean(history[-20:]) < 0.1 * np.mean(history[:20])
    xs, ys, _ = quadratics(100, 100, seed=99)
    held_out = encoder.evaluate(xs, ys, n_examples=30)["mse"]
    untrained = FunctionEncoder(1, 1, n_basis=8, hidden_size=48, n_layers=2)
    untrained.fit_normalization(xs, ys)
    assert held_out < 0.01
    assert held_out < 0.05 * untrained.evaluate(xs, ys, n_examples=30)["mse"]


def test_represents_unseen_linear_combinations(quadratic_encoder):
    encoder, _ = quadratic_encoder
    xs, ys, _ = quadratics(2, 200, seed=7)
    grid = np.linspace(-1, 1, 200, dtype=np.float32)[:, None]
    # Two training-family members on one grid, and a combination far outside the training range.
    f1 = 2 * grid**2 - grid + 1
    f2 = -(grid**2) + 3 * grid - 2
    combo = 4 * f1 - 3 * f2  # coefficients up to 11, outside (-3, 3)
    pred = encoder.predict_from_examples(grid[::4], combo[::4], grid)
    relative_error = np.mean((pred - combo) ** 2) / np.mean(combo**2)
    assert relative_error < 0.01
    c_combo = encoder.compute_coefficients(grid, combo)
    c_sum = 4 * encoder.compute_coefficients(grid, f1) - 3 * encoder.compute_coefficients(grid, f2)
    # Exact up to float32 rounding, amplified by the Gram matrix's conditioning: scale the tolerance.
    np.testing.assert_allclose(c_combo, c_sum, rtol=1e-3, atol=1e-3 * np.abs(c_sum).max())


def test_residual_variant_beats_plain_on_a_family_with_a_mean_function():
    xs, ys, _ = quadratics(100, 100, seed=98, mean_function=True)
    results = {}
    for residual in (False, True):
        encoder, _ = trained("inner_product", residual, mean_function=True, n_steps=300)
        results[residual] = encoder.evaluate(xs, ys, n_examples=20)["mse"]
    assert results[True] < 0.6 * results[False], results


def test_orthonormality_gap_shrinks_with_inner_product_training():
    torch.manual_seed(0)
    encoder = FunctionEncoder(1, 1, n_basis=3, method="inner_product", hidden_size=32, n_layers=2)
    xs, ys, _ = quadratics(300, 100, seed=0)
    grid = np.linspace(-1, 1, 500, dtype=np.float32)[:, None]
    encoder.fit_normalization(xs, ys)
    before = encoder.orthonormality_gap(grid)
    encoder.fit(xs, ys, n_steps=300, progress=False)
    after = encoder.orthonormality_gap(grid)
    assert after < 0.5 * before, (before, after)


def test_fit_batches_trains_from_a_generator():
    torch.manual_seed(0)
    encoder = FunctionEncoder(1, 1, n_basis=8, hidden_size=48, n_layers=2)

    def batches():
        seed = 0
        while True:
            xs, ys, _ = quadratics(10, 100, seed=seed)
            seed += 1
            yield xs, ys

    history = encoder.fit_batches(batches(), n_steps=200, progress=False)
    assert len(history) == 200
    xs, ys, _ = quadratics(50, 100, seed=12345)
    assert encoder.evaluate(xs, ys)["mse"] < 0.05
    assert encoder.trained_method == "least_squares"


def test_fit_logs_to_tensorboard(tmp_path):
    pytest.importorskip("tensorboard")
    encoder = FunctionEncoder(1, 1, n_basis=4, hidden_size=8, n_layers=1)
    xs, ys, _ = quadratics(20, 50)
    encoder.fit(xs, ys, n_steps=3, progress=False, log_dir=str(tmp_path))
    assert any(p.name.startswith("events.out.tfevents") for p in tmp_path.iterdir())


def test_gradient_clipping_happens_before_the_step(monkeypatch):
    encoder = FunctionEncoder(1, 1, n_basis=4, hidden_size=8, n_layers=1)
    xs, ys, _ = quadratics(20, 50)
    calls = []
    clip = torch.nn.utils.clip_grad_norm_
    step = torch.optim.Adam.step
    monkeypatch.setattr(
        torch.nn.utils, "clip_grad_norm_", lambda *a, **k: calls.append("clip") or clip(*a, **k)
    )
    monkeypatch.setattr(
        torch.optim.Adam, "step", lambda self, *a, **k: calls.append("step") or step(self, *a, **k)
    )
    encoder.fit(xs, ys, n_steps=2, progress=False)
    assert calls == ["clip", "step", "clip", "step"]


def test_fit_records_the_training_coefficients_statistics(quadratic_encoder, tmp_path):
    encoder, _ = quadratic_encoder
    xs, ys, _ = quadratics(500, 100, seed=0)  # the training data of the fixture
    coefficients = encoder.compute_coefficients(xs, ys)
    np.testing.assert_allclose(encoder.coefficient_mean.numpy(), coefficients.mean(0), rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(encoder.coefficient_std.numpy(), coefficients.std(0), rtol=1e-3, atol=1e-3)
    assert encoder.coefficient_std.min() > 0
    encoder.save(tmp_path / "e.pt")
    loaded = FunctionEncoder.load(tmp_path / "e.pt")
    np.testing.assert_array_equal(loaded.coefficient_mean.numpy(), encoder.coefficient_mean.numpy())
