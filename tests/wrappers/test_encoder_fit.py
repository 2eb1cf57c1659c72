"""The wrappers refuse, at construction, an encoder that encodes another function than the env's, and at
reset and step, function data that is complex, not finite or absurdly large (issue 30)."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch

import fe_envs  # noqa: F401  (registers the ids)
from fe_envs.catalog import FAMILIES
from fe_envs.encoder import FunctionEncoder, persistence
from fe_envs.wrappers import FunctionEncodingWrapper, FunctionSpec
from fe_envs.wrappers.pretrained import load_pretrained, pretrained_path
from fe_envs.wrappers.spec import MAX_NORMALIZED
from fe_envs.wrappers.vector import FunctionEncodingVectorWrapper

from .stub import LinearTaskEnv


def fresh(n, m):
    torch.manual_seed(0)
    return FunctionEncoder(n, m, n_basis=4, hidden_size=8, n_layers=1)


class EditExamples(gym.Wrapper):
    """Replaces the reset's function_data y by edit(y)."""

    def __init__(self, env, edit):
        super().__init__(env)
        self.edit = edit

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        data = info["function_data"]
        info["function_data"] = {"x": data["x"], "y": self.edit(data["y"])}
        return obs, info


def test_the_tag_v0_encoder_on_tag_v1_is_refused_naming_both_families():
    with pytest.raises(ValueError) as raised:
        FunctionEncodingWrapper(gym.make("fe/TagPO-v1", n_example_points=20), pretrained_path("fe/TagPO-v0"))
    message = str(raised.value)
    assert "family 'tag_po' for fe/TagPO-v0" in message and "fe/TagPO-v1 (family 'tag_po_v1')" in message
    # Its own family's encoder, and v0's on v0, are taken.
    FunctionEncodingWrapper(gym.make("fe/TagPO-v1", n_example_points=20)).reset(seed=0)
    FunctionEncodingWrapper(gym.make("fe/TagPO-v0", n_example_points=20), pretrained_path("fe/TagPO-v0"))


def test_the_cheetah_encoder_on_walker2d_through_a_transition_spec_is_refused():
    encoder = load_pretrained("fe/HalfCheetahHiP-v0")
    spec = FunctionSpec.transition(17, 6)  # Walker2d's dims are the cheetah's: only the family tells
    with pytest.raises(ValueError, match=r"family 'half_cheetah_hip' for fe/HalfCheetahHiP-v0.*Walker2d-v5"):
        FunctionEncodingWrapper(gym.make("Walker2d-v5"), encoder, source="online", function_spec=spec)
    # Said to be the same function, only the dims are checked.
    env = FunctionEncodingWrapper(
        gym.make("Walker2d-v5"), encoder, source="online", function_spec=spec, allow_other_env=True
    )
    env.reset(seed=0)
    assert env.step(env.action_space.sample())[0].shape == (17 + 64,)
    # The stock cheetah the family perturbs is named by the shipped encoder (the README's example).
    FunctionEncodingWrapper(gym.make("HalfCheetah-v5"), encoder, source="online", function_spec=spec)


def test_the_cheetah_encoder_on_tag_online_is_refused_at_construction_not_in_a_reshape():
    env = gym.make("fe/TagPO-v1", n_example_points=0)
    with pytest.raises(ValueError, match=r"'half_cheetah_hip'.*fe/TagPO-v1 \(family 'tag_po_v1'\)"):
        FunctionEncodingWrapper(env, load_pretrained("fe/HalfCheetahHiP-v0"), source="online")
    # An encoder that records nothing is checked by the id's function dims.
    with pytest.raises(
        ValueError,
        match=r"fe/TagPO-v1 \(family 'tag_po_v1'\) gives function data 2 -> 5, but the encoder "
        r"\(family unknown\) maps 23 -> 17",
    ):
        FunctionEncodingWrapper(env, fresh(23, 17), source="online")


def test_an_old_encoder_file_still_works_with_a_warning_and_its_dims_checked(tmp_path):
    encoder = load_pretrained("fe/TagPO-v0")
    persistence.serialize(encoder, tmp_path / "old.pt")
    payload = torch.load(tmp_path / "old.pt", weights_only=True)
    del payload["encodes"]
    torch.save(payload, tmp_path / "old.pt")
    with pytest.warns(UserWarning, match="family, its ids and the function are unknown"):
        env = FunctionEncodingWrapper(gym.make("fe/TagPO-v1", n_example_points=20), str(tmp_path / "old.pt"))
    assert env.reset(seed=0)[0].shape == env.observation_space.shape
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        with pytest.raises(
            ValueError, match=r"gives function data 23 -> 17, but the encoder \(family unknown\)"
        ):
            FunctionEncodingWrapper(gym.make("fe/HalfCheetahHiP-v0"), str(tmp_path / "old.pt"))


def test_a_foreign_env_is_checked_against_the_dims_its_spec_declares():
    # The stub has 3 observations and 1 action; the spec claims the cheetah's 17 and 6.
    with pytest.raises(
        ValueError, match=r"reads observations of 17 numbers, but the env's space Box.* holds 3"
    ):
        FunctionEncodingWrapper(
            LinearTaskEnv(0), fresh(23, 17), source="online", function_spec=FunctionSpec.transition(17, 6)
        )
    with pytest.raises(ValueError, match=r"reads actions of 2 numbers, but the env's space Box.* holds 1"):
        FunctionEncodingWrapper(
            LinearTaskEnv(0), fresh(5, 3), source="online", function_spec=FunctionSpec.transition(3, 2)
        )
    FunctionEncodingWrapper(
        LinearTaskEnv(0), fresh(4, 3), source="online", function_spec=FunctionSpec.transition(3, 1)
    )


def test_a_reader_of_the_wrong_size_or_of_complex_numbers_is_named():
    spec = FunctionSpec(
        x=lambda o, a, n, r, info: info["function_sample"]["x"] * (1 + 1j),
        y=lambda o, a, n, r, info: np.array([r]),
        input_dim=2,
        output_dim=1,
        name="complex reader",
    )
    env = FunctionEncodingWrapper(LinearTaskEnv(0), fresh(2, 1), source="online", function_spec=spec)
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's ComplexWarning used to be all there was
        with pytest.raises(ValueError, match=r"complex reader read x of dtype complex64; expected real"):
            env.step(np.zeros(1, np.float32))
    short = FunctionSpec(spec.y, spec.y, 2, 1, name="short reader")
    env = FunctionEncodingWrapper(LinearTaskEnv(0), fresh(2, 1), source="online", function_spec=short)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"short reader read x of shape \(1,\); expected 2 numbers"):
        env.step(np.zeros(1, np.float32))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda y: y * (1 + 1j), r"info\['function_data'\]\['y'\] must hold real numbers, got dtype complex"),
        (lambda y: np.where(np.arange(len(y))[:, None] == 2, np.inf, y), r"\['y'\] must be finite, but 1 of"),
        (
            lambda y: y * 1e30,
            r"\['y'\] reaches 1.\d+e\+30 in the encoder's normalised units .* at most 10000",
        ),
    ],
)
def test_absurd_example_data_is_refused_with_its_name(edit, message):
    env = FunctionEncodingWrapper(EditExamples(LinearTaskEnv(), edit), fresh(2, 1))
    with pytest.raises(ValueError, match=message):
        env.reset(seed=0)


def test_the_bound_is_on_normalised_values_and_data_below_it_is_encoded():
    encoder = fresh(2, 1)  # unit statistics: normalised y is y
    encoder.set_normalization(y_scale=np.full(1, 2.0, np.float32))

    def to(largest):
        return lambda y: y / np.abs(y).max() * largest

    env = FunctionEncodingWrapper(EditExamples(LinearTaskEnv(), to(1.9 * MAX_NORMALIZED)), encoder)
    obs, info = env.reset(seed=0)
    assert np.isfinite(obs).all()
    with pytest.raises(ValueError, match=r"reaches 1.05e\+04"):
        FunctionEncodingWrapper(EditExamples(LinearTaskEnv(), to(2.1 * MAX_NORMALIZED)), encoder).reset(
            seed=0
        )


def test_an_online_sample_beyond_the_bound_is_refused():
    spec = FunctionSpec(
        x=lambda o, a, n, r, info: info["function_sample"]["x"],
        y=lambda o, a, n, r, info: np.array([r * 1e30]),
        input_dim=2,
        output_dim=1,
        name="scaled reward",
    )
    env = FunctionEncodingWrapper(LinearTaskEnv(0), fresh(2, 1), source="online", function_spec=spec)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"the sample read by scaled reward\['y'\] reaches"):
        env.step(np.zeros(1, np.float32))


def test_the_vector_wrapper_makes_the_same_checks():
    with pytest.raises(ValueError, match=r"family 'tag_po' for fe/TagPO-v0.*fe/TagPO-v1"):
        FunctionEncodingVectorWrapper(
            gym.make_vec("fe/TagPO-v1", num_envs=2, n_example_points=20), pretrained_path("fe/TagPO-v0")
        )
    envs = FunctionEncodingVectorWrapper(
        gym.make_vec(
            "fe/TagPO-v1",
            num_envs=2,
            n_example_points=20,
            wrappers=[lambda e: EditExamples(e, lambda y: y * 1e30)],
        )
    )
    with pytest.raises(ValueError, match=r"info\['function_data'\]\['y'\] reaches"):
        envs.reset(seed=0)


SPLITS = [
    (family, env_id, kwargs)
    for family in FAMILIES
    for env_id in family.ids
    if "Warp" not in env_id  # the batched MuJoCo Warp id: gym.make gives the same CPU env as v0
    for kwargs in ({}, *(kw for split_id, kw in family.eval_splits.values() if split_id is None and kw))
]


@pytest.mark.parametrize(("family", "env_id", "kwargs"), SPLITS, ids=lambda v: getattr(v, "name", str(v)))
def test_every_shipped_familys_data_lies_far_inside_the_bound(family, env_id, kwargs):
    # The comment on MAX_NORMALIZED says the shipped families' data stays within 14 normalised units.
    encoder = load_pretrained(env_id)
    env = gym.make(env_id, **{**family.fast_kwargs, **kwargs, "n_example_points": 400})
    largest = 0.0
    for seed in range(5):
        data = env.reset(seed=seed)[1]["function_data"]
        x = (data["x"] - encoder.x_mean.numpy()) / encoder.x_std.numpy()
        largest = max(largest, np.abs(x).max(), np.abs(data["y"] / encoder.y_scale.numpy()).max())
    assert 0.5 < largest <= 14 < MAX_NORMALIZED / 100
