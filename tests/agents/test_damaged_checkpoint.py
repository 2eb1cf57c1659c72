"""A damaged checkpoint is refused with an error naming the file and what is wrong, not torch's own."""

import numpy as np
import pytest
import torch

from fe_envs import rl

ARGS = {"seed": 1, "total_timesteps": 40, "resume": None}


@pytest.fixture
def whole(tmp_path):
    """A valid checkpoint's path and its bytes."""
    path = tmp_path / "whole.pt"
    model = torch.nn.Linear(2, 1)
    rl.save_checkpoint(
        path, args=ARGS, run_name="run", global_step=40, iteration=2, objects={"model": model},
        rng=np.random.default_rng(0), log=rl.RunLog(),
    )  # fmt: skip
    return path, path.read_bytes()


@pytest.mark.parametrize(
    ("damage", "problem"),
    [
        (lambda data: b"", "the file is empty"),
        (lambda data: data[: len(data) // 2], "not a readable checkpoint"),
        (lambda data: data[:-30], "not a readable checkpoint"),
        (lambda data: b"step,return\n20,-1.5\n", "not a readable checkpoint"),
    ],
    ids=["empty", "half", "tail-cut", "text"],
)
def test_a_damaged_file_names_itself_and_the_problem(tmp_path, whole, damage, problem):
    path = tmp_path / "checkpoint.pt"
    path.write_bytes(damage(whole[1]))
    with pytest.raises(ValueError, match=rf"^--resume {path}: {problem}"):
        rl.load_checkpoint(path, ARGS)


@pytest.mark.parametrize(
    ("change", "problem"),
    [
        (lambda s: s.pop("state_dicts"), r"it lacks the field\(s\) \['state_dicts'\]"),
        (lambda s: s.update(global_step="40"), "'global_step' must be of type int, got str"),
        (lambda s: s.update(iteration=-1), "'iteration' must be >= 0, got -1"),
        (lambda s: s["rng"].pop("numpy"), r"'rng' lacks \['numpy'\]"),
        (lambda s: s["episodes"].pop("return"), r"'episodes' lacks \['return'\]"),
        (lambda s: s.update(args=["--seed", "1"]), "'args' must be of type dict, got list"),
    ],
    ids=["no-state-dicts", "str-step", "negative-iteration", "no-numpy-rng", "no-returns", "list-args"],
)
def test_a_checkpoint_missing_a_field_names_the_field(tmp_path, whole, change, problem):
    state = torch.load(whole[0], weights_only=True)
    change(state)
    path = tmp_path / "checkpoint.pt"
    torch.save(state, path)
    with pytest.raises(ValueError, match=rf"^--resume {path}: a damaged checkpoint: {problem}"):
        rl.load_checkpoint(path, ARGS)


def test_the_whole_checkpoint_still_loads(whole):
    assert rl.load_checkpoint(whole[0], ARGS)["global_step"] == 40
