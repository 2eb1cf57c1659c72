"""The fe-envs command: arguments checked up front, outputs checked before work, and every file written
whole by one run, under SIGKILL, SIGTERM and concurrent runs (tiny recipes, so each test takes seconds)."""

import ctypes
import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from fe_envs import cli, train_encoder
from fe_envs.collect import load
from fe_envs.encoder import FunctionEncoder
from fe_envs.wrappers.pretrained import ENCODER_DIR

TINY_TAG = train_encoder.Recipe(
    encoder={"input_dim": 2, "output_dim": 5, "n_basis": 4, "hidden_size": 16, "n_layers": 1},
    n_functions=4,
    n_points=40,
    n_steps=2,
    n_examples=10,
    n_queries=20,
    test_env_kwargs={"adversary_set": "test"},
    n_test_functions=2,
)

# Runs `fe-envs ARGS` with the tiny recipe; PAUSE makes it print "ready" and wait for the file GO either
# before its work ("work") or in the middle of writing its output ("write").
RUNNER = textwrap.dedent(
    """
    import pathlib, sys, time
    import numpy
    from fe_envs import cli, collect, train_encoder
    from fe_envs.encoder import persistence
    train_encoder.RECIPES["fe/TagPO-v0"] = train_encoder.Recipe(**{recipe})
    pause, go = sys.argv[1], pathlib.Path(sys.argv[2])

    def wait():
        print("ready", flush=True)
        while not go.exists():
            time.sleep(0.05)

    if pause == "work":
        real_collect = collect._collect
        collect._collect = lambda *args: (wait(), real_collect(*args))[1]
    elif pause == "write":
        real_serialize, real_savez = persistence.serialize, numpy.savez

        def half_encoder(model, file):
            real_serialize(model, file)
            data = pathlib.Path(file).read_bytes()
            pathlib.Path(file).write_bytes(data[: len(data) // 2])
            wait()

        def half_archive(file, **arrays):
            file.write(b"PK half an archive")
            file.flush()
            wait()

        persistence.serialize, numpy.savez = half_encoder, half_archive
    sys.exit(cli.main(sys.argv[3:]))
    """
).replace("{recipe}", repr(TINY_TAG.__dict__))


def start(tmp_path, pause, *args):
    process = subprocess.Popen(
        [sys.executable, "-c", RUNNER, pause, str(tmp_path / "go"), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    if pause != "none":
        assert process.stdout.readline().strip() == "ready", process.communicate()[1]
    return process


def finish(tmp_path, process, timeout=120):
    (tmp_path / "go").touch()
    out, err = process.communicate(timeout=timeout)
    return process.returncode, out, err


def sha256(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def shipped_hashes():
    return {name: sha256(Path(ENCODER_DIR, name)) for name in sorted(os.listdir(ENCODER_DIR))}


@pytest.fixture
def tiny(monkeypatch):
    monkeypatch.setitem(train_encoder.RECIPES, "fe/TagPO-v0", TINY_TAG)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["quickstart", "--steps", "-5"], "argument --steps: must be an integer >= 1, got '-5'"),
        (["quickstart", "--steps", "2.5"], "argument --steps: expected an integer, got '2.5'"),
        (["train-encoder", "fe/TagPO-v0", "--scale", "-1"], "argument --scale: must be a finite number > 0"),
        (["train-encoder", "fe/TagPO-v0", "--scale", "nan"], "argument --scale: must be a finite number > 0"),
        (["train-encoder", "fe/TagPO-v0", "--out", "x", "--replace-shipped"], "not allowed with argument"),
        (
            ["collect", "fe/TagPO-v0", "--out", "x.npz", "--ood-functions", "-1"],
            "--ood-functions: must be an",
        ),
        (["collect", "fe/TagPO-v0", "--out", "x.npz", "--test-fraction", "2"], "must be in [0, 1], got '2'"),
        (["collect", "fe/TagPO-v0", "--out", "x.npz", "--seed", "-3"], "--seed: must be an integer >= 0"),
    ],
)
def test_bad_arguments_are_refused_before_anything_runs(capsys, args, message):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(args)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert message in err, err


def test_library_calls_check_their_arguments_too(tmp_path):
    from fe_envs.collect import collect
    from fe_envs.quickstart import run

    with pytest.raises(ValueError, match="n_ood_functions and seed must be >= 0, got -1"):
        collect("fe/TagPO-v0", 2, 2, tmp_path / "x.npz", n_ood_functions=-1)
    with pytest.raises(ValueError, match="scale must be a finite number > 0, got nan"):
        train_encoder.train("fe/TagPO-v0", tmp_path, scale=float("nan"))
    with pytest.raises(ValueError, match="n_steps must be an integer >= 1, got -5"):
        run(n_steps=-5)
    assert os.listdir(tmp_path) == []


def test_train_encoder_writes_to_a_folder_outside_the_package_and_the_card_describes_the_file(
    tmp_path, monkeypatch, tiny
):
    before = shipped_hashes()
    monkeypatch.chdir(tmp_path)
    assert cli.main(["train-encoder", "fe/TagPO-v0", "--seed", "1"]) == 0
    folder = tmp_path / cli.DEFAULT_ENCODER_DIR
    assert sorted(os.listdir(folder)) == ["tag_po.json", "tag_po.pt"]
    card = json.loads((folder / "tag_po.json").read_text())
    assert card["encoder_sha256"] == sha256(folder / "tag_po.pt")
    assert FunctionEncoder.load(folder / "tag_po.pt").config == card["encoder"]
    assert shipped_hashes() == before  # the shipped encoders are untouched


def test_the_shipped_folder_is_written_only_when_asked(tmp_path, tiny):
    with pytest.raises(
        ValueError, match="holds the encoders shipped with fe_envs; pass replace_shipped=True"
    ):
        train_encoder.train("fe/TagPO-v0", ENCODER_DIR, progress=False)


def drop_root_overrides():
    # Root ignores permission bits (CAP_DAC_OVERRIDE); without these capabilities it honours them.
    libc = ctypes.CDLL(None, use_errno=True)
    for capability in (1, 2):  # CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH
        if libc.prctl(24, capability, 0, 0, 0) != 0:  # PR_CAPBSET_DROP
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


@pytest.mark.parametrize(
    "args",
    [
        # Each would run for many minutes if the work started before the output folder was checked.
        [
            "collect",
            "fe/HalfCheetahHiP-v0",
            "--functions",
            "100000",
            "--points",
            "20000",
            "--out",
            "{ro}/d.npz",
        ],
        ["train-encoder", "fe/HalfCheetahHiP-v0", "--out", "{ro}"],
        ["train-encoder", "fe/HalfCheetahHiP-v0", "--out", "{ro}/new"],
    ],
)
def test_a_read_only_output_folder_fails_before_any_work(tmp_path, args):
    read_only = tmp_path / "ro"
    read_only.mkdir()
    read_only.chmod(0o555)
    command = [sys.executable, "-m", "fe_envs.cli", *(a.format(ro=read_only) for a in args)]
    result = subprocess.run(
        command,
        capture_output=True,
        text=True,
        timeout=60,
        preexec_fn=drop_root_overrides if os.geteuid() == 0 else None,
    )
    assert result.returncode == 1, result.stderr
    assert "error: cannot" in result.stderr and str(read_only) in result.stderr
    assert os.listdir(read_only) == []


def test_two_collect_runs_to_one_path_end_with_one_complete_file_of_the_run_that_succeeded(tmp_path):
    out = tmp_path / "same.npz"
    args = ["collect", "fe/HalfCheetahHiP-v0", "--functions", "3", "--points", "20", "--out", str(out)]
    first = start(tmp_path, "work", *args, "--seed", "1")
    second = subprocess.run(
        [sys.executable, "-m", "fe_envs.cli", *args, "--seed", "2"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert second.returncode == 1 and f"another process (pid {first.pid}) is writing" in second.stderr
    code, printed, err = finish(tmp_path, first)
    assert code == 0 and f"wrote {out}" in printed, err
    assert int(load(out)["seed"]) == 1 and sorted(os.listdir(tmp_path)) == ["go", "same.npz"]


def test_two_train_encoder_runs_to_one_folder_cannot_both_succeed(tmp_path):
    first = start(
        tmp_path, "work", "train-encoder", "fe/TagPO-v0", "--out", str(tmp_path / "enc"), "--seed", "1"
    )
    second = subprocess.run(
        [sys.executable, "-m", "fe_envs.cli", "train-encoder", "fe/TagPO-v0", "--out", str(tmp_path / "enc")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert second.returncode == 1 and "another process" in second.stderr
    code, _, err = finish(tmp_path, first)
    assert code == 0, err
    card = json.loads((tmp_path / "enc" / "tag_po.json").read_text())
    assert "--seed 1" in card["command"] and card["encoder_sha256"] == sha256(tmp_path / "enc" / "tag_po.pt")


@pytest.mark.parametrize("kill", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_train_encoder_killed_while_saving_leaves_the_old_encoder_and_card(tmp_path, tiny, kill):
    folder = tmp_path / "enc"
    train_encoder.train("fe/TagPO-v0", folder, progress=False)
    old = {name: sha256(folder / name) for name in ("tag_po.pt", "tag_po.json")}
    writer = start(tmp_path, "write", "train-encoder", "fe/TagPO-v0", "--out", str(folder), "--seed", "1")
    writer.send_signal(kill)
    writer.communicate(timeout=60)
    assert writer.returncode == (-signal.SIGKILL if kill == signal.SIGKILL else 128 + signal.SIGTERM)
    assert {name: sha256(folder / name) for name in old} == old
    FunctionEncoder.load(folder / "tag_po.pt")
    if kill == signal.SIGTERM:
        assert sorted(os.listdir(folder)) == ["tag_po.json", "tag_po.pt"]
    train_encoder.train("fe/TagPO-v0", folder, seed=2, progress=False)  # and the next run cleans up
    assert sorted(os.listdir(folder)) == ["tag_po.json", "tag_po.pt"]


@pytest.mark.parametrize("kill", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_collect_killed_while_writing_leaves_the_old_dataset(tmp_path, kill):
    out = tmp_path / "data.npz"
    args = ["collect", "fe/HalfCheetahHiP-v0", "--functions", "2", "--points", "10", "--out", str(out)]
    assert cli.main(args) == 0
    old = sha256(out)
    writer = start(tmp_path, "write", *args, "--seed", "5")
    writer.send_signal(kill)
    writer.communicate(timeout=60)
    assert sha256(out) == old
    np.testing.assert_array_equal(load(out)["seed"], 0)
    if kill == signal.SIGTERM:
        assert sorted(os.listdir(tmp_path)) == ["data.npz"]


@pytest.mark.parametrize("command", ["collect", "train-encoder"])
@pytest.mark.parametrize("env_id", ["fe/Nope-v0", "CartPole-v1", "HalfCheetah-v5"])
def test_an_id_fe_envs_does_not_register_is_one_line_naming_the_ids(capsys, tmp_path, command, env_id):
    extra = ["--out", str(tmp_path / "x.npz")] if command == "collect" else ["--out", str(tmp_path)]
    assert cli.main([command, env_id, *extra]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert f"fe-envs {command}: error: expected an fe_envs id" in err and "fe/PendulumHiP-v0" in err
    assert os.listdir(tmp_path) == []


def test_help_states_defaults_and_the_thread_flags(capsys):
    for command, expected in (
        ("collect", ["--points POINTS       D, inputs per function (default: 5000)", "(default: 0.5)"]),
        ("train-encoder", ["--threads THREADS", "(default: 1)"]),
        ("quickstart", ["--threads THREADS", "(default: 1000)"]),
    ):
        with pytest.raises(SystemExit):
            cli.main([command, "--help"])
        out = capsys.readouterr().out
        assert all(text in out for text in expected), out
        assert "(default: None)" not in out
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    assert "The ``fe-envs`` command" not in capsys.readouterr().out
