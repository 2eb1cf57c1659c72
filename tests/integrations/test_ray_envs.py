"""The RLlib env creators of fe_envs.integrations.ray: contexts, splits, the encoder path, the checks.

The creators are plain functions (RLlib calls them on its runners), so these tests need no Ray.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch

import fe_envs  # noqa: F401  (registers the ids)
from fe_envs.encoder import FunctionEncoder
from fe_envs.integrations.ray import CREATORS, SPLITS, make_env, tag_po_env
from fe_envs.wrappers.pretrained import load_pretrained

NO_THREADS = {"torch_threads": None}  # leave the test process's torch alone


@pytest.mark.parametrize("context", ["none", "fe", "oracle"])
def test_each_context_gives_its_observation(context):
    env = tag_po_env({"context": context, **NO_THREADS})
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert "function_data" not in info  # consumed by the wrapper, not carried into RLlib's episodes
    if context == "none":
        assert obs.shape == (2,)
    elif context == "oracle":
        assert obs.shape == (18,) and np.array_equal(obs[2:], info["task"])
    else:
        n_coefficients = int(np.prod(load_pretrained("fe/TagPO-v0").coefficient_shape))
        assert obs.shape == (2 + n_coefficients,) and info["coefficients"].size == n_coefficients
    obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and isinstance(reward, float)


@pytest.mark.parametrize(("env_id", "split"), [(i, s) for i, (_, splits) in SPLITS.items() for s in splits])
def test_split_draws_the_tasks_of_the_matching_constructor_argument(env_id, split):
    argument, values = SPLITS[env_id]
    env = CREATORS[env_id]({"context": "oracle", "split": split, **NO_THREADS})
    reference = gym.make(env_id, n_example_points=0, **{argument: values[split]})
    for seed in range(3):
        _, info = env.reset(seed=seed)
        _, expected = reference.reset(seed=seed)
        np.testing.assert_array_equal(info["task"], expected["task"])


def test_held_out_split_plays_only_held_out_runners():
    env = tag_po_env({"context": "none", "split": "test", **NO_THREADS})
    env.reset(seed=0)
    seen = {env.reset()[1]["adversary_id"] for _ in range(30)}
    assert seen <= set(env.unwrapped.league.test_ids) and len(seen) > 1


def test_encoder_is_loaded_from_its_path(tmp_path):
    torch.manual_seed(0)
    encoder = FunctionEncoder(2, 5, n_basis=3, hidden_size=8, n_layers=1)
    encoder.save(tmp_path / "tiny.pt")
    env = tag_po_env({"context": "fe", "encoder": str(tmp_path / "tiny.pt"), **NO_THREADS})
    obs, info = env.reset(seed=0)
    assert obs.shape == (5,) and info["coefficients"].shape == (3,)
    with pytest.raises(TypeError, match="path to a saved FunctionEncoder"):
        tag_po_env({"context": "fe", "encoder": encoder, **NO_THREADS})


def test_function_data_is_kept_when_asked():
    env = tag_po_env({"context": "fe", "keep_function_data": True, **NO_THREADS})
    assert env.reset(seed=0)[1]["function_data"]["x"].shape == (10_000, 2)


def test_one_torch_thread_by_default():
    before = torch.get_num_threads()
    try:
        tag_po_env({"context": "none"})
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)


@pytest.mark.parametrize(
    ("env_config", "message"),
    [
        ({"contex": "fe"}, r"unknown env_config key\(s\) \['contex'\]"),
        ({"context": "ohe"}, "expected env_config\\['context'\\] in"),
        ({"split": "ood"}, "expected env_config\\['split'\\] in \\['train', 'test', 'all'\\]"),
        ({"context": "none", "encoder": "x.pt"}, "need context 'fe'"),
        ({"split": "test", "env_kwargs": {"adversary_set": "all"}}, "both 'split' and"),
    ],
)
def test_bad_env_config_is_refused_by_name(env_config, message):
    with pytest.raises(ValueError, match=message):
        tag_po_env({**env_config, **NO_THREADS})
    with pytest.raises(ValueError, match="expected env_id in"):
        make_env("fe/Tag-v0", NO_THREADS)
