"""--encoder-regularization: the agents' least-squares λ for the coefficients, in place of the encoder's."""

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch

import fe_envs  # noqa: F401  (registers the ids)
from fe_envs import rl
from fe_envs.encoder import FunctionEncoder


def saved_encoder(tmp_path, method="least_squares"):
    torch.manual_seed(0)
    path = tmp_path / f"{method}.pt"
    # The pendulum's dims: x (4,), y (3,).
    FunctionEncoder(4, 3, n_basis=6, hidden_size=8, n_layers=1, method=method).save(path)
    return str(path)


def args(path, regularization=None):
    return SimpleNamespace(
        context="fe", encoder_path=path, env_id="fe/PendulumHiP-v0", encoder_regularization=regularization
    )


def test_the_flag_sets_the_solve_and_the_record(tmp_path):
    path = saved_encoder(tmp_path)
    default, record = rl.load_run_encoder(args(path))
    damped, damped_record = rl.load_run_encoder(args(path, 10.0))
    assert damped.config["regularization"] == 10.0 and damped_record["regularization"] == 10.0
    assert "regularization" not in record and damped_record["sha256"] == record["sha256"]
    rng = np.random.default_rng(0)
    xs, ys = rng.uniform(-1, 1, (50, 4)).astype(np.float32), rng.normal(size=(50, 3)).astype(np.float32)
    a, b = default.compute_coefficients(xs, ys), damped.compute_coefficients(xs, ys)
    assert np.linalg.norm(b) < np.linalg.norm(a)  # a larger λ shrinks the solution


def test_the_coefficient_statistics_are_refit_at_the_new_lambda_on_training_tasks(tmp_path):
    path = saved_encoder(tmp_path)
    default, _ = rl.load_run_encoder(args(path))
    damped, record = rl.load_run_encoder(args(path, 10.0))
    assert "refit at this λ on 256 training tasks" in record["coefficient_statistics"]
    # The statistics are those of the damped coefficients of the training tasks, not the stored ones.
    env = gym.make("fe/PendulumHiP-v0", n_example_points=rl.environments.STATISTICS_POINTS)
    data = [env.reset(seed=rl.environments.STATISTICS_SEEDS + i)[1]["function_data"] for i in range(256)]
    coefficients = damped.compute_coefficients(
        np.stack([d["x"] for d in data]), np.stack([d["y"] for d in data])
    )
    np.testing.assert_allclose(damped.coefficient_std.numpy(), coefficients.std(0), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(damped.coefficient_mean.numpy(), coefficients.mean(0), rtol=1e-4, atol=1e-6)
    assert not torch.allclose(damped.coefficient_std, default.coefficient_std)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_values_are_refused(tmp_path, bad):
    with pytest.raises(ValueError, match="expected --encoder-regularization > 0"):
        rl.load_run_encoder(args(saved_encoder(tmp_path), bad))


def test_an_inner_product_encoder_is_refused(tmp_path):
    with pytest.raises(ValueError, match="sets a least-squares λ"):
        rl.load_run_encoder(args(saved_encoder(tmp_path, "inner_product"), 0.1))


def test_the_flag_without_an_encoder_is_refused(tmp_path):
    plain = args(saved_encoder(tmp_path), 0.1)
    plain.context = "oracle"
    with pytest.raises(ValueError, match="FE coefficients' λ; received --context oracle"):
        rl.load_run_encoder(plain)
