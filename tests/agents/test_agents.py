"""Smoke tests of the agents through their real command lines: one or two updates per env and context.

Every run gets a tiny random function encoder of the right dimensions (independent of the shipped
ones), writes its logs and summary into tmp_path, and must log an episodic return to TensorBoard and
finite zero-shot evaluation metrics for every held-out split.
"""

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from fe_envs.catalog import family_of
from fe_envs.encoder import FunctionEncoder

AGENTS = Path(__file__).resolve().parents[2] / "agents"


def agent_module(name: str):
    """``agents/<name>.py`` imported as a module (its Args, Agent, ...), without running it."""
    spec = importlib.util.spec_from_file_location(name, AGENTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# Two updates of 2 envs x 10 steps; 10-step episodes, so each update ends two of them.
PPO_TINY = [
    "--num-envs", "2", "--num-steps", "10", "--total-timesteps", "40", "--max-episode-steps", "10",
    "--num-minibatches", "2", "--update-epochs", "1", "--hidden-size", "8", "--eval-episodes", "2",
    "--eval-every", "1",
]  # fmt: skip
DQN_TINY = [
    "--total-timesteps", "30", "--learning-starts", "10", "--train-frequency", "1", "--gradient-steps", "1",
    "--batch-size", "8", "--buffer-size", "64", "--max-episode-steps", "10", "--hidden-size", "8",
    "--n-layers", "1", "--late-size", "8", "--eval-episodes", "1", "--eval-every", "20",
]  # fmt: skip


def tiny_encoder(tmp_path: Path, env_id: str) -> str:
    torch.manual_seed(0)
    path = tmp_path / "encoder.pt"
    family = family_of(env_id)
    FunctionEncoder(family.n, family.m, n_basis=8, hidden_size=16, n_layers=1).save(path)
    return str(path)


def run_cli(script: str, tmp_path: Path, flags: list[str], summary: str = "summary.json"):
    """Runs `agents/<script>` with `flags`, logs under `tmp_path/runs`; returns the finished process."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, str(AGENTS / script), "--runs-dir", str(tmp_path / "runs")]
    command += ["--summary-path", str(tmp_path / "out" / summary), *flags]
    # The user's environment as it is: no thread settings that a user's run would not have.
    return subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=600)


def tensorboard_scalars(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar in a TensorBoard run folder (all its event files), as (step, value) pairs per tag."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir))
    events.Reload()
    return {tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]}


def run_agent(
    script: str, tmp_path: Path, flags: list[str], summary: str = "summary.json"
) -> tuple[dict, dict[str, list[float]]]:
    """Runs `agents/<script>` with `flags`; returns its JSON summary and its TensorBoard scalars."""
    done = run_cli(script, tmp_path, flags, summary)
    assert done.returncode == 0, f"{done.args}\n{done.stdout[-2000:]}\n{done.stderr[-4000:]}"
    (run_dir,) = (tmp_path / "runs").iterdir()
    scalars = {tag: [v for _, v in pairs] for tag, pairs in tensorboard_scalars(run_dir).items()}
    return json.loads((tmp_path / "out" / summary).read_text()), scalars


def check_run(summary: dict, scalars: dict, splits: set[str], steps: int) -> None:
    assert summary["global_step"] == steps
    assert summary["wall_time_s"] > 0
    returns = scalars.get("charts/episodic_return", [])
    assert returns, f"no episodic return was logged; scalars: {sorted(scalars)}"
    assert returns == pytest.approx(summary["episodes"]["return"], rel=1e-6)
    assert all(math.isfinite(r) for r in returns)
    assert "charts/SPS" in scalars
    assert set(summary["eval"]) == splits
    for split, metrics in summary["eval"].items():
        assert all(math.isfinite(v) for v in metrics.values()), (split, metrics)
        assert scalars[f"eval/{split}/return"][-1] == pytest.approx(metrics["return"], rel=1e-6)


@pytest.mark.parametrize(
    ("env_id", "context", "extra"),
    [
        ("fe/HalfCheetahHiP-v0", "none", []),
        ("fe/HalfCheetahHiP-v0", "oracle", []),
        ("fe/HalfCheetahHiP-v0", "fe", ["--n-example-points", "20"]),
        ("fe/TagPO-v0", "oracle", ["--context-skip"]),
        ("fe/TagPO-v0", "fe", ["--n-example-points", "50", "--context-skip", "--no-norm-obs"]),
        ("fe/PendulumHiP-v0", "fe", []),  # any catalog id with Box actions, through the catalog alone
    ],
)
def test_ppo_continuous(tmp_path, env_id, context, extra):
    flags = ["--env-id", env_id, "--context", context, *PPO_TINY, *extra]
    if context == "fe":
        flags += ["--encoder-path", tiny_encoder(tmp_path, env_id)]
    summary, scalars = run_agent("ppo_continuous.py", tmp_path, flags)
    check_run(summary, scalars, set(family_of(env_id).eval_splits), steps=40)
    assert summary["args"]["context"] == context
    assert {"losses/value_loss", "losses/policy_loss", "losses/approx_kl"} <= set(scalars)
    assert len(summary["eval_history"]) == 2  # --eval-every 1: after both updates


def test_ppo_online_fe_saves_normalisation_with_model(tmp_path):
    flags = ["--env-id", "fe/TagPO-v0", "--context", "fe", "--context-source", "online", "--save-model"]
    flags += ["--encoder-path", tiny_encoder(tmp_path, "fe/TagPO-v0"), *PPO_TINY]
    summary, scalars = run_agent("ppo_continuous.py", tmp_path, flags)
    check_run(summary, scalars, {"train", "test"}, steps=40)
    (model,) = (tmp_path / "runs").glob("*/*.cleanrl_model")
    state = torch.load(model)
    assert state["obs_rms.mean"].shape == (2 + 8,)  # position + 8 coefficients
    assert state["obs_rms.count"] > 40  # every observation seen went into the statistics


def test_ppo_seeded_run_is_reproducible(tmp_path):
    flags = ["--env-id", "fe/TagPO-v0", "--context", "none", "--seed", "3", *PPO_TINY]
    first, scalars = run_agent("ppo_continuous.py", tmp_path / "a", flags)
    check_run(first, scalars, {"train", "test"}, steps=40)
    second, _ = run_agent("ppo_continuous.py", tmp_path / "b", flags)
    assert second["episodes"] == first["episodes"]
    assert second["eval"] == first["eval"]


@pytest.mark.parametrize(
    ("obs_type", "context", "extra"),
    [
        ("ram", "none", []),
        ("ram", "oracle", ["--head", "psi"]),
        ("ram", "fe", ["--head", "psi", "--exploration", "boltzmann"]),
        ("ram", "fe", ["--context-source", "online", "--relabel-goals", "0"]),
        ("ram", "fe", ["--head", "psi", "--relabel-goals", "8", "--target", "max"]),
        ("ram", "oracle", ["--relabel-goals", "0", "--target-update", "gradient-step", "--loss", "huber"]),
        ("pixels", "none", []),
        ("pixels", "fe", ["--head", "psi"]),
        ("pixels", "oracle", []),
    ],
)
def test_dqn(tmp_path, obs_type, context, extra):
    flags = ["--env-id", "fe/MsPacmanGoal-v0", "--obs-type", obs_type, "--context", context]
    flags += [*DQN_TINY, *extra]
    if context == "fe":
        flags += ["--encoder-path", tiny_encoder(tmp_path, "fe/MsPacmanGoal-v0"), "--n-example-points", "16"]
    summary, scalars = run_agent("dqn.py", tmp_path, flags)
    check_run(summary, scalars, {"train", "test"}, steps=30)
    for metrics in summary["eval"].values():
        assert 0.0 <= metrics["success_rate"] <= 1.0
        assert metrics["final_distance"] >= 0.0
    assert len(summary["eval_history"]) == 2  # at step 20 and at the end
    # Where the run departs from the paper's DQN, written with the summary (v0: the earlier defaults)
    assert summary["paper_deviations"]["target_weights"] == {"ours": "online", "paper": "target"}
    assert 0 < summary["eval_wall_time_s"] < summary["wall_time_s"]


def test_ppo_prints_progress_and_captures_video(tmp_path):
    flags = ["--env-id", "fe/PendulumHiP-v0", "--context", "none", "--total-timesteps", "512"]
    flags += ["--num-steps", "256", "--eval-every", "0", "--capture-video"]
    done = run_cli("ppo_continuous.py", tmp_path, flags)
    assert done.returncode == 0, done.stderr[-3000:]
    # One line per update: steps done of the total, speed, recent return, time left.
    progress = [line for line in done.stdout.splitlines() if line.startswith("step ")]
    assert len(progress) == 2 and progress[-1].startswith("step 512/512 (100 %)"), done.stdout[-2000:]
    assert "SPS" in progress[-1] and "episodic return (last 10) " in progress[-1] and "left" in progress[-1]
    (run_dir,) = (tmp_path / "runs").iterdir()
    videos = list((run_dir / "videos").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 0


def test_track_without_wandb_is_a_clear_error(tmp_path):
    pytest.importorskip("tensorboard")
    try:
        import wandb  # noqa: F401

        pytest.skip("wandb is installed: --track would start a real run")
    except ImportError:
        pass
    flags = ["--env-id", "fe/PendulumHiP-v0", "--context", "none", "--total-timesteps", "256"]
    done = run_cli("ppo_continuous.py", tmp_path, [*flags, "--num-steps", "256", "--track"])
    assert done.returncode != 0 and "pip install wandb" in done.stderr


@pytest.mark.parametrize(
    ("script", "flags", "message"),
    [
        ("dqn.py", ["--env-id", "CartPole-v1", "--context", "none"], "expected an fe_envs id"),
        (
            "dqn.py",
            ["--env-id", "fe/MsPacmanGoal-v1", "--total-timesteps", "2000"],
            "is not larger than --learning-starts 5000",
        ),
        (
            "ppo_continuous.py",
            ["--env-id", "fe/MsPacmanGoal-v1", "--context", "none"],
            "needs Box actions; fe/MsPacmanGoal-v1 has Discrete(5) (Discrete actions: agents/dqn.py)",
        ),
        (
            "ppo_continuous.py",
            ["--env-id", "fe/PendulumHiP-v0", "--total-timesteps", "100"],
            "smaller than one update",
        ),
    ],
)
def test_a_setup_mistake_is_one_line_with_argparses_status(tmp_path, script, flags, message):
    done = run_cli(script, tmp_path, flags)
    assert done.returncode == 2, done.stderr
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith(f"{AGENTS / script}: error: ") and message in last, done.stderr
    assert "Traceback" not in done.stderr
