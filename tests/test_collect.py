"""The dataset tool: schema, shared inputs, split, determinism, and no half-written files."""

import errno
import os
import subprocess
import sys

import numpy as np
import pytest

from fe_envs import cli
from fe_envs.collect import CollectWriteError, collect, load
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


def test_a_full_disk_ends_in_the_clis_error_line_and_leaves_the_target(tmp_path, monkeypatch, capsys):
    out = tmp_path / "data.npz"
    out.write_bytes(b"the previous dataset")

    def full_disk(file, **arrays):
        file.write(b"PK half an archive")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(np, "savez", full_disk)
    status = cli.main(
        ["collect", "fe/PendulumHiP-v0", "--out", str(out), "--functions", "2", "--points", "5"]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 1 and err[-1].startswith(f"fe-envs collect: error: could not write {out}")
    assert "No space left on device" in err[-1] and "the file is as it was" in err[-1]
    assert out.read_bytes() == b"the previous dataset"
    assert [p.name for p in tmp_path.iterdir() if not p.name.endswith(".lock")] == ["data.npz"]
    with pytest.raises(CollectWriteError) as raised:  # to a library caller, an OSError with its errno
        collect("fe/PendulumHiP-v0", 2, 5, out, progress=False)
    assert isinstance(raised.value, OSError) and raised.value.errno == errno.ENOSPC


@pytest.mark.skipif(not hasattr(os, "fork"), reason="resource limits are POSIX")
def test_a_file_size_limit_ends_in_the_clis_error_line_and_leaves_the_target(tmp_path):
    import resource

    out = tmp_path / "data.npz"
    out.write_bytes(b"the previous dataset")
    limit = 32 * 1024  # the archive is about 0.2 MiB

    def limited():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    args = ["collect", "fe/PendulumHiP-v0", "--out", str(out), "--functions", "20", "--points", "1000"]
    done = subprocess.run(
        [sys.executable, "-m", "fe_envs.cli", *args], preexec_fn=limited, capture_output=True, text=True
    )
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith(f"fe-envs collect: error: could not write {out}")
    assert "File too large" in done.stderr
    assert out.read_bytes() == b"the previous dataset"
    assert [p.name for p in tmp_path.iterdir() if not p.name.endswith(".lock")] == ["data.npz"]
