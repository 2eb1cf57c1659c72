"""What every benchmark records beside its numbers, and how it writes them: atomically, never half a file."""

from __future__ import annotations

import json
import os
import platform
import shlex
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from fe_envs.atomic import atomic_path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def git_state() -> dict[str, Any]:
    """The revision the numbers came from, and whether fe_envs/'s code differed from it (None outside git)."""

    def git(*args: str) -> str | None:
        try:
            return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout
        except (OSError, subprocess.CalledProcessError):
            return None

    revision = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--", ":(glob)fe_envs/**/*.py")
    return {
        "revision": None if revision is None else revision.strip(),
        "fe_envs_code_modified": None if status is None else bool(status.strip()),
    }


def machine() -> dict[str, Any]:
    """Facts that make a number interpretable later: date, machine, library versions, git revision."""
    import numpy

    facts: dict[str, Any] = {
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "numpy": numpy.__version__,
    }
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            facts["cpu"] = next(line.split(":", 1)[1].strip() for line in cpuinfo if "model name" in line)
    except (OSError, StopIteration):
        pass
    for module in ("mujoco", "gymnasium", "torch"):
        try:
            facts[module] = __import__(module).__version__
        except ImportError:
            pass
    facts["git"] = git_state()
    return facts


def command(module: str, argv: list[str] | None = None) -> str:
    """The command line that reproduces this run: ``python -m <module> <arguments>``."""
    return shlex.join(["python", "-m", module, *(sys.argv[1:] if argv is None else argv)])


def write_json(path: str | os.PathLike, payload: dict[str, Any]) -> None:
    """Writes ``payload`` to ``path`` atomically (``fe_envs.atomic``)."""
    with atomic_path(path) as tmp, open(tmp, "w") as out:
        json.dump(payload, out, indent=2)
        out.write("\n")


def write_text(path: str | os.PathLike, text: str) -> None:
    """Writes ``text`` to ``path`` atomically (a Markdown table, usually)."""
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text)


def save_figure(fig: Any, path: str | os.PathLike, **kwargs: Any) -> None:
    """``fig.savefig(path, **kwargs)``, atomically; the format comes from ``path``'s extension."""
    with atomic_path(path, suffix=os.path.splitext(path)[1]) as tmp:
        fig.savefig(tmp, **kwargs)


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend (no display needed), imported only when a figure is drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
