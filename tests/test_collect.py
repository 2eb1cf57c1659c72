"""The dataset tool: schema, shared inputs, split, determinism, and no half-written files."""

import numpy as np
import pytest

from fe_envs import cli
from fe_envs.collect import collect, load
from fe_envs.envs.half_cheetah_hip import HalfCheetahHiPEnv


def test_cheetah_dataset_has_the_documented_schema(tmp_path):
    path = tmp_path / "data.npz"
    cli.main(["collect", "fe/HalfCheetahHiP-v0", "--out", str(path), "--functions", "6", "--points", "40",
              "--ood-functions", "2", "--seed", "3"])  # fmt: skip
    data = load(path)
    assert data["x"].shape == (40, 23) and data["x"].dtype == np.float32
    assert data["y"].shape == (6, 40, 17) and data["task"].shape == (6, 14)
    assert data["y_ood"].shape == (2, 40, 17) and data["task_ood"].shape == (2, 14)
    assert data["is_test"].sum() == 3 and list(data["task_names"])[0] == "friction"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.npz"]  # no partial file left
    # y really is function f's dynamics at the shared inputs.
    env = HalfCheetahHiPEnv(n_example_points=0)
    env.reset(options={"hidden_params": data["task"][4]})
    np.testing.assert_allclose(env.simulate_transitions(data["x"]), data["y"][4], rtol=1e-4, atol=1e-4)
    # The functions differ, and the same seed gives the same dataset.
    assert not np.allclose(data["y"][0], data["y"][1])
    again = collect("fe/HalfCheetahHiP-v0", 6, 40, tmp_path / "again.npz", n_ood_functions=2, seed=3,
                    progress=False)  # fmt: skip
    np.testing.assert_array_equal(again["y"], data["y"])


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="must end in .npz"):
        collect("fe/HalfCheetahHiP-v0", 2, 2, tmp_path / "x.h5")
    with pytest.raises(ValueError, match="n_functions and n_points must be >= 1"):
        collect("fe/HalfCheetahHiP-v0", 0, 2, tmp_path / "x.npz")
    (tmp_path / "old.npz").write_bytes(b"")
    np.savez(tmp_path / "old.npz", format_version=np.array(0))
    with pytest.raises(ValueError, match="format version 0"):
        load(tmp_path / "old.npz")
