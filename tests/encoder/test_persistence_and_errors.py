"""Saving and loading, and every bad-input case: clear errors that say expected versus received."""

import numpy as np
import pytest
import torch

from fe_envs.encoder import FunctionEncoder
from fe_envs.encoder.families import quadratics


@pytest.fixture
def encoder():
    torch.manual_seed(0)
    return FunctionEncoder(2, 3, n_basis=5, hidden_size=16, n_layers=2, residual=True)


@pytest.mark.parametrize("layout", ["shared", "per_output"])
def test_save_load_round_trip_predicts_identically(tmp_path, layout):
    torch.manual_seed(0)
    model = FunctionEncoder(1, 1, n_basis=4, hidden_size=16, n_layers=2, layout=layout, residual=True)
    xs, ys, _ = quadratics(20, 40)
    model.fit(xs, ys, n_steps=5, progress=False)
    path = tmp_path / "encoder.pt"
    model.save(path)
    loaded = FunctionEncoder.load(path)
    assert loaded.config == model.config and loaded.trained_method == "least_squares"
    np.testing.assert_array_equal(loaded.x_mean.numpy(), model.x_mean.numpy())
    np.testing.assert_array_equal(
        loaded.predict_from_examples(xs[0], ys[0], xs[1]),
        model.predict_from_examples(xs[0], ys[0], xs[1]),
    )


def test_load_rejects_other_files_and_versions(tmp_path, encoder):
    path = tmp_path / "e.pt"
    encoder.save(path)
    payload = torch.load(path, weights_only=True)
    payload["version"] = 99
    torch.save(payload, tmp_path / "future.pt")
    with pytest.raises(ValueError, match="format version 99"):
        FunctionEncoder.load(tmp_path / "future.pt")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a saved FunctionEncoder"):
        FunctionEncoder.load(tmp_path / "other.pt")
    (tmp_path / "text.pt").write_text("hello")
    with pytest.raises(ValueError, match="not a saved FunctionEncoder"):
        FunctionEncoder.load(tmp_path / "text.pt")


class Exploit:
    def __reduce__(self):
        return (print, ("pickled code ran",))


def test_load_does_not_execute_pickled_code(tmp_path, capsys):
    torch.save({"format": "fe_envs.FunctionEncoder", "version": 1, "evil": Exploit()}, tmp_path / "x.pt")
    with pytest.raises(ValueError, match="not a saved FunctionEncoder"):
        FunctionEncoder.load(tmp_path / "x.pt")
    assert "pickled code ran" not in capsys.readouterr().out


@pytest.mark.parametrize(
    ("xs_shape", "ys_shape", "message"),
    [
        ((10, 3), (10, 3), r"xs must have shape \(d, 2\) or \(f, d, 2\), got \(10, 3\)"),
        ((10, 2), (10, 1), r"ys must have shape \(d, 3\) or \(f, d, 3\), got \(10, 1\)"),
        ((10,), (10, 3), r"xs must have shape .* got \(10,\)"),
        ((2, 3, 4, 2), (2, 3, 4, 3), r"xs must have shape"),
        ((10, 2), (9, 3), r"must agree in every dimension but the last"),
        ((4, 10, 2), (10, 3), r"must agree in every dimension but the last"),
        ((0, 2), (0, 3), r"zero data points"),
    ],
)
def test_bad_shapes_raise_clear_errors(encoder, xs_shape, ys_shape, message):
    with pytest.raises(ValueError, match=message):
        encoder.compute_coefficients(np.zeros(xs_shape), np.zeros(ys_shape))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_data_raises(encoder, bad):
    xs, ys = np.zeros((10, 2)), np.zeros((10, 3))
    ys[4, 1] = bad
    with pytest.raises(ValueError, match=r"ys must be finite, but 1 of 30 entries .* index \(4, 1\)"):
        encoder.compute_coefficients(xs, ys)
    xs[0, 0] = bad
    with pytest.raises(ValueError, match="xs must be finite"):
        encoder.predict(xs, np.zeros(5))


def test_predict_checks_coefficient_shape(encoder):
    with pytest.raises(ValueError, match=r"must have shape \(5,\), got \(3, 5\)"):
        encoder.predict(np.zeros((10, 2)), np.zeros((3, 5)))
    with pytest.raises(ValueError, match=r"must have shape \(4, 5\), got \(5,\)"):
        encoder.predict(np.zeros((4, 10, 2)), np.zeros(5))


def test_inner_product_of_a_least_squares_basis_is_refused(encoder):
    xs = np.random.default_rng(0).normal(size=(4, 20, 2)).astype(np.float32)
    ys = np.repeat(xs[..., :1], 3, axis=-1)
    encoder.compute_coefficients(xs[0], ys[0], method="inner_product")  # allowed before training
    encoder.fit(xs, ys, n_steps=1, progress=False)
    with pytest.raises(ValueError, match="basis trained with least_squares"):
        encoder.compute_coefficients(xs[0], ys[0], method="inner_product")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"method": "ridge"}, "method must be one of"),
        ({"layout": "stacked"}, "layout must be one of"),
        ({"activation": "swish"}, "activation must be one of"),
        ({"n_basis": 0}, "n_basis must be a positive integer"),
        ({"regularization": -1.0}, "regularization must be"),
    ],
)
def test_bad_constructor_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        FunctionEncoder(2, 3, **kwargs)


def test_fit_rejects_unbatched_data_and_bad_splits(encoder):
    with pytest.raises(ValueError, match=r"fit needs several functions"):
        encoder.fit(np.zeros((10, 2)), np.zeros((10, 3)), progress=False)
    with pytest.raises(ValueError, match="cannot be split into 10 examples"):
        encoder.fit(np.zeros((3, 10, 2)), np.zeros((3, 10, 3)), n_examples=10, progress=False)


def test_normalization_statistics_are_validated_and_travel(tmp_path, encoder):
    with pytest.raises(ValueError, match=r"x_std must have shape \(2,\)"):
        encoder.set_normalization(x_std=np.ones(3))
    with pytest.raises(ValueError, match="y_scale must be positive"):
        encoder.set_normalization(y_scale=np.array([1.0, 0.0, 1.0]))
    encoder.set_normalization(x_mean=[1.0, 2.0], x_std=[3.0, 4.0], y_scale=[5.0, 6.0, 7.0])
    encoder.save(tmp_path / "e.pt")
    loaded = FunctionEncoder.load(tmp_path / "e.pt")
    assert loaded.y_scale.tolist() == [5.0, 6.0, 7.0] and loaded.x_std.tolist() == [3.0, 4.0]
