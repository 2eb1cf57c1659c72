"""requirements/lock.txt is installable from the public index: exact public pins, nothing local."""

import re
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.version import Version

ROOT = Path(__file__).resolve().parent.parent
LOCK = ROOT / "requirements" / "lock.txt"
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+)$")


def pins() -> dict[str, str]:
    lines = [line.strip() for line in LOCK.read_text().splitlines()]
    return dict(PIN.fullmatch(line).groups() for line in lines if line and not line.startswith("#"))


def test_every_lock_line_is_an_exact_pin():
    bad = [
        line
        for line in LOCK.read_text().splitlines()
        if line.strip() and not line.startswith("#") and not PIN.fullmatch(line.strip())
    ]
    assert not bad, f"expected 'name==version' lines only, got: {bad}"


def test_the_lock_holds_no_local_version_labels():
    # A local label (torch==2.13.0+cpu) exists on one machine's disk only: no public index serves it, and
    # pip ends in ResolutionImpossible everywhere else.
    local = {name: version for name, version in pins().items() if Version(version).local is not None}
    assert not local, f"public versions only in requirements/lock.txt, found local labels: {local}"


def test_the_lock_satisfies_pyproject():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    locked = {name.lower().replace("_", "-"): version for name, version in pins().items()}
    for text in project["dependencies"]:
        requirement = Requirement(text)
        name = requirement.name.lower().replace("_", "-")
        assert name in locked, f"{name} is a dependency but not in the lock"
        assert requirement.specifier.contains(locked[name]), f"lock {name}=={locked[name]} outside {text}"
