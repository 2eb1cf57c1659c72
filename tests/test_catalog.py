"""The catalog is the one description of each family: its recipe, shipped encoder and agent plumbing agree
with it."""

import hashlib
import json
from types import SimpleNamespace

import pytest

from fe_envs import rl
from fe_envs.catalog import FAMILIES, all_ids, family_of
from fe_envs.encoder import FunctionEncoder
from fe_envs.train_encoder import RECIPES
from fe_envs.wrappers.pretrained import PRETRAINED, pretrained_path


@pytest.mark.parametrize("family", FAMILIES, ids=lambda f: f.name)
def test_recipe_and_shipped_encoder_fit_the_info_contract(family):
    assert RECIPES[family.ids[0]] is family.recipe
    assert (family.recipe.encoder["input_dim"], family.recipe.encoder["output_dim"]) == (family.n, family.m)
    path = pretrained_path(family.ids[0])
    encoder = FunctionEncoder.load(path)
    assert (encoder.input_dim, encoder.output_dim) == (family.n, family.m)
    with open(path[: -len(".pt")] + ".json") as f:
        card = json.load(f)
    assert card["env_id"] in family.ids
    if "encoder_sha256" in card:
        with open(path, "rb") as f:
            assert hashlib.sha256(f.read()).hexdigest() == card["encoder_sha256"]


def test_every_id_has_one_family_and_its_encoder():
    assert len(set(all_ids())) == len(all_ids())
    assert set(PRETRAINED) == set(all_ids())
    assert family_of("fe/HalfCheetahHiP-OOD-v0").name == "half_cheetah_hip"
    with pytest.raises(ValueError, match="expected an fe_envs id.*'fe/Nope-v0'"):
        family_of("fe/Nope-v0")


def args(**overrides):
    base = {"context": "fe", "context_source": "examples", "n_example_points": None}
    base["max_episode_steps"] = None
    return SimpleNamespace(**{**base, **overrides})


def test_env_kwargs_turn_off_unread_examples_and_forward_the_familys_options():
    kwargs = rl.env_kwargs(args(obs_type="pixels"), "fe/MsPacmanGoal-v0", {"goal_set": "test"})
    assert kwargs == {"goal_set": "test", "obs_type": "pixels"}
    # obs_type is not an argument of the pendulum family: it is not forwarded there.
    assert rl.env_kwargs(args(obs_type="ram"), "fe/PendulumHiP-v0", {}) == {}
    for context, source in (("none", "examples"), ("oracle", "examples"), ("fe", "online")):
        kwargs = rl.env_kwargs(args(context=context, context_source=source), "fe/TagPO-v0", {})
        assert kwargs == {"n_example_points": 0}
    kwargs = rl.env_kwargs(args(n_example_points=7, max_episode_steps=9), "fe/TagPO-v0", {})
    assert kwargs == {"n_example_points": 7, "max_episode_steps": 9}
    # Tag's env holds 10,000 runner actions, slow to encode every reset: the agents default to 200.
    for env_id in ("fe/TagPO-v0", "fe/TagPO-v1"):
        assert rl.env_kwargs(args(), env_id, {}) == {"n_example_points": 200}
    assert rl.env_kwargs(args(), "fe/HalfCheetahHiP-v0", {}) == {}


def test_a_new_family_trains_its_encoder_through_the_catalog_alone(tmp_path):
    from fe_envs.train_encoder import train

    card = train("fe/PendulumHiP-v0", tmp_path, scale=0.01, progress=False)
    encoder = FunctionEncoder.load(tmp_path / "pendulum_hip.pt")
    assert (encoder.input_dim, encoder.output_dim) == (4, 3)
    assert card["data"]["train_functions"] == 4 and card["n_steps"] == 20
    assert 0.0 < card["held_out_mse"] < float("inf")
