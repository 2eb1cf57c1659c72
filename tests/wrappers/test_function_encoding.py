"""FunctionEncodingWrapper and the context wrappers, against a stub env with a known function."""

import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

from fe_envs.encoder import FunctionEncoder
from fe_envs.wrappers import (
    FunctionEncodingWrapper,
    FunctionSpec,
    NoContextWrapper,
    TaskContextWrapper,
    with_context,
)

from .stub import LinearTaskEnv


@pytest.fixture(scope="module")
def linear_encoder():
    """An encoder trained on the stub's family f(x) = w · x."""
    torch.manual_seed(0)
    encoder = FunctionEncoder(2, 1, n_basis=4, hidden_size=32, n_layers=2)
    rng = np.random.default_rng(0)
    w = rng.uniform(-2, 2, (200, 2))
    xs = rng.uniform(-1, 1, (200, 100, 2))
    encoder.fit(xs, (xs @ w[:, :, None]), n_steps=300, progress=False)
    return encoder


def test_appends_exactly_the_normalised_coefficients_of_the_example_data(linear_encoder):
    env = FunctionEncodingWrapper(LinearTaskEnv(), linear_encoder)
    obs, info = env.reset(seed=3)
    base_obs, base_info = LinearTaskEnv().reset(seed=3)
    data = base_info["function_data"]
    c = linear_encoder.compute_coefficients(data["x"], data["y"])
    mean, std = linear_encoder.coefficient_mean.numpy(), linear_encoder.coefficient_std.numpy()
    np.testing.assert_allclose(obs[:3], base_obs)
    np.testing.assert_allclose(obs[3:], (c - mean) / std, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(info["coefficients"], c, rtol=1e-6)
    assert env.observation_space.shape == (7,) and env.observation_space.contains(obs)
    # Coefficients are held for the episode, and they identify the function: predictions match w · x.
    step_obs, *_ = env.step(np.zeros(1, np.float32))
    np.testing.assert_array_equal(step_obs[3:], obs[3:])
    grid = np.random.default_rng(1).uniform(-1, 1, (50, 2)).astype(np.float32)
    np.testing.assert_allclose(linear_encoder.predict(grid, c), grid @ base_info["task"][:, None], atol=0.15)


def test_each_reset_encodes_its_own_example_data(linear_encoder):
    env = FunctionEncodingWrapper(LinearTaskEnv(), linear_encoder)
    mean, std = linear_encoder.coefficient_mean.numpy(), linear_encoder.coefficient_std.numpy()
    held = []
    for seed in (3, 4):
        obs, info = env.reset(seed=seed)
        data = LinearTaskEnv().reset(seed=seed)[1]["function_data"]
        c = linear_encoder.compute_coefficients(data["x"], data["y"])
        np.testing.assert_allclose(info["coefficients"], c, rtol=1e-6)
        np.testing.assert_allclose(obs[3:], (c - mean) / std, rtol=1e-5, atol=1e-6)
        held.append(c)
    assert not np.allclose(held[0], held[1], atol=1e-2)  # two tasks: a stale encoding would show


def test_unnormalised_and_dict_observations(linear_encoder):
    env = FunctionEncodingWrapper(LinearTaskEnv(), linear_encoder, normalize=False, observation="dict")
    obs, info = env.reset(seed=0)
    assert isinstance(env.observation_space, spaces.Dict) and env.observation_space.contains(obs)
    np.testing.assert_allclose(obs["context"], info["coefficients"])


def test_auto_observation_concatenates_flat_boxes_and_keys_everything_else(linear_encoder):
    assert FunctionEncodingWrapper(LinearTaskEnv(), linear_encoder).observation_mode == "concat"
    pixels = gym.wrappers.TransformObservation(
        LinearTaskEnv(),
        lambda obs: np.broadcast_to(obs, (2, 3)).copy(),
        spaces.Box(-np.inf, np.inf, (2, 3), np.float32),
    )
    env = FunctionEncodingWrapper(pixels, linear_encoder)
    obs, info = env.reset(seed=0)
    assert env.observation_mode == "dict" and set(obs) == {"observation", "context"}
    assert obs["observation"].shape == (2, 3) and env.observation_space.contains(obs)


def test_a_dict_observation_gets_a_context_key_beside_its_own(linear_encoder):
    keyed = gym.wrappers.TransformObservation(
        LinearTaskEnv(), lambda obs: {"state": obs}, spaces.Dict({"state": LinearTaskEnv().observation_space})
    )
    for wrapper in (FunctionEncodingWrapper(keyed, linear_encoder), TaskContextWrapper(keyed)):
        obs, info = wrapper.reset(seed=0)
        assert set(obs) == {"state", "context"} and wrapper.observation_space.contains(obs)
    taken = gym.wrappers.TransformObservation(
        LinearTaskEnv(),
        lambda obs: {"context": obs},
        spaces.Dict({"context": LinearTaskEnv().observation_space}),
    )
    with pytest.raises(ValueError, match="already has a 'context' key"):
        FunctionEncodingWrapper(taken, linear_encoder)


def test_online_coefficients_converge_to_the_example_coefficients(linear_encoder):
    env = FunctionEncodingWrapper(
        LinearTaskEnv(n_example_points=2000),
        linear_encoder,
        source="online",
        update_every=10,
        sample_every=1,
        normalize=False,
    )
    _, info = env.reset(seed=5)
    prior = info["coefficients"]
    np.testing.assert_allclose(prior, linear_encoder.coefficient_mean.numpy())
    target = FunctionEncodingWrapper(LinearTaskEnv(n_example_points=2000), linear_encoder).reset(seed=5)[1]
    distances = []
    for t in range(1, 501):
        _, _, _, _, info = env.step(np.zeros(1, np.float32))
        if t in (9, 10, 50, 500):
            distances.append(np.linalg.norm(info["coefficients"] - target["coefficients"]))
    assert distances[0] == pytest.approx(np.linalg.norm(prior - target["coefficients"]))  # not yet refreshed
    assert distances[1] < distances[0] and distances[3] < distances[2] < distances[0]
    assert distances[3] < 0.05 * distances[0]


def test_online_with_a_stride_solves_exactly_the_dense_then_strided_samples(linear_encoder):
    # Samples: steps 1-4, then every 3rd (7, 10, ..., 19); a solve after every 3 new samples.
    env = FunctionEncodingWrapper(
        LinearTaskEnv(),
        linear_encoder,
        source="online",
        update_every=3,  # samples between solves: after steps 3, 10 and 19
        sample_every=3,
        dense_steps=4,
        normalize=False,
    )
    env.reset(seed=2)
    xs, ys = [], []
    for t in range(1, 21):
        _, _, _, _, info = env.step(np.full(1, 0.1 * t, np.float32))
        if t <= 4 or t % 3 == 1:  # steps 1, 2, 3, 4, then 7, 10, ...
            xs.append(info["function_sample"]["x"])
            ys.append(info["function_sample"]["y"])
        if t == 9:
            held = info["coefficients"]
    assert len(xs) == 9
    first_three = linear_encoder.compute_coefficients(np.array(xs[:3]), np.array(ys[:3]))
    np.testing.assert_allclose(held, first_three, rtol=1e-4, atol=1e-5)
    expected = linear_encoder.compute_coefficients(np.array(xs), np.array(ys))
    np.testing.assert_allclose(info["coefficients"], expected, rtol=1e-4, atol=1e-5)


def test_online_episodes_start_afresh_at_every_reset(linear_encoder):
    # The second episode's coefficients are those of a wrapper that never saw the first: the stream and
    # its dense-then-strided schedule start again at reset.
    def online():
        kwargs = {"update_every": 3, "sample_every": 2, "dense_steps": 4, "normalize": False}
        return FunctionEncodingWrapper(LinearTaskEnv(), linear_encoder, source="online", **kwargs)

    def episode(env, seed):
        coefficients = [env.reset(seed=seed)[1]["coefficients"]]
        for _ in range(15):
            coefficients.append(env.step(np.zeros(1, np.float32))[-1]["coefficients"])
        return np.array(coefficients)

    env = online()
    first, second = episode(env, 1), episode(env, 2)
    np.testing.assert_allclose(second, episode(online(), 2), rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(second[0], linear_encoder.coefficient_mean.numpy())  # the prior again
    assert not np.allclose(first[-1], second[-1], atol=1e-2)  # two tasks: mixing them would show


def test_online_with_a_function_spec_on_an_env_that_is_not_ours(linear_encoder):
    # The reward of this stub is x·1 for a fresh x in info; read it through a spec instead of info.
    spec = FunctionSpec(
        x=lambda o, a, n, r, info: info["function_sample"]["x"],
        y=lambda o, a, n, r, info: np.array([r]),
        input_dim=2,
        output_dim=1,
        name="reward of the sample",
    )
    env = FunctionEncodingWrapper(
        LinearTaskEnv(0), linear_encoder, source="online", function_spec=spec, update_every=1
    )
    env.reset(seed=0)
    for _ in range(300):
        *_, info = env.step(np.zeros(1, np.float32))
    grid = np.random.default_rng(2).uniform(-1, 1, (50, 2)).astype(np.float32)
    np.testing.assert_allclose(
        linear_encoder.predict(grid, info["coefficients"]), grid.sum(1, keepdims=True), atol=0.1
    )


def test_bad_input_gives_clear_errors(linear_encoder):
    with pytest.raises(ValueError, match=r"x of shape \(N, 2\) and y of shape \(N, 1\).*got x \(64, 4\)"):
        FunctionEncodingWrapper(LinearTaskEnv(bad="dims"), linear_encoder).reset(seed=0)
    with pytest.raises(ValueError, match="needs info\\['function_data'\\]"):
        FunctionEncodingWrapper(LinearTaskEnv(n_example_points=0), linear_encoder).reset(seed=0)
    with pytest.raises(ValueError, match=r"info\['function_data'\]\['y'\] must be finite, but 1 of 64"):
        FunctionEncodingWrapper(LinearTaskEnv(bad="nan"), linear_encoder).reset(seed=0)
    with pytest.raises(ValueError, match=r"but the encoder \(family unknown\) maps 2 -> 1"):
        FunctionEncodingWrapper(LinearTaskEnv(), linear_encoder, function_spec=FunctionSpec.transition(3, 1))
    with pytest.raises(ValueError, match="source must be one of"):
        FunctionEncodingWrapper(LinearTaskEnv(), linear_encoder, source="oracle")
    with pytest.raises(ValueError, match="update_every must be an integer >= 1, got 0"):
        FunctionEncodingWrapper(LinearTaskEnv(), linear_encoder, update_every=0)
    for bad in (True, 2.0, -1):
        with pytest.raises(ValueError, match="dense_steps must be an integer >= 0"):
            FunctionEncodingWrapper(LinearTaskEnv(), linear_encoder, source="online", dense_steps=bad)
    with pytest.raises(TypeError, match="encoder must be a FunctionEncoder, a path or None"):
        FunctionEncodingWrapper(LinearTaskEnv(), 3)
    with pytest.raises(ValueError, match="no pretrained function encoder is shipped for 'CartPole-v1'"):
        FunctionEncodingWrapper(gym.make("CartPole-v1"))
    online = FunctionEncodingWrapper(gym.make("CartPole-v1"), linear_encoder, source="online")
    online.reset(seed=0)
    with pytest.raises(ValueError, match="pass function_spec="):
        online.step(0)


def test_a_saved_encoder_path_and_pickling(tmp_path, linear_encoder):
    linear_encoder.save(tmp_path / "enc.pt")
    env = FunctionEncodingWrapper(LinearTaskEnv(), str(tmp_path / "enc.pt"))
    obs_a, _ = env.reset(seed=1)
    clone = pickle.loads(pickle.dumps(env))
    obs_b, _ = clone.reset(seed=1)
    np.testing.assert_allclose(obs_a, obs_b, rtol=1e-6)


def test_oracle_and_none_wrappers():
    oracle = TaskContextWrapper(LinearTaskEnv())
    obs, info = oracle.reset(seed=0)
    np.testing.assert_array_equal(obs[3:], info["task"])
    assert oracle.observation_space.shape == (5,) and oracle.observation_space.contains(obs)
    step_obs, *_ = oracle.step(np.zeros(1, np.float32))
    np.testing.assert_array_equal(step_obs[3:], info["task"])
    plain = NoContextWrapper(LinearTaskEnv())
    obs, _ = plain.reset(seed=0)
    np.testing.assert_array_equal(obs, LinearTaskEnv().reset(seed=0)[0])
    assert isinstance(with_context(LinearTaskEnv(), "oracle"), TaskContextWrapper)
    with pytest.raises(ValueError, match="context must be one of"):
        with_context(LinearTaskEnv(), "transformer")
    with pytest.raises(ValueError, match="needs env.unwrapped.task_space"):
        TaskContextWrapper(gym.make("CartPole-v1"))


def test_both_context_wrappers_wrap_pixels_with_defaults_under_one_key():
    import fe_envs  # noqa: F401

    oracle = TaskContextWrapper(gym.make("fe/MsPacmanGoal-v0", n_example_points=0))
    obs, info = oracle.reset(seed=0)
    assert oracle.observation_space.contains(obs) and obs["observation"].shape == (4, 84, 84)
    np.testing.assert_array_equal(obs["context"], info["task"])
    encoded = FunctionEncodingWrapper(gym.make("fe/MsPacmanGoal-v0"))
    obs, info = encoded.reset(seed=0)
    assert encoded.observation_space.contains(obs) and set(obs) == {"observation", "context"}
    assert obs["context"].shape == (int(np.prod(info["coefficients"].shape)),)
    with pytest.raises(ValueError, match="use observation='dict'"):
        TaskContextWrapper(gym.make("fe/MsPacmanGoal-v0", n_example_points=0), observation="concat")


def test_online_forgetting_and_uncertainty_follow_the_stream_of_the_episode(linear_encoder):
    from fe_envs.encoder import StreamingCoefficients

    env = FunctionEncodingWrapper(
        LinearTaskEnv(),
        linear_encoder,
        source="online",
        update_every=1,
        dense_steps=30,
        normalize=False,
        forgetting=0.8,
        uncertainty=True,
    )
    _, info = env.reset(seed=3)
    assert "coefficient_standard_errors" not in info  # nothing solved yet
    stream = StreamingCoefficients(linear_encoder, forgetting=0.8)
    for t in range(30):
        _, _, _, _, info = env.step(np.full(1, 0.05 * t, np.float32))
        stream.update(info["function_sample"]["x"][None], info["function_sample"]["y"][None])
    # The wrapper pushes each sample alone, the stream all 30 at once: float32 sums in another order.
    np.testing.assert_allclose(info["coefficients"], stream.coefficients, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(info["coefficient_standard_errors"], stream.standard_errors, rtol=1e-3)
    assert info["fit_residual"] == pytest.approx(stream.residual, rel=1e-3, abs=1e-6)
    plain = FunctionEncodingWrapper(LinearTaskEnv(), linear_encoder, source="online", update_every=1)
    plain.reset(seed=3)
    assert "fit_residual" not in plain.step(np.zeros(1, np.float32))[-1]
    with pytest.raises(ValueError, match="source='online' only"):
        FunctionEncodingWrapper(LinearTaskEnv(), linear_encoder, forgetting=0.9)
    with pytest.raises(ValueError, match=r"forgetting must be a number in \(0, 1\]"):
        FunctionEncodingWrapper(LinearTaskEnv(), linear_encoder, source="online", forgetting=0.0)
