"""FunctionEncoder.load validates a file before it allocates: tampered files fail with a ValueError naming
the field, the shipped encoders load, and saving is atomic."""

import glob
import math
import os

import numpy as np
import pytest
import torch

from fe_envs.encoder import FunctionEncoder
from fe_envs.wrappers.pretrained import ENCODER_DIR

SHIPPED = sorted(glob.glob(os.path.join(ENCODER_DIR, "*.pt")))


@pytest.fixture
def saved(tmp_path):
    torch.manual_seed(0)
    encoder = FunctionEncoder(2, 3, n_basis=5, hidden_size=16, n_layers=2, residual=True)
    path = tmp_path / "e.pt"
    encoder.save(path)
    return path, torch.load(path, weights_only=True)


def tamper(path, payload, edit):
    edit(payload)
    torch.save(payload, path)
    return path


def setitem(mapping, key, value):
    mapping[key] = value


@pytest.mark.parametrize("path", SHIPPED, ids=os.path.basename)
def test_shipped_encoders_load_and_predict(path):
    encoder = FunctionEncoder.load(path)
    xs = torch.zeros(10, encoder.input_dim)
    ys = torch.ones(10, encoder.output_dim)
    with torch.no_grad():
        assert torch.isfinite(encoder.predict_from_examples(xs, ys, xs)).all()


def test_the_shipped_encoders_are_there():
    assert {os.path.basename(p) for p in SHIPPED} >= {"half_cheetah_hip.pt", "tag_po.pt", "ms_pacman_goal.pt"}


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda p: setitem(p["state_dict"], "x_std", torch.zeros(2)),
            r"state_dict\['x_std'\] must be positive",
        ),
        (lambda p: setitem(p["state_dict"], "y_scale", -torch.ones(3)), r"'y_scale'\] must be positive"),
        (
            lambda p: setitem(p["state_dict"], "coefficient_std", torch.zeros(5)),
            r"'coefficient_std'\] must be positive",
        ),
        (
            lambda p: p["state_dict"]["basis_net.0.weight"].view(-1).__setitem__(3, math.nan),
            r"state_dict\['basis_net.0.weight'\] must be finite, but 1 of 32",
        ),
        (
            lambda p: setitem(p["config"], "hidden_size", 60_000),
            r"'basis_net.0.weight'\] has shape \(16, 2\), but the config .*hidden_size=60000.* "
            r"implies \(60000, 2\)",
        ),
        (
            lambda p: setitem(p["config"], "hidden_size", 10**9),
            r"config\['hidden_size'\] must be an integer in",
        ),
        (
            lambda p: setitem(p["config"], "n_layers", 10**6),
            r"config\['n_layers'\] must be an integer in \[0, 64\]",
        ),
        (lambda p: setitem(p["config"], "n_basis", 2.5), r"config\['n_basis'\] must be an integer"),
        (
            lambda p: setitem(p["config"], "regularization", math.nan),
            r"config\['regularization'\] must be a finite number >= 0, got nan",
        ),
        (lambda p: setitem(p["config"], "residual", "yes"), r"config\['residual'\] must be True or False"),
        (lambda p: setitem(p["config"], "method", "ridge"), r"config is invalid: method must be one of"),
        (lambda p: setitem(p["config"], "extra", 1), r"config has unknown field\(s\) \['extra'\]"),
        (lambda p: p["config"].pop("input_dim"), r"config lacks the field\(s\) \['input_dim'\]"),
        (lambda p: p.pop("state_dict"), r"lacks the field\(s\) \['state_dict'\]"),
        (lambda p: p.pop("config"), r"lacks the field\(s\) \['config'\]"),
        (lambda p: setitem(p, "config", [1, 2]), r"config must be a dict, got list"),
        (lambda p: setitem(p, "trained_method", "magic"), r"trained_method must be None or one of"),
        (lambda p: p["state_dict"].pop("x_mean"), r"missing \['x_mean'\], unexpected \[\]"),
        (
            lambda p: setitem(p["state_dict"], "x_mean", torch.zeros(2, dtype=torch.int64)),
            r"'x_mean'\] must be a floating-point tensor",
        ),
    ],
)
def test_tampered_files_fail_with_the_field_named(saved, edit, message):
    path, payload = saved
    with pytest.raises(ValueError, match=message):
        FunctionEncoder.load(tamper(path, payload, edit))


def test_saving_over_a_file_is_atomic_and_leaves_nothing_else(saved, monkeypatch):
    path, _ = saved
    before = path.read_bytes()
    encoder = FunctionEncoder.load(path)

    def fail(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", fail)
    with pytest.raises(OSError, match="disk full"):
        encoder.save(path)
    assert path.read_bytes() == before and os.listdir(path.parent) == ["e.pt"]
    monkeypatch.undo()
    encoder.save(path)
    np.testing.assert_array_equal(FunctionEncoder.load(path).x_std.numpy(), encoder.x_std.numpy())
