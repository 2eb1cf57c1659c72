"""Recursive least squares with a forgetting factor, and the standard errors of a coefficient."""

import numpy as np
import pytest
import torch

from fe_envs.encoder import FunctionEncoder, StreamingCoefficients

LAYOUTS = ["shared", "per_output"]


def make_encoder(layout="shared", regularization=1e-3, method="least_squares"):
    torch.manual_seed(0)
    return FunctionEncoder(
        2,
        3,
        n_basis=5,
        layout=layout,
        hidden_size=16,
        n_layers=2,
        regularization=regularization,
        method=method,
    )


def basis(encoder, xs):
    with torch.no_grad():
        return encoder.basis(encoder.normalize_x(torch.as_tensor(xs))).double().numpy()  # (d, m, k)


def weighted_reference(encoder, xs, ys, beta):
    """argmin Σ_i β^(d-1-i) |y_i − g_i c|² + n_β λ |c|², per output for per_output (float64 numpy)."""
    g, y = basis(encoder, xs), ys.astype(np.float64)
    w = beta ** np.arange(len(xs) - 1, -1, -1, dtype=np.float64)
    lam = encoder.config["regularization"]
    if encoder.layout == "shared":
        flat, yy, ww = g.reshape(-1, g.shape[-1]), y.reshape(-1), np.repeat(w, g.shape[1])
        system = (flat * ww[:, None]).T @ flat / w.sum() + lam * np.eye(flat.shape[1])
        return np.linalg.solve(system, (flat * ww[:, None]).T @ yy / w.sum())
    out = []
    for j in range(g.shape[1]):
        gj = g[:, j, :]
        system = (gj * w[:, None]).T @ gj / w.sum() + lam * np.eye(gj.shape[1])
        out.append(np.linalg.solve(system, (gj * w[:, None]).T @ y[:, j] / w.sum()))
    return np.stack(out)


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("chunks", [1, 7, 64])
def test_forgetting_is_weighted_least_squares_however_points_arrive(layout, chunks):
    encoder = make_encoder(layout)
    rng = np.random.default_rng(0)
    xs = rng.uniform(-1, 1, (64, 2)).astype(np.float32)
    ys = rng.normal(size=(64, 3)).astype(np.float32)
    stream = StreamingCoefficients(encoder, forgetting=0.9, buffer_size=5)
    for start in range(0, 64, chunks):
        stream.update(xs[start : start + chunks], ys[start : start + chunks])
    np.testing.assert_allclose(
        stream.coefficients, weighted_reference(encoder, xs, ys, 0.9), rtol=2e-4, atol=2e-5
    )
    assert stream.count == 64


def test_no_forgetting_is_the_batch_solve():
    encoder = make_encoder()
    rng = np.random.default_rng(1)
    xs, ys = rng.uniform(-1, 1, (40, 2)).astype(np.float32), rng.normal(size=(40, 3)).astype(np.float32)
    stream = StreamingCoefficients(encoder, forgetting=1.0)
    stream.update(xs, ys)
    np.testing.assert_allclose(stream.coefficients, encoder.compute_coefficients(xs, ys), atol=1e-5)


def test_after_a_change_forgetting_follows_the_new_function_and_the_full_stream_lags():
    encoder = make_encoder()
    rng = np.random.default_rng(2)
    c_old, c_new = rng.normal(size=5), rng.normal(size=5)

    def points(c, d):
        xs = rng.uniform(-1, 1, (d, 2)).astype(np.float32)
        return xs, (basis(encoder, xs) @ c).astype(np.float32)

    full, forgetting = StreamingCoefficients(encoder), StreamingCoefficients(encoder, forgetting=0.9)
    for stream in (full, forgetting):
        stream.update(*points(c_old, 200))
    new = [points(c_new, 1) for _ in range(60)]
    for xs, ys in new:  # one point at a time after the change
        full.update(xs, ys)
        forgetting.update(xs, ys)
    # Against the new function's own batch solve (the target an online estimate can reach).
    target = encoder.compute_coefficients(
        np.concatenate([x for x, _ in new]), np.concatenate([y for _, y in new])
    )
    scale = np.abs(target - c_old).max()
    error_forgetting = np.abs(forgetting.coefficients - target).max() / scale
    error_full = np.abs(full.coefficients - target).max() / scale
    assert error_forgetting < 0.05 < 0.5 < error_full, (error_forgetting, error_full)
    assert 5 * forgetting.residual < full.residual  # the full stream's fit no longer fits the points


@pytest.mark.parametrize("layout", LAYOUTS)
def test_standard_errors_cover_the_true_coefficients_at_their_rate(layout):
    # Data from the linear model itself, y = g(x) c + σ ε: 90 % intervals must hold c about 90 % of the time.
    encoder = make_encoder(layout, regularization=1e-9)
    rng = np.random.default_rng(3)
    shape = encoder.coefficient_shape
    covered = []
    for _ in range(200):
        c = rng.normal(size=shape)
        xs = rng.uniform(-1, 1, (30, 2)).astype(np.float32)
        g = basis(encoder, xs)
        clean = g @ c if layout == "shared" else np.einsum("dmk,mk->dm", g, c)
        stream = StreamingCoefficients(encoder)
        stream.update(xs, (clean + 0.1 * rng.normal(size=clean.shape)).astype(np.float32))
        z = np.abs(stream.coefficients - c) / stream.standard_errors
        covered.append(z <= 1.645)
    rate = float(np.mean(covered))
    assert 0.85 <= rate <= 0.95, rate


def test_bad_forgetting_and_inner_product_uncertainty_are_refused():
    for beta in (0.0, 1.5, -1, float("nan"), "0.9"):
        with pytest.raises(ValueError, match=r"forgetting must be a number in \(0, 1\]"):
            StreamingCoefficients(make_encoder(), forgetting=beta)
    stream = StreamingCoefficients(make_encoder(method="inner_product"))
    stream.update(np.zeros((3, 2), np.float32), np.zeros((3, 3), np.float32))
    with pytest.raises(ValueError, match="least_squares"):
        _ = stream.standard_errors
    with pytest.raises(ValueError, match="no points seen yet"):
        _ = StreamingCoefficients(make_encoder()).standard_errors
