"""Runs that start in the same second, or resume one checkpoint twice, never share or lose their outputs."""

import os
import subprocess
import sys
import textwrap
from types import SimpleNamespace

import pytest

from fe_envs import rl
from fe_envs.atomic import OutputLockedError


def run_args(tmp_path, **changes) -> SimpleNamespace:
    args = {"env_id": "fe/TagPO-v0", "exp_name": "ppo", "context": "none", "seed": 1}
    args |= {"runs_dir": str(tmp_path / "runs"), "resume": None, "summary_path": None, "track": False}
    return SimpleNamespace(**(args | changes))


HOLDER = textwrap.dedent(
    """
    import sys
    from types import SimpleNamespace
    from fe_envs import rl
    args = SimpleNamespace(resume=sys.argv[1], exp_name="ppo", summary_path=None, track=False)
    run_dir, _, writer = rl.open_run(args, {"global_step": 0, "run_name": "run"})
    print("held", flush=True)
    sys.stdin.read()  # until the test closes it
    writer.close()
    """
)


def test_two_runs_started_in_the_same_second_get_two_folders(tmp_path, monkeypatch):
    monkeypatch.setattr(rl.tracking.time, "time", lambda: 1_700_000_000.5)
    first_dir, first_name, first = rl.open_run(run_args(tmp_path), None)
    second_dir, second_name, second = rl.open_run(run_args(tmp_path), None)
    first.close(), second.close()
    assert first_dir != second_dir and first_name != second_name
    assert second_name == f"{first_name}-2"
    assert sorted(os.listdir(tmp_path / "runs")) == [first_name, second_name]


def test_a_second_resume_of_a_checkpoint_a_live_run_is_resuming_is_refused(tmp_path):
    run_dir = tmp_path / "runs" / "run"
    run_dir.mkdir(parents=True)
    checkpoint = run_dir / "checkpoint.pt"
    checkpoint.write_bytes(b"")  # open_run reads only the loaded checkpoint's dict
    command = [sys.executable, "-c", HOLDER, str(checkpoint)]
    holder = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        args = run_args(tmp_path, resume=str(checkpoint))
        refused = r"^--resume .*checkpoint.pt: another live run is resuming or writing this checkpoint"
        with pytest.raises(OutputLockedError, match=refused):
            rl.open_run(args, {"global_step": 0, "run_name": "run"})
    finally:
        holder.stdin.close()
        assert holder.wait(timeout=60) == 0
    # The holder let go as it exited, lock files and all: the checkpoint can be resumed again.
    assert not [name for name in os.listdir(run_dir) if name.endswith(".lock")]
    rl.hold_run(str(run_dir), run_args(tmp_path, resume=str(checkpoint)))


def test_a_live_run_holds_its_checkpoint_and_summary(tmp_path):
    run_dir, _, writer = rl.open_run(run_args(tmp_path), None)
    writer.close()
    held = {name for name in os.listdir(run_dir) if name.endswith(".lock")}
    assert held == {".checkpoint.pt.lock", ".summary.json.lock", ".ppo.cleanrl_model.lock"}
