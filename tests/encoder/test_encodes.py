"""Encoder files record what they encode (issue 30): saved, validated on load, absent from old files with a
warning; the shipped encoders carry it, and re-recording it leaves their weights bit-identical."""

import glob
import hashlib
import json
import os
import shutil
import warnings

import pytest
import torch

from fe_envs import train_encoder
from fe_envs.catalog import FAMILIES
from fe_envs.encoder import FunctionEncoder, persistence
from fe_envs.encoder.persistence import EncodedFunction
from fe_envs.wrappers.pretrained import ENCODER_DIR

SHIPPED = sorted(glob.glob(os.path.join(ENCODER_DIR, "*.pt")))
FAMILY = {family.name: family for family in FAMILIES}


def small(n=2, m=3):
    torch.manual_seed(0)
    return FunctionEncoder(n, m, n_basis=4, hidden_size=8, n_layers=1)


def save_old_format(encoder, path):
    """A file as fe_envs wrote it before encoders recorded what they encode (no 'encodes' field)."""
    persistence.serialize(encoder, path)
    payload = torch.load(path, weights_only=True)
    del payload["encodes"]
    torch.save(payload, path)


def sha256(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def test_what_an_encoder_encodes_survives_save_and_load(tmp_path):
    encoder = small()
    encoder.encodes = EncodedFunction("mine", ("My-v0", "My-v1"), "reward", 2, 3)
    encoder.save(tmp_path / "e.pt")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loaded = FunctionEncoder.load(tmp_path / "e.pt")
    assert loaded.encodes == encoder.encodes
    assert "family 'mine' for My-v0, My-v1" == loaded.encodes.describe()


def test_an_encoder_that_records_nothing_loads_silently_as_unknown(tmp_path):
    small().save(tmp_path / "e.pt")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert FunctionEncoder.load(tmp_path / "e.pt").encodes is None


def test_an_old_file_loads_and_the_warning_says_what_is_unknown(tmp_path):
    encoder = small()
    save_old_format(encoder, tmp_path / "old.pt")
    with pytest.warns(UserWarning, match=r"old.pt was saved before .* family, its ids and the function are "
                      r"unknown, so a wrapper checks only its dims \(2 -> 3\)"):  # fmt: skip
        loaded = FunctionEncoder.load(tmp_path / "old.pt")
    assert loaded.encodes is None
    assert persistence.weights_sha256(loaded) == persistence.weights_sha256(encoder)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda e: e.__setitem__("output_dim", 4),
            r"encodes\['output_dim'\] is 4, but the config's output_dim is 3",
        ),
        (lambda e: e.__setitem__("family", 7), r"encodes\['family'\] must be None or a string"),
        (lambda e: e.__setitem__("env_ids", "fe/TagPO-v0"), r"encodes\['env_ids'\] must be a list"),
        (lambda e: e.__setitem__("extra", 1), r"encodes must be a dict with the fields"),
    ],
)
def test_a_tampered_record_fails_naming_the_file_and_the_field(tmp_path, edit, message):
    encoder = small()
    encoder.encodes = EncodedFunction("mine", ("My-v0",), "reward", 2, 3)
    encoder.save(tmp_path / "e.pt")
    payload = torch.load(tmp_path / "e.pt", weights_only=True)
    edit(payload["encodes"])
    torch.save(payload, tmp_path / "e.pt")
    with pytest.raises(ValueError, match=rf"e.pt: {message}"):
        FunctionEncoder.load(tmp_path / "e.pt")


def test_save_refuses_a_record_of_other_dims_before_writing(tmp_path):
    encoder = small()
    encoder.encodes = EncodedFunction(None, (), None, 23, 17)
    with pytest.raises(ValueError, match=r"describes a function 23 -> 17, but the encoder maps 2 -> 3"):
        encoder.save(tmp_path / "e.pt")
    assert os.listdir(tmp_path) == []


def test_a_wrong_shape_tensor_names_the_file_the_tensor_and_both_shapes(tmp_path):
    small().save(tmp_path / "e.pt")
    payload = torch.load(tmp_path / "e.pt", weights_only=True)
    payload["state_dict"]["y_scale"] = torch.ones(5)
    torch.save(payload, tmp_path / "e.pt")
    with pytest.raises(ValueError) as raised:
        FunctionEncoder.load(tmp_path / "e.pt")
    message = str(raised.value)
    assert message.startswith(str(tmp_path / "e.pt"))
    assert "state_dict['y_scale'] has shape (5,), but the config" in message and "implies (3,)" in message


def test_weights_sha256_sees_one_changed_bit_and_nothing_else():
    encoder = small()
    digest = persistence.weights_sha256(encoder)
    encoder.encodes = EncodedFunction("x", (), None, 2, 3)
    assert persistence.weights_sha256(encoder) == digest
    with torch.no_grad():
        weight = encoder.basis_net[0].weight
        weight.view(-1)[0] = torch.nextafter(weight.view(-1)[0], torch.tensor(1.0))
    assert persistence.weights_sha256(encoder) != digest


@pytest.mark.parametrize("path", SHIPPED, ids=os.path.basename)
def test_shipped_encoders_and_cards_record_what_they_encode(path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no shipped file is of the old format
        encoder = FunctionEncoder.load(path)
    name = os.path.basename(path)[: -len(".pt")]
    with open(path[: -len(".pt")] + ".json") as f:
        card = json.load(f)
    family, encodes = FAMILY[name], encoder.encodes
    assert (encodes.family, encodes.function) == (name, train_encoder.FUNCTION)
    assert (encodes.input_dim, encodes.output_dim) == (family.n, family.m)
    # A family may gain ids after its encoder was saved; the wrapper checks an fe_envs id by family.
    stock = train_encoder.STOCK_IDS.get(name, ())
    assert set(encodes.env_ids) <= {*family.ids, *stock} and card["env_id"] in encodes.env_ids
    assert set(stock) <= set(encodes.env_ids)
    assert card["encodes"] == encoder.encodes.to_dict()
    assert card["encoder_sha256"] == sha256(path)
    assert card["weights_sha256"] == persistence.weights_sha256(encoder)


def test_refreshing_cards_keeps_the_weights_bit_identical_and_is_idempotent(tmp_path):
    encoder = small(2, 5)
    encoder.trained_method = "least_squares"
    save_old_format(encoder, tmp_path / "tag_po.pt")
    (tmp_path / "tag_po.json").write_text(json.dumps({"env_id": "fe/TagPO-v0", "held_out_mse": 0.5}))
    old = torch.load(tmp_path / "tag_po.pt", weights_only=True)

    assert train_encoder.refresh_shipped(tmp_path) == [str(tmp_path / "tag_po.pt")]
    new = torch.load(tmp_path / "tag_po.pt", weights_only=True)
    assert new["state_dict"].keys() == old["state_dict"].keys()
    for key, tensor in old["state_dict"].items():
        assert new["state_dict"][key].dtype == tensor.dtype and torch.equal(new["state_dict"][key], tensor)
    assert new["config"] == old["config"] and new["trained_method"] == "least_squares"
    card = json.loads((tmp_path / "tag_po.json").read_text())
    assert card["held_out_mse"] == 0.5 and card["encodes"]["family"] == "tag_po"
    assert card["encoder_sha256"] == sha256(tmp_path / "tag_po.pt")
    assert card["weights_sha256"] == persistence.weights_sha256(encoder)

    before = {p: sha256(tmp_path / p) for p in ("tag_po.pt", "tag_po.json")}
    train_encoder.refresh_shipped(tmp_path)
    assert {p: sha256(tmp_path / p) for p in before} == before
    assert sorted(p for p in os.listdir(tmp_path) if not p.endswith(".lock")) == ["tag_po.json", "tag_po.pt"]


def test_a_refresh_that_would_change_the_weights_installs_nothing(tmp_path, monkeypatch):
    shutil.copy(os.path.join(ENCODER_DIR, "pendulum_hip.pt"), tmp_path)
    shutil.copy(os.path.join(ENCODER_DIR, "pendulum_hip.json"), tmp_path)
    before = {p: sha256(tmp_path / p) for p in ("pendulum_hip.pt", "pendulum_hip.json")}
    serialize = persistence.serialize

    def corrupting(model, file):
        with torch.no_grad():
            model.x_mean += 1e-3
        serialize(model, file)

    monkeypatch.setattr(persistence, "serialize", corrupting)
    with pytest.raises(RuntimeError, match="pendulum_hip.pt changed its weights"):
        train_encoder.refresh_shipped(tmp_path)
    assert {p: sha256(tmp_path / p) for p in before} == before


def test_the_same_model_saved_under_two_names_has_the_same_bytes(tmp_path):
    encoder = small()
    persistence.serialize(encoder, tmp_path / "a.pt")
    persistence.serialize(encoder, tmp_path / "a_much_longer_name.pt")
    assert sha256(tmp_path / "a.pt") == sha256(tmp_path / "a_much_longer_name.pt")


def test_train_encoder_records_what_the_encoder_encodes(tmp_path, monkeypatch):
    tiny = train_encoder.Recipe(
        encoder={"input_dim": 2, "output_dim": 5, "n_basis": 4, "hidden_size": 16, "n_layers": 1},
        n_functions=4,
        n_points=40,
        n_steps=2,
        n_examples=10,
        n_queries=20,
        test_env_kwargs={"adversary_set": "test"},
        n_test_functions=2,
    )
    monkeypatch.setitem(train_encoder.RECIPES, "fe/TagPO-v0", tiny)
    card = train_encoder.train("fe/TagPO-v0", tmp_path, progress=False)
    encoder = FunctionEncoder.load(tmp_path / "tag_po.pt")
    assert encoder.encodes == train_encoder.encoded_function(FAMILY["tag_po"])
    assert card["encodes"] == encoder.encodes.to_dict() and card["encodes"]["env_ids"] == ["fe/TagPO-v0"]
    assert card["weights_sha256"] == persistence.weights_sha256(encoder)
    assert card["encoder_sha256"] == sha256(tmp_path / "tag_po.pt")
