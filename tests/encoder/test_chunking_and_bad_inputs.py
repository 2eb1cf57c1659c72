"""Coefficients and predictions computed in chunks equal the one-shot maths and stay within a bounded memory;
inputs that overflow float32 or arguments out of range fail with clear errors."""

import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

from fe_envs.encoder import FunctionEncoder, model


def data(f, d, n, m, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(f, d, n)).astype(np.float32), rng.normal(size=(f, d, m)).astype(np.float32)


@pytest.mark.parametrize("layout", ["shared", "per_output"])
@pytest.mark.parametrize("method", ["least_squares", "inner_product"])
@pytest.mark.parametrize("chunk", [16 * 40, 16 * 1000])  # chunks of points / several whole functions
def test_chunked_coefficients_and_predictions_equal_the_one_shot_ones(monkeypatch, layout, method, chunk):
    torch.manual_seed(0)
    encoder = FunctionEncoder(
        2, 3, n_basis=5, hidden_size=16, n_layers=2, layout=layout, method=method, residual=True
    )
    xs, ys = data(7, 300, 2, 3)
    # With gradients on, encode and decode take the whole batch in one shot, as training does.
    one_shot = encoder.compute_coefficients(torch.from_numpy(xs), torch.from_numpy(ys)).detach().numpy()
    one_shot_prediction = encoder.predict(torch.from_numpy(xs), torch.from_numpy(one_shot)).detach().numpy()
    monkeypatch.setattr(model, "CHUNK_ELEMENTS", chunk)
    widest = []
    basis = encoder.basis
    monkeypatch.setattr(encoder, "basis", lambda x: widest.append(basis(x).numel()) or basis(x))
    np.testing.assert_allclose(encoder.compute_coefficients(xs, ys), one_shot, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(encoder.predict(xs, one_shot), one_shot_prediction, rtol=1e-5, atol=1e-6)
    assert len(widest) > 2 and max(widest) <= chunk  # the chunk size bounds the largest intermediate


def test_coefficients_of_many_points_stay_near_the_data_size():
    # One shot, g alone would be 300 000 points × 4 outputs × 64 basis functions × 4 bytes = 307 MB, for
    # 7 MB of data. Peak memory (ru_maxrss) is read in a fresh process, before and after the call.
    script = textwrap.dedent(
        """
        import resource
        import numpy as np, torch
        from fe_envs.encoder import FunctionEncoder
        torch.manual_seed(0)
        encoder = FunctionEncoder(2, 4, n_basis=64, hidden_size=32, n_layers=2)
        rng = np.random.default_rng(0)
        xs = rng.normal(size=(300_000, 2)).astype(np.float32)
        ys = rng.normal(size=(300_000, 4)).astype(np.float32)
        encoder.compute_coefficients(xs[:1000], ys[:1000])
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        c = encoder.compute_coefficients(xs, ys)
        assert np.isfinite(c).all()
        print((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024)
        """
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert float(result.stdout) < 80  # MiB: data-sized copies and 16 MiB chunks, not 300+ MB


@pytest.mark.parametrize("method", ["least_squares", "inner_product"])
@pytest.mark.parametrize("value", [1e30, 1e38, 3.4e38])
def test_inputs_that_overflow_float32_raise_instead_of_returning_nan(method, value):
    torch.manual_seed(0)
    encoder = FunctionEncoder(2, 3, n_basis=5, hidden_size=16, n_layers=2, method=method)
    xs, ys = np.full((10, 2), value, np.float32), np.full((10, 3), value, np.float32)
    with pytest.raises(ValueError, match="overflowed to inf or NaN"):
        encoder.compute_coefficients(xs, ys)
    with pytest.raises(ValueError, match="predictions overflowed"):
        encoder.predict(xs, np.full(5, 1e10, np.float32))


@pytest.mark.parametrize("name", ["gram_penalty", "regularization"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -1.0, "0.1"])
def test_penalties_must_be_finite_and_non_negative(name, value):
    with pytest.raises(ValueError, match=f"{name} must be a finite number >= 0"):
        FunctionEncoder(2, 3, **{name: value})


@pytest.mark.parametrize("n_steps", [-1, 0, 2.5, True])
def test_fit_refuses_a_step_count_that_trains_nothing(n_steps):
    encoder = FunctionEncoder(2, 3, n_basis=5, hidden_size=16, n_layers=1)
    xs, ys = data(3, 20, 2, 3)
    with pytest.raises(ValueError, match="n_steps must be an integer >= 1"):
        encoder.fit(xs, ys, n_steps=n_steps, progress=False)
    with pytest.raises(ValueError, match="n_steps must be"):
        encoder.fit_batches([(xs, ys)], n_steps=n_steps, progress=False)
    assert encoder.trained_method is None


def test_fit_batches_refuses_an_empty_stream_and_bad_learning_rates():
    encoder = FunctionEncoder(2, 3, n_basis=5, hidden_size=16, n_layers=1)
    with pytest.raises(ValueError, match="batches yielded no data"):
        encoder.fit_batches([], progress=False)
    assert encoder.trained_method is None
    with pytest.raises(ValueError, match="lr must be a finite number > 0"):
        encoder.fit_batches([data(3, 20, 2, 3)], lr=math.nan, progress=False)
