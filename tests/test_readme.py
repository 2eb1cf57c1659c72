"""The README's examples run, as written, in a fresh interpreter and an empty working directory."""

import os
import re
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
with open(os.path.join(ROOT, "README.md")) as readme:
    BLOCKS = re.findall(r"```python\n(.*?)```", readme.read(), flags=re.S)


def test_the_readme_has_examples():
    assert len(BLOCKS) >= 5


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_example_runs(index, tmp_path):
    result = subprocess.run(
        [sys.executable, "-c", BLOCKS[index]], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, f"README example {index} failed:\n{BLOCKS[index]}\n{result.stderr[-3000:]}"
    # Gymnasium's stock HalfCheetah-v5 (not ours) may leave MUJOCO_LOG.TXT; anything else is a leak.
    assert set(os.listdir(tmp_path)) <= {"MUJOCO_LOG.TXT"}, os.listdir(tmp_path)
