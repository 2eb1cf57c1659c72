"""FixedInputs and ExampleCoefficients: the basis at fixed inputs, computed once, gives the coefficients."""

import numpy as np
import pytest
import torch

import fe_envs.encoder.model as model_module
from fe_envs.encoder.fixed_inputs import ExampleCoefficients, FixedInputs, declares_fixed_inputs

from .test_maths import LAYOUTS, METHODS, make_encoder


def data(points=50, functions=None, seed=0):
    rng = np.random.default_rng(seed)
    xs = rng.uniform(-1, 1, (points, 2)).astype(np.float32)
    shape = (points, 3) if functions is None else (functions, points, 3)
    return xs, rng.normal(size=shape).astype(np.float32)


@pytest.mark.parametrize("residual", [False, True])
@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("method", METHODS)
def test_coefficients_equal_compute_coefficients(method, layout, residual):
    encoder = make_encoder(method, layout, residual)
    xs, ys = data(functions=4)
    fixed = encoder.fixed_inputs(xs)
    expected = encoder.compute_coefficients(np.broadcast_to(xs, (4, *xs.shape)), ys)
    np.testing.assert_allclose(fixed.coefficients(ys), expected, rtol=1e-4, atol=1e-5)
    one = fixed.coefficients(ys[1])
    assert one.shape == encoder.coefficient_shape and isinstance(one, np.ndarray)
    np.testing.assert_allclose(one, encoder.compute_coefficients(xs, ys[1]), rtol=1e-4, atol=1e-5)
    # Tensors in, tensors out.
    as_tensor = fixed.coefficients(torch.as_tensor(ys[1]))
    assert isinstance(as_tensor, torch.Tensor)
    np.testing.assert_allclose(as_tensor.numpy(), one, rtol=1e-6, atol=1e-7)


def test_points_in_several_blocks_give_the_one_block_answer(monkeypatch):
    encoder = make_encoder()
    xs, ys = data(points=300)
    whole = encoder.fixed_inputs(xs).coefficients(ys)
    # The widest intermediate is the basis output, m·k = 18 values a point: 40 points a block, 8 blocks.
    monkeypatch.setattr(model_module, "CHUNK_ELEMENTS", 18 * 40)
    blocked = encoder.fixed_inputs(xs)
    assert len(blocked._rows) == 8
    np.testing.assert_allclose(blocked.coefficients(ys), whole, rtol=1e-4, atol=1e-5)


def test_a_singular_gram_without_regularisation_gives_the_minimum_norm_answer():
    encoder = make_encoder(regularization=0.0)
    xs, ys = data(points=1)  # 1 point, 3 outputs, 6 basis functions: G has rank 3 at most
    np.testing.assert_allclose(
        encoder.fixed_inputs(xs).coefficients(ys), encoder.compute_coefficients(xs, ys), atol=1e-4
    )


def test_matches_only_the_same_inputs_and_weights():
    encoder = make_encoder()
    xs, _ = data()
    fixed = encoder.fixed_inputs(xs)
    assert fixed.matches(xs.copy()) and fixed.matches(np.stack([xs, xs]))
    assert fixed.matches(torch.as_tensor(xs))
    other = xs.copy()
    other[3, 1] += 1e-3
    assert not fixed.matches(other) and not fixed.matches(np.stack([xs, other]))
    assert not fixed.matches(xs[:-1])
    with torch.no_grad():  # an optimiser step changes the basis in place
        next(encoder.parameters()).add_(0.1)
    assert not fixed.matches(xs)


def test_bad_values_are_refused_with_the_expected_shapes():
    encoder = make_encoder()
    xs, ys = data()
    fixed = encoder.fixed_inputs(xs)
    with pytest.raises(ValueError, match=r"values at the 50 fixed inputs, shape \(50, 3\).*got \(49, 3\)"):
        fixed.coefficients(ys[:-1])
    bad = ys.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        fixed.coefficients(bad)
    with pytest.raises(ValueError, match=r"one set of inputs, xs of shape \(d, n\); got \(2, 50, 2\)"):
        FixedInputs(encoder, np.stack([xs, xs]))


def test_example_coefficients_depend_on_the_call_alone_and_follow_new_weights():
    encoder = make_encoder()
    xs, ys = data()
    xs2, ys2 = data(seed=1)
    assert ExampleCoefficients(encoder).coefficients(xs, ys).tobytes() == (
        encoder.compute_coefficients(xs, ys).tobytes()
    )
    fixed = ExampleCoefficients(encoder, fixed_inputs=True)
    first = fixed.coefficients(xs, ys)
    # The same call again, after calls at other inputs and in batches, gives the same bits.
    np.testing.assert_allclose(
        fixed.coefficients(xs2, ys2), encoder.compute_coefficients(xs2, ys2), atol=1e-5
    )
    batch = fixed.coefficients(np.stack([xs, xs2]), np.stack([ys, ys2]))  # functions at different inputs
    np.testing.assert_allclose(batch[0], first, atol=1e-6)
    np.testing.assert_allclose(
        fixed.coefficients(np.stack([xs, xs]), np.stack([ys, ys2]))[0], first, atol=1e-6
    )
    assert fixed.coefficients(xs.copy(), ys).tobytes() == first.tobytes()
    assert ExampleCoefficients(encoder, fixed_inputs=True).coefficients(xs, ys).tobytes() == first.tobytes()
    np.testing.assert_allclose(first, encoder.compute_coefficients(xs, ys), rtol=1e-4, atol=1e-5)
    # New weights: the old basis is not used again.
    with torch.no_grad():
        next(encoder.parameters()).mul_(2.0)
    np.testing.assert_allclose(
        fixed.coefficients(xs, ys), encoder.compute_coefficients(xs, ys), rtol=1e-4, atol=1e-5
    )


def test_only_envs_that_say_so_have_fixed_inputs():
    import gymnasium as gym

    import fe_envs  # noqa: F401  (registers the ids)

    assert declares_fixed_inputs(gym.make("fe/TagPO-v1", n_example_points=4, example_inputs="fixed"))
    assert not declares_fixed_inputs(gym.make("fe/TagPO-v1", n_example_points=4))
    assert not declares_fixed_inputs(gym.make("fe/PendulumHiP-v0"))
    fixed = gym.vector.SyncVectorEnv(
        [lambda: gym.make("fe/TagPO-v1", n_example_points=4, example_inputs="fixed")]
    )
    assert declares_fixed_inputs(fixed)
    assert not declares_fixed_inputs(gym.vector.SyncVectorEnv([lambda: gym.make("fe/PendulumHiP-v0")]))


def test_wrappers_of_one_encoder_share_one_basis_per_set_of_inputs():
    encoder = make_encoder()
    xs, ys = data()
    xs2, ys2 = data(seed=1)
    a, b = ExampleCoefficients(encoder, fixed_inputs=True), ExampleCoefficients(encoder, fixed_inputs=True)
    first = a.coefficients(xs, ys)
    assert b.coefficients(xs, ys).tobytes() == first.tobytes() and a.fixed is b.fixed
    b.coefficients(xs2, ys2)
    assert b.fixed is not a.fixed and a.coefficients(xs, ys).tobytes() == first.tobytes()
    # Another encoder never gets this one's basis.
    other = ExampleCoefficients(make_encoder(layout="per_output"), fixed_inputs=True)
    other.coefficients(xs, ys)
    assert other.fixed is not a.fixed
