"""Writing files so that a reader sees either the old file or the complete new one, never half of one.

Every file fe_envs writes (datasets, encoders and their cards, benchmark results) goes through here:

- All or nothing: the data goes to a unique temporary file beside the target (``.NAME.XXXXXXXX.tmp``),
  is flushed to disk and renamed onto the target (a rename within one folder is atomic). The temporary
  file is removed when the write raises, on Ctrl-C and, while ``sigterm_raises`` is active (it is, inside
  ``atomic_path``), on SIGTERM. SIGKILL can leave a temporary file behind but never a damaged target; the
  next writer of that target removes it.
- One writer at a time: ``output_lock`` holds an ``flock`` on ``.NAME.lock`` beside each target, so a
  second process writing the same file fails at once with ``OutputLockedError`` instead of racing the
  first (long jobs take it before their work starts). The kernel drops the lock when its holder dies, so
  a killed run never blocks the next one. Not available on Windows, where writes are still atomic.
- Fail early: ``check_writable_folder`` creates and removes a file in the target's folder, so a
  read-only output folder fails before the work, not after it.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import tempfile
import threading
from collections.abc import Iterator
from types import FrameType

try:
    import fcntl
except ImportError:  # Windows: no advisory locks; writes stay atomic
    fcntl = None  # type: ignore[assignment]

# The mode a plain open() would give a new file (mkstemp makes its files 0600).
_UMASK = os.umask(0o022)
os.umask(_UMASK)

# Targets whose lock this process holds, and the lock file's descriptor: a process may nest
# ``atomic_path`` inside its own ``output_lock`` (flock would refuse a second descriptor of ours).
_held: dict[str, int] = {}
_held_guard = threading.Lock()


class OutputLockedError(RuntimeError):
    """Another process is writing the same file."""


def check_writable_dir(folder: str | os.PathLike) -> str:
    """The absolute path of ``folder``, after creating it if needed and writing a probe file into it.

    Raises:
        PermissionError: the folder cannot be created or written (the message says why).
    """
    folder = os.path.abspath(os.fspath(folder))
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as error:
        raise PermissionError(f"cannot create the output folder {folder!r}: {error.strerror}") from error
    try:
        fd, probe = tempfile.mkstemp(prefix=".fe_envs-write-probe.", dir=folder)
    except OSError as error:
        raise PermissionError(f"cannot write into the output folder {folder!r}: {error.strerror}") from error
    os.close(fd)
    os.remove(probe)
    return folder


def check_writable_folder(path: str | os.PathLike) -> str:
    """The absolute path of the file ``path``, after checking that its folder exists (or can be made) and is
    writable, and that ``path`` is not itself a folder.

    Called before long work starts, so that a bad output path fails in the first second, not after an hour.

    Raises:
        PermissionError: the folder cannot be created or written.
        IsADirectoryError: ``path`` names a folder.
    """
    path = os.path.abspath(os.fspath(path))
    if os.path.isdir(path):
        raise IsADirectoryError(f"{path!r} is a folder; name the file to write")
    check_writable_dir(os.path.dirname(path))
    return path


@contextlib.contextmanager
def output_lock(*paths: str | os.PathLike) -> Iterator[list[str]]:
    """Checks every target's folder and holds each target against other writers for the block.

    Yields the targets' absolute paths. Take it before long work that ends in writing ``paths``: a second
    run aimed at the same files then fails in its first second. Locks this process already holds are
    reused, so ``atomic_path`` can run inside the block. Leftover temporary files of earlier, killed writers
    of these targets are removed.

    Raises:
        PermissionError: a target's folder cannot be created or written.
        OutputLockedError: another process holds one of the targets.
    """
    targets = [check_writable_folder(p) for p in paths]
    acquired: list[str] = []
    try:
        for target in sorted(set(targets)):
            with _held_guard:
                if target in _held or fcntl is None:
                    continue
                _held[target] = _acquire(target)
            acquired.append(target)
            _remove_stale_temporaries(target)
        yield targets
    finally:
        for target in reversed(acquired):
            _release(target)


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """Within the block, SIGTERM raises ``SystemExit(143)`` instead of killing the process outright.

    So ``finally`` blocks run and temporary files are removed. Only in the main thread (the only one that
    can handle signals) and only while SIGTERM has its default action: a handler the program installed
    is left alone.
    """
    install = (
        threading.current_thread() is threading.main_thread()
        and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    )
    if install:
        signal.signal(signal.SIGTERM, _raise_system_exit)
    try:
        yield
    finally:
        if install:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)


@contextlib.contextmanager
def atomic_paths(*paths: str | os.PathLike, suffix: str = "") -> Iterator[list[str]]:
    """Yields one unique temporary path beside each of ``paths``; renames each onto its target when the block
    succeeds, removes them all when it raises.

    Use it for files that belong together (an encoder and its card): they are renamed one after the other
    only once all are written. ``suffix`` keeps an extension a writer insists on (``savefig`` picks the
    format from it). The targets are locked for the block (see ``output_lock``).

    Raises:
        PermissionError: a target's folder cannot be created or written.
        OutputLockedError: another process is writing one of the targets.
    """
    with output_lock(*paths) as targets, sigterm_raises():
        temporaries: list[str] = []
        try:
            for target in targets:
                folder, name = os.path.split(target)
                fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=f".tmp{suffix}", dir=folder)
                os.close(fd)
                temporaries.append(tmp)
            yield temporaries
            for tmp, target in zip(temporaries, targets, strict=True):
                _make_durable(tmp, target)
            for tmp, target in zip(temporaries, targets, strict=True):
                os.replace(tmp, target)
            for folder in {os.path.dirname(t) for t in targets}:
                _fsync_folder(folder)
        except BaseException:
            for tmp in temporaries:
                with contextlib.suppress(FileNotFoundError):
                    os.remove(tmp)
            raise


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[str]:
    """Yields a unique temporary path beside ``path``; renames it onto ``path`` when the block succeeds.

    The temporary file lives in the target's folder (a rename within one file system is atomic) and is
    removed if the block raises, including on KeyboardInterrupt and SIGTERM. ``suffix`` keeps an extension
    that a writer insists on (``np.savez`` appends ``.npz`` to names without it). See ``atomic_paths``.

    Example:
        >>> import os, tempfile
        >>> from fe_envs.atomic import atomic_path
        >>> target = os.path.join(tempfile.mkdtemp(), "out.txt")
        >>> with atomic_path(target) as tmp:
        ...     with open(tmp, "w") as f:
        ...         _ = f.write("done")
        >>> open(target).read()
        'done'
        >>> sorted(os.listdir(os.path.dirname(target)))  # no temporary or lock file left
        ['out.txt']
    """
    with atomic_paths(path, suffix=suffix) as (tmp,):
        yield tmp


def _raise_system_exit(signum: int, frame: FrameType | None) -> None:
    raise SystemExit(128 + signum)


def _lock_file(target: str) -> str:
    folder, name = os.path.split(target)
    return os.path.join(folder, f".{name}.lock")


def _acquire(target: str) -> int:
    lock = _lock_file(target)
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666 & ~_UMASK)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.read(fd, 32).decode(errors="replace").strip()
            os.close(fd)
            raise OutputLockedError(
                f"another process{f' (pid {owner})' if owner else ''} is writing {target!r}; "
                "wait for it to finish, or write somewhere else"
            ) from None
        # The holder before us removes the lock file as it releases it: if that happened between our open
        # and our flock, we hold a lock on a removed file that nobody else sees, so open it again.
        with contextlib.suppress(FileNotFoundError):
            mine, current = os.fstat(fd), os.stat(lock)
            if (mine.st_dev, mine.st_ino) == (current.st_dev, current.st_ino):
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
                return fd
        os.close(fd)


def _release(target: str) -> None:
    with _held_guard:
        fd = _held.pop(target)
    # Remove while still holding the lock (see _acquire), then let it go.
    with contextlib.suppress(FileNotFoundError):
        os.remove(_lock_file(target))
    os.close(fd)


def _remove_stale_temporaries(target: str) -> None:
    # Only called with the target's lock held, so no live writer owns these.
    folder, name = os.path.split(target)
    pattern = re.compile(rf"\.{re.escape(name)}\.[A-Za-z0-9_]{{8}}\.tmp.*")
    for entry in os.listdir(folder):
        if pattern.fullmatch(entry):
            with contextlib.suppress(FileNotFoundError):
                os.remove(os.path.join(folder, entry))


def _make_durable(tmp: str, target: str) -> None:
    # A replaced file keeps its permissions; a new one gets what open() would have given it.
    try:
        mode = os.stat(target).st_mode & 0o7777
    except FileNotFoundError:
        mode = 0o666 & ~_UMASK
    os.chmod(tmp, mode)
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_folder(folder: str) -> None:
    # Makes the rename itself durable; not every platform can open a folder.
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
