"""StreamingCoefficients solves once per state: coefficients, standard_errors and residual asked after the
same updates share one solve, and any update or reset makes the next answer a fresh solve."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from threadpoolctl import threadpool_info, threadpool_limits

from fe_envs.encoder import FunctionEncoder, StreamingCoefficients, streaming


def make_encoder() -> FunctionEncoder:
    torch.manual_seed(0)
    return FunctionEncoder(3, 2, n_basis=6, hidden_size=16, n_layers=1, method="least_squares")


def answers(stream: StreamingCoefficients) -> tuple:
    return stream.coefficients, stream.standard_errors, stream.residual


@pytest.mark.parametrize("forgetting", [1.0, 0.9])
def test_answers_after_any_updates_equal_a_fresh_stream_fed_the_same_points(forgetting):
    encoder, rng = make_encoder(), np.random.default_rng(0)
    cached = StreamingCoefficients(encoder, buffer_size=4, forgetting=forgetting)
    seen_x, seen_y = [], []
    for step in range(40):
        d = 1 + step % 3
        x, y = rng.normal(size=(d, 3)).astype(np.float32), rng.normal(size=(d, 2)).astype(np.float32)
        cached.update(x, y)
        seen_x.append(x)
        seen_y.append(y)
        if step % 4 == 0:  # asked twice in a row: the second answer is the cached one
            first, second = answers(cached), answers(cached)
            for a, b in zip(first, second, strict=True):
                np.testing.assert_array_equal(a, b)
            # The cache holds what solving the current sums again gives, exactly.
            c, system = cached._solve_now()
            np.testing.assert_array_equal(cached._solve()[0], c)
            np.testing.assert_array_equal(cached._solve()[1], system)
            np.testing.assert_array_equal(cached._residual(), cached._residual_sum(c))
            # And a stream fed the same points in other batches agrees (float32 batch sums: rounding).
            fresh = StreamingCoefficients(encoder, buffer_size=4, forgetting=forgetting)
            for xs, ys in zip(seen_x, seen_y, strict=True):
                fresh.update(xs, ys)
            for a, b in zip(first, answers(fresh), strict=True):
                np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
        if step == 20:
            cached.reset()
            seen_x, seen_y = [], []
            with pytest.raises(ValueError, match="no points seen yet"):
                _ = cached.coefficients  # no stale answer survives a reset


def test_the_answers_are_copies_that_callers_may_change():
    stream = StreamingCoefficients(make_encoder())
    stream.update(np.ones((5, 3), np.float32), np.ones((5, 2), np.float32))
    c, errors = stream.coefficients, stream.standard_errors
    c[:] = 99.0
    errors[:] = 99.0
    assert not np.any(stream.coefficients == 99.0) and not np.any(stream.standard_errors == 99.0)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_point_is_refused_and_large_finite_ones_are_not(bad):
    stream = StreamingCoefficients(make_encoder())
    x = np.zeros((2, 3), np.float32)
    x[1, 2] = bad
    with pytest.raises(ValueError, match="NaN or inf"):
        stream.update(x, np.zeros((2, 2), np.float32))
    assert stream.count == 0
    huge = np.full((4, 3), np.finfo(np.float32).max, np.float32)  # a float32 sum would overflow
    stream.update(huge, np.full((4, 2), -np.finfo(np.float32).max, np.float32))
    assert stream.count == 4


def test_blas_threads_are_one_inside_a_solve_and_as_they_were_after():
    if not any(lib["user_api"] == "blas" for lib in threadpool_info()):
        pytest.skip("no BLAS library found by threadpoolctl")
    libraries = streaming._blas_libraries()
    for threads in (1, 2):
        with threadpool_limits(threads, user_api="blas"):
            before = [lib.num_threads for lib in libraries]
            with streaming._single_threaded_blas():
                assert all(lib.num_threads == 1 for lib in libraries)
            assert [lib.num_threads for lib in libraries] == before
