"""The scripts in examples/ run (at their default, small budgets) without error."""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = sorted(f for f in os.listdir(os.path.join(ROOT, "examples")) if f.endswith(".py"))


# Examples of an optional extra: the module the extra installs.
NEEDS = {"rllib_ppo.py": "ray"}


@pytest.mark.parametrize("name", EXAMPLES)
def test_example_runs(name, tmp_path):
    if name in NEEDS:
        pytest.importorskip(NEEDS[name], reason=f"{name} needs the fe-envs[{NEEDS[name]}] extra")
    result = subprocess.run(
        [sys.executable, os.path.join(ROOT, "examples", name)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip()
    assert os.listdir(tmp_path) == []
