"""`fe-envs train-encoder` and `fe-envs quickstart` through the real command line, at tiny sizes.

tests/test_cli.py covers argument checks, locking and interrupted writes in-process; these run the installed
command end to end in an empty working directory, as a user would.
"""

import hashlib
import json
import math
import os
import re
import shutil
import subprocess
import sys

import pytest

from fe_envs.encoder import FunctionEncoder


def fe_envs(*args: str, cwd) -> subprocess.CompletedProcess:
    """Runs the ``fe-envs`` console script of this interpreter's environment."""
    script = shutil.which("fe-envs", path=os.path.dirname(sys.executable))
    assert script is not None, f"no fe-envs command beside {sys.executable}: is the package installed?"
    completed = subprocess.run(
        [script, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert completed.returncode == 0, (completed.stdout + completed.stderr)[-3000:]
    return completed


def test_train_encoder_with_a_scaled_down_recipe_writes_a_loadable_encoder_and_its_card(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    completed = fe_envs("train-encoder", "fe/TagPO-v0", "--scale", "0.002", "--seed", "3", cwd=work)
    # The default output folder is ./encoders, and nothing else is written to the working directory.
    assert sorted(os.listdir(work)) == ["encoders"]
    assert sorted(os.listdir(work / "encoders")) == ["tag_po.json", "tag_po.pt"]
    card = json.loads((work / "encoders" / "tag_po.json").read_text())
    assert card["env_id"] == "fe/TagPO-v0"
    assert card["command"].endswith("train-encoder fe/TagPO-v0 --scale 0.002 --seed 3")
    # --scale multiplies the recipe's steps and functions (1000 steps × 0.002 = 2).
    assert card["n_steps"] == 2 and card["data"]["train_functions"] < card["recipe"]["n_functions"]
    assert math.isfinite(card["held_out_mse"]) and card["held_out_mse"] > 0
    weights = (work / "encoders" / "tag_po.pt").read_bytes()
    assert card["encoder_sha256"] == hashlib.sha256(weights).hexdigest()
    encoder = FunctionEncoder.load(work / "encoders" / "tag_po.pt")
    assert encoder.config == card["encoder"]
    assert "held-out MSE" in completed.stdout and "tag_po.pt" in completed.stdout


@pytest.mark.slow
def test_quickstart_with_few_steps_prints_both_parts_and_writes_nothing(tmp_path):
    completed = fe_envs("quickstart", "--steps", "3", "--seed", "0", cwd=tmp_path)
    out = completed.stdout
    # Part 1: the three models' held-out errors on new quadratics.
    rows = dict(re.findall(r"^(MLP|FE|FE \+ MLP) +([0-9.]+) +[0-9.]+$", out, flags=re.M))
    assert set(rows) == {"MLP", "FE", "FE + MLP"}, out
    assert all(math.isfinite(float(v)) and float(v) > 0 for v in rows.values()), rows
    # Part 2: the shipped cheetah encoder's coefficients tell unseen dynamics apart (a fixed seed and a
    # fixed encoder: the right episode's coefficients predict better than a wrong episode's).
    right, wrong = map(
        float,
        re.search(r"Right episode's coefficients: MSE ([0-9.]+); a wrong episode's: ([0-9.]+)", out).groups(),
    )
    assert right < wrong, out
    assert os.listdir(tmp_path) == []
