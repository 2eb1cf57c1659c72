"""The encoder's mathematical claims: linearity, least squares vs inner product, streaming = batch."""

import numpy as np
import pytest
import torch

from fe_envs.encoder import FunctionEncoder, StreamingCoefficients, solvers

LAYOUTS = ["shared", "per_output"]
METHODS = ["least_squares", "inner_product"]


def make_encoder(method="least_squares", layout="shared", residual=False, regularization=1e-3):
    torch.manual_seed(0)
    return FunctionEncoder(
        2,
        3,
        n_basis=6,
        method=method,
        layout=layout,
        residual=residual,
        hidden_size=16,
        n_layers=2,
        regularization=regularization,
    )


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("method", METHODS)
def test_coefficients_are_linear_in_the_function(method, layout):
    encoder = make_encoder(method, layout)
    rng = np.random.default_rng(0)
    xs = rng.normal(size=(40, 2)).astype(np.float32)
    f1 = rng.normal(size=(40, 3)).astype(np.float32)
    f2 = rng.normal(size=(40, 3)).astype(np.float32)
    a, b = 2.5, -0.75
    combined = encoder.compute_coefficients(xs, a * f1 + b * f2)
    separate = a * encoder.compute_coefficients(xs, f1) + b * encoder.compute_coefficients(xs, f2)
    np.testing.assert_allclose(combined, separate, rtol=1e-4, atol=1e-4)
    # The check can fail: a nonlinear map (squaring the targets) breaks the identity.
    squared = encoder.compute_coefficients(xs, (a * f1 + b * f2) ** 2)
    assert not np.allclose(squared, separate, atol=1e-2)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_least_squares_equals_inner_product_on_an_orthonormal_basis(layout):
    d, m, k = 64, 2, 5
    rng = np.random.default_rng(1)
    # Orthonormal columns under the empirical inner product (1/d) Σ_i: Q from a QR, times √d.
    raw = rng.normal(size=(d * m, k)) if layout == "shared" else rng.normal(size=(m, d, k))
    if layout == "shared":
        q = np.linalg.qr(raw)[0] * np.sqrt(d)
        g = torch.tensor(q.reshape(1, d, m, k))
    else:
        q = np.stack([np.linalg.qr(raw[j])[0] for j in range(m)]) * np.sqrt(d)  # (m, d, k)
        g = torch.tensor(q.transpose(1, 0, 2)[None])  # (1, d, m, k)
    ys = torch.tensor(rng.normal(size=(1, d, m)))
    ip, _ = solvers.coefficients(g, ys, method="inner_product", layout=layout, regularization=0.0)
    ls, gram_matrix = solvers.coefficients(g, ys, method="least_squares", layout=layout, regularization=1e-10)
    eye = torch.eye(k, dtype=gram_matrix.dtype).expand_as(gram_matrix)
    torch.testing.assert_close(gram_matrix, eye, rtol=0, atol=1e-10)
    torch.testing.assert_close(ls, ip, rtol=1e-7, atol=1e-7)
    # On a non-orthonormal basis the two differ: the equality above is not automatic.
    skewed = g * torch.linspace(0.5, 2.0, k, dtype=g.dtype)
    ip2, _ = solvers.coefficients(skewed, ys, method="inner_product", layout=layout, regularization=0)
    ls2, _ = solvers.coefficients(skewed, ys, method="least_squares", layout=layout, regularization=0)
    assert not torch.allclose(ip2, ls2, atol=1e-3)


def test_least_squares_recovers_a_function_in_the_span_exactly():
    encoder = make_encoder("least_squares", regularization=0.0)
    xs = torch.randn(100, 2, generator=torch.Generator().manual_seed(3))
    true_c = torch.randn(6, generator=torch.Generator().manual_seed(4))
    with torch.no_grad():
        ys = encoder.predict(xs, true_c)
        recovered = encoder.compute_coefficients(xs, ys)
    torch.testing.assert_close(recovered, true_c, rtol=1e-3, atol=1e-3)


@pytest.mark.parametrize("residual", [False, True])
@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("method", METHODS)
def test_streaming_equals_batch(method, layout, residual):
    encoder = make_encoder(method, layout, residual)
    rng = np.random.default_rng(2)
    xs = rng.normal(size=(300, 2)).astype(np.float32)
    ys = rng.normal(size=(300, 3)).astype(np.float32)
    stream = StreamingCoefficients(encoder, buffer_size=32)
    # Uneven chunk sizes: single points, chunks that overflow the buffer, one larger than it.
    start = 0
    for size in [1, 1, 5, 31, 2, 64, 1, 100, 95]:
        stream.update(xs[start : start + size], ys[start : start + size])
        start += size
        expected = encoder.compute_coefficients(xs[:start], ys[:start])
        np.testing.assert_allclose(stream.coefficients, expected, rtol=1e-3, atol=1e-4)
    assert start == 300 and stream.count == 300
    stream.reset()
    with pytest.raises(ValueError, match="no points seen"):
        _ = stream.coefficients


def normalised_sums(encoder, xs, ys):
    """G and b of the least-squares solve, in float64 numpy, from the encoder's own basis outputs."""
    with torch.no_grad():
        xs_n = encoder.normalize_x(torch.as_tensor(xs))
        g = encoder.basis(xs_n).double().numpy()  # (d, m, k)
        y = (torch.as_tensor(ys) / encoder.y_scale - encoder.average(xs_n)).double().numpy()  # (d, m)
    if encoder.layout == "shared":
        return np.einsum("dmk,dml->kl", g, g) / len(g), np.einsum("dm,dmk->k", y, g) / len(g)
    return np.einsum("dmk,dml->mkl", g, g) / len(g), np.einsum("dm,dmk->mk", y, g) / len(g)


def with_a_dead_basis_function(encoder, dead=5):
    """The encoder with basis function ``dead`` zero everywhere: its Gram matrix is exactly singular."""
    last = [module for module in encoder.basis_net if isinstance(module, torch.nn.Linear)][-1]
    outputs = [j * encoder.n_basis + dead for j in range(encoder.output_dim)]
    with torch.no_grad():
        last.weight[outputs] = 0
        last.bias[outputs] = 0
    return encoder


@pytest.mark.parametrize("layout", LAYOUTS)
def test_a_singular_gram_at_lambda_zero_gives_the_minimum_norm_solution(layout):
    # λ = 0 and a Gram matrix with an exact zero row: Cholesky fails, and the fallback must give the
    # minimum-norm least-squares solution pinv(G) b, every call, in the batch and the streaming solver alike.
    encoder = with_a_dead_basis_function(make_encoder(layout=layout, regularization=0.0))
    rng = np.random.default_rng(6)
    xs = rng.normal(size=(40, 2)).astype(np.float32)
    ys = rng.normal(size=(40, 3)).astype(np.float32)
    gram_matrix, b = normalised_sums(encoder, xs, ys)
    expected = (np.linalg.pinv(gram_matrix) @ b[..., None])[..., 0]
    assert np.all(expected[..., 5] == 0) and np.abs(expected).max() > 0.5
    for _ in range(10):
        np.testing.assert_allclose(encoder.compute_coefficients(xs, ys), expected, rtol=1e-3, atol=1e-3)
    stream = StreamingCoefficients(encoder)
    stream.update(xs, ys)
    np.testing.assert_allclose(stream.coefficients, expected, rtol=1e-3, atol=1e-3)


def test_the_solver_splits_a_duplicated_basis_function_evenly_at_lambda_zero():
    # G of basis functions g_0, g_0, g_2 (exact in float64: Cholesky meets a zero pivot): any c_0 + c_1
    # fits, and the minimum-norm solution halves it.
    gram_matrix = torch.tensor([[4.0, 4.0, 0.0], [4.0, 4.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    b = torch.tensor([[8.0, 8.0, 3.0], [-4.0, -4.0, 0.5]], dtype=torch.float64)  # two functions
    c = solvers.solve_regularised(gram_matrix.expand(2, 3, 3), b, 0.0)
    expected = (np.linalg.pinv(gram_matrix.numpy()) @ b.numpy()[..., None])[..., 0]
    np.testing.assert_allclose(expected, [[1.0, 1.0, 3.0], [-0.5, -0.5, 0.5]], atol=1e-12)
    torch.testing.assert_close(c, torch.from_numpy(expected), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_a_large_lambda_is_the_ridge_solution(layout):
    # λ = 10 dominates G here: c = (G + λI)⁻¹ b, not G⁻¹ b (nor λ², nor λ·d), in both solvers.
    encoder = make_encoder(layout=layout, regularization=10.0)
    rng = np.random.default_rng(7)
    xs = rng.normal(size=(50, 2)).astype(np.float32)
    ys = rng.normal(size=(50, 3)).astype(np.float32)
    gram_matrix, b = normalised_sums(encoder, xs, ys)
    expected = np.linalg.solve(gram_matrix + 10.0 * np.eye(6), b[..., None])[..., 0]
    unregularised = np.linalg.solve(gram_matrix, b[..., None])[..., 0]
    assert np.abs(unregularised).max() > 10 * np.abs(expected).max()  # λ matters: the check can fail
    np.testing.assert_allclose(encoder.compute_coefficients(xs, ys), expected, rtol=1e-4, atol=1e-6)
    stream = StreamingCoefficients(encoder, buffer_size=16)
    for start in range(0, 50, 10):
        stream.update(xs[start : start + 10], ys[start : start + 10])
    np.testing.assert_allclose(stream.coefficients, expected, rtol=1e-4, atol=1e-6)


def test_streaming_follows_the_encoder_after_its_weights_change():
    # The stream keeps a numpy copy of the weights, retaken at reset only when they changed: after a load
    # (in place, as training's optimiser steps are) the next function must be encoded with the new basis.
    encoder = make_encoder()
    rng = np.random.default_rng(8)
    xs = rng.normal(size=(30, 2)).astype(np.float32)
    ys = rng.normal(size=(30, 3)).astype(np.float32)
    stream = StreamingCoefficients(encoder)
    stream.update(xs, ys)
    before = stream.coefficients
    torch.manual_seed(1)
    encoder.load_state_dict(FunctionEncoder(**encoder.config).state_dict())
    stream.reset()
    stream.update(xs, ys)
    after = encoder.compute_coefficients(xs, ys)
    assert not np.allclose(before, after, atol=1e-2)
    np.testing.assert_allclose(stream.coefficients, after, rtol=1e-3, atol=1e-4)


def test_streaming_rejects_bad_points_and_keeps_what_it_had():
    encoder = make_encoder()
    stream = StreamingCoefficients(encoder)
    stream.update(np.zeros((3, 2), np.float32), np.ones((3, 3), np.float32))
    before = stream.coefficients.copy()
    with pytest.raises(ValueError, match=r"shape \(d, 2\)"):
        stream.update(np.zeros((3, 5)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN or inf"):
        stream.update(np.full((1, 2), np.nan), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="3 points but ys has 2"):
        stream.update(np.zeros((3, 2)), np.zeros((2, 3)))
    np.testing.assert_array_equal(stream.coefficients, before)
    assert stream.count == 3


def test_batched_coefficients_match_one_at_a_time():
    encoder = make_encoder(layout="per_output")
    rng = np.random.default_rng(5)
    xs = rng.normal(size=(4, 30, 2)).astype(np.float32)
    ys = rng.normal(size=(4, 30, 3)).astype(np.float32)
    batched = encoder.compute_coefficients(xs, ys)
    assert batched.shape == (4, 3, 6)
    for i in range(4):
        np.testing.assert_allclose(batched[i], encoder.compute_coefficients(xs[i], ys[i]), atol=1e-5)
    predictions = encoder.predict(xs, batched)
    assert predictions.shape == (4, 30, 3)


def test_numpy_in_numpy_out_and_torch_keeps_gradients():
    encoder = make_encoder()
    xs, ys = torch.randn(20, 2), torch.randn(20, 3)
    c = encoder.compute_coefficients(xs, ys)
    assert isinstance(c, torch.Tensor) and c.requires_grad
    c_np = encoder.compute_coefficients(xs.numpy(), ys.numpy())
    assert isinstance(c_np, np.ndarray) and c_np.dtype == np.float32
    np.testing.assert_allclose(c_np, c.detach().numpy(), atol=1e-6)
