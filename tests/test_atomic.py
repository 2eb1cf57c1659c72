"""fe_envs.atomic under faults: killed writers, failed writes, concurrent writers, unwritable folders."""

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from fe_envs.atomic import (
    OutputLockedError,
    atomic_path,
    atomic_paths,
    check_writable_folder,
    output_lock,
    sigterm_raises,
)


def write(path, text):
    with atomic_path(path) as tmp, open(tmp, "w") as out:
        out.write(text)


def start_writer(target, hold: str) -> subprocess.Popen:
    """A process that starts writing ``target`` (or only locks it) and waits, printing 'ready' first."""
    body = {
        "write": f"""
            with atomic_path({str(target)!r}) as tmp:
                with open(tmp, "w") as out:
                    out.write("half of a new fi")
                print("ready", flush=True)
                time.sleep(60)
        """,
        "lock": f"""
            with output_lock({str(target)!r}):
                print("ready", flush=True)
                time.sleep(60)
        """,
    }[hold]
    script = "import time\nfrom fe_envs.atomic import atomic_path, output_lock\n" + textwrap.dedent(body)
    process = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert process.stdout.readline().strip() == "ready"
    return process


def test_write_replaces_the_whole_file_and_leaves_nothing_else(tmp_path):
    target = tmp_path / "out.txt"
    write(target, "old")
    write(target, "new")
    assert target.read_text() == "new"
    assert os.listdir(tmp_path) == ["out.txt"]
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask  # as open() would make it, not mkstemp's 0600


def test_a_failed_write_keeps_the_old_file(tmp_path):
    target = tmp_path / "out.txt"
    write(target, "old")
    with pytest.raises(RuntimeError, match="boom"), atomic_path(target) as tmp:
        with open(tmp, "w") as out:
            out.write("ne")
        raise RuntimeError("boom")
    assert target.read_text() == "old" and os.listdir(tmp_path) == ["out.txt"]


def test_files_written_together_are_renamed_only_when_all_are_written(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    with pytest.raises(KeyboardInterrupt), atomic_paths(a, b) as (tmp_a, tmp_b):
        Path(tmp_a).write_text("a")
        raise KeyboardInterrupt
    assert os.listdir(tmp_path) == []
    with atomic_paths(a, b) as (tmp_a, tmp_b):
        Path(tmp_a).write_text("a")
        Path(tmp_b).write_text("b")
    assert a.read_text() + b.read_text() == "ab" and sorted(os.listdir(tmp_path)) == ["a.txt", "b.txt"]


def test_sigterm_mid_write_keeps_the_old_file_and_removes_the_temporary(tmp_path):
    target = tmp_path / "out.txt"
    write(target, "old")
    writer = start_writer(target, "write")
    assert len(os.listdir(tmp_path)) == 3  # target, temporary, lock
    writer.send_signal(signal.SIGTERM)
    assert writer.wait(timeout=30) == 128 + signal.SIGTERM
    assert target.read_text() == "old" and os.listdir(tmp_path) == ["out.txt"]


def test_sigkill_mid_write_keeps_the_old_file_and_the_next_writer_cleans_up(tmp_path):
    target = tmp_path / "out.txt"
    write(target, "old")
    writer = start_writer(target, "write")
    writer.kill()
    writer.wait(timeout=30)
    assert target.read_text() == "old"
    assert len(os.listdir(tmp_path)) == 3  # SIGKILL cannot be handled: the temporary stays, for now
    write(target, "new")  # the kernel released the dead writer's lock
    assert target.read_text() == "new" and os.listdir(tmp_path) == ["out.txt"]


def test_a_second_writer_fails_at_once_while_another_process_writes(tmp_path):
    target = tmp_path / "out.txt"
    holder = start_writer(target, "lock")
    try:
        with pytest.raises(OutputLockedError, match=rf"another process \(pid {holder.pid}\) is writing"):
            write(target, "mine")
        with pytest.raises(OutputLockedError), output_lock(tmp_path / "other.txt", target):
            pass
    finally:
        holder.kill()
        holder.wait(timeout=30)
    assert not target.exists()
    write(target, "mine")
    assert target.read_text() == "mine"


def test_locks_held_by_this_process_are_reused(tmp_path):
    target = tmp_path / "out.txt"
    with output_lock(target):
        write(target, "inside")
        assert sorted(os.listdir(tmp_path)) == [".out.txt.lock", "out.txt"]
    assert os.listdir(tmp_path) == ["out.txt"]


def test_bad_output_paths_fail_before_any_work(tmp_path):
    (tmp_path / "file").write_text("")
    with pytest.raises(PermissionError, match="cannot create the output folder"):
        check_writable_folder(tmp_path / "file" / "sub" / "out.npz")
    with pytest.raises(IsADirectoryError, match="is a folder"):
        check_writable_folder(tmp_path)
    assert check_writable_folder(tmp_path / "new" / "out.npz") == str(tmp_path / "new" / "out.npz")
    assert os.listdir(tmp_path / "new") == []  # the probe file is gone


def test_sigterm_raises_only_where_sigterm_would_kill():
    outer = signal.signal(signal.SIGTERM, signal.SIG_DFL)  # whatever the test runner installed
    try:
        check_sigterm_raises()
    finally:
        signal.signal(signal.SIGTERM, outer)


def check_sigterm_raises():
    with sigterm_raises():
        with pytest.raises(SystemExit) as exit_info:
            os.kill(os.getpid(), signal.SIGTERM)
        assert exit_info.value.code == 128 + signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    calls = []
    previous = signal.signal(signal.SIGTERM, lambda *_: calls.append(1))
    try:
        with sigterm_raises():
            os.kill(os.getpid(), signal.SIGTERM)  # the program's own handler is left in charge
        assert calls == [1]
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_the_data_is_on_disk_before_the_rename_and_the_rename_after_it(tmp_path, monkeypatch):
    # A rename that reaches the disk before the data does leaves, after a power cut, a complete-looking
    # target with nothing in it: each temporary's fsync must come before any rename, the folder's after.
    calls = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        path = os.readlink(f"/proc/self/fd/{fd}")
        calls.append(("fsync", path, Path(path).read_text() if os.path.isfile(path) else None))
        real_fsync(fd)

    def replace(src, dst):
        calls.append(("replace", os.fspath(src), os.fspath(dst)))
        real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    with atomic_paths(a, b) as (tmp_a, tmp_b):
        Path(tmp_a).write_text("all of a")
        Path(tmp_b).write_text("all of b")
    monkeypatch.undo()
    assert calls == [
        ("fsync", tmp_a, "all of a"),
        ("fsync", tmp_b, "all of b"),
        ("replace", tmp_a, str(a)),
        ("replace", tmp_b, str(b)),
        ("fsync", str(tmp_path), None),
    ]
