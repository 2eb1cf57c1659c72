"""fe_envs.rl.normalization: the running statistics equal the batch ones, and a replay leaves them alone."""

import numpy as np
import pytest
import torch

from fe_envs.rl import ReturnNormalizer, RunningMeanStd


def test_running_statistics_over_a_stream_equal_those_of_the_whole_data():
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, (n, 4)) for n in (1, 5, 2, 7)]
    rms = RunningMeanStd((4,))
    for batch in batches:
        rms.update(batch)
    data = np.concatenate(batches)
    # The prior count of 1e-4 (mean 0, var 1) shifts the result by about 1e-4 / 15.
    np.testing.assert_allclose(rms.mean.numpy(), data.mean(0), rtol=1e-4)
    np.testing.assert_allclose(rms.var.numpy(), data.var(0), rtol=1e-4)
    assert rms.count.item() == pytest.approx(len(data) + 1e-4)
    z = rms.normalize(data)
    assert z.dtype == np.float32
    np.testing.assert_allclose(z.mean(0), 0.0, atol=1e-3)


def test_normalize_clips_and_the_statistics_save_with_a_module():
    rms = RunningMeanStd((2,))
    rms.update(np.zeros((3, 2)))
    assert rms.normalize(np.array([[1e6, -1e6]])).tolist() == [[10.0, -10.0]]
    state = rms.state_dict()
    assert set(state) == {"mean", "var", "count"} and state["mean"].dtype == torch.float64


def test_a_batch_of_the_wrong_shape_is_refused_with_both_shapes():
    rms = RunningMeanStd((3,))
    with pytest.raises(ValueError, match=r"expected a batch of shape \(B, \*\(3,\)\), received \(2, 4\)"):
        rms.update(np.zeros((2, 4)))
    assert rms.count.item() == pytest.approx(1e-4)  # nothing taken in


def test_return_normalizer_scales_by_the_discounted_returns_std_and_restarts_it_at_episode_ends():
    norm = ReturnNormalizer(num_envs=2, gamma=0.5)
    no, yes = np.array([False, False]), np.array([True, False])
    first = norm.step(np.array([1.0, 2.0]), no, no)
    assert norm.discounted_return.tolist() == [1.0, 2.0]
    np.testing.assert_allclose(first, np.array([1.0, 2.0]) / np.sqrt(norm.rms.var.item() + 1e-8))
    norm.step(np.array([1.0, 1.0]), yes, no)  # env 0 terminates: its return starts again
    assert norm.discounted_return.tolist() == [0.0, 2.0]
    assert norm.episode_over.tolist() == [True, False]


def test_a_replayed_step_rebuilds_the_return_and_leaves_the_statistics():
    live, replay = ReturnNormalizer(1, 0.9), ReturnNormalizer(1, 0.9)
    steps = [(np.array([r]), np.array([r > 1.5]), np.array([False])) for r in (1.0, 2.0, 0.5)]
    for reward, term, trunc in steps:
        live.step(reward, term, trunc)
        replay.replayed(None, None, None, reward, term, trunc, {})
    assert replay.discounted_return.tolist() == live.discounted_return.tolist()
    assert replay.episode_over.tolist() == live.episode_over.tolist()
    assert replay.rms.count.item() == pytest.approx(1e-4)
    assert live.rms.count.item() == pytest.approx(3 + 1e-4)


def test_a_disabled_normalizer_passes_rewards_unchanged_and_keeps_the_done_flags():
    norm = ReturnNormalizer(2, 0.9, enabled=False)
    reward = np.array([3.0, -1.0])
    assert norm.step(reward, np.array([False, True]), np.array([False, False])) is reward
    assert norm.episode_over.tolist() == [False, True]
