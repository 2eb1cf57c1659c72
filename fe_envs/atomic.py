"""Writing files so that a reader sees either the old file or the complete new one, never half of one."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator


def check_writable_folder(path: str | os.PathLike) -> str:
    """The absolute path of ``path``, after checking that its folder exists (or can be made) and is writable.

    Called before long work starts, so that a bad output path fails in the first second, not after an hour.

    Raises:
        PermissionError: the folder cannot be created or written.
    """
    path = os.path.abspath(os.fspath(path))
    folder = os.path.dirname(path)
    os.makedirs(folder, exist_ok=True)
    if not os.access(folder, os.W_OK | os.X_OK):
        raise PermissionError(f"cannot write into {folder!r} (needed for {os.path.basename(path)!r})")
    return path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[str]:
    """Yields a unique temporary path beside ``path``; renames it onto ``path`` when the block succeeds.

    The temporary file lives in the target's folder (a rename within one file system is atomic) and is
    removed if the block raises, including on KeyboardInterrupt. ``suffix`` keeps an extension that a
    writer insists on (``np.savez`` appends ``.npz`` to names without it).

    Example:
        >>> import os, tempfile
        >>> from fe_envs.atomic import atomic_path
        >>> target = os.path.join(tempfile.mkdtemp(), "out.txt")
        >>> with atomic_path(target) as tmp:
        ...     with open(tmp, "w") as f:
        ...         _ = f.write("done")
        >>> open(target).read()
        'done'
    """
    path = check_writable_folder(path)
    folder, name = os.path.split(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=f".tmp{suffix}", dir=folder)
    os.close(fd)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp)
        raise
