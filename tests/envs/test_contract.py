"""The contract the three environment families share: argument checks, copies, rendering, upstream tests."""

from __future__ import annotations

import copy
import os
import pickle
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import fe_envs  # noqa: F401  (registers the fe/ ids)
from fe_envs.envs._contract import spawn_generators
from fe_envs.envs._tag_parallel import TagParallelEnv
from fe_envs.envs._tag_render import FRAME_SIZE, PATH_RGB, RUNNER_RGB, TAGGER_RGB
from fe_envs.envs.half_cheetah_hip import HalfCheetahHiPEnv
from fe_envs.envs.ms_pacman_goal import GOAL_RGB, MsPacmanGoalEnv
from fe_envs.envs.tag import TagPOEnv

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "upstream_gymnasium_env_tests.py"
FAMILIES = {
    "cheetah": (HalfCheetahHiPEnv, {}, ["hidden_params"], "fe/HalfCheetahHiP-v0"),
    "tag": (TagPOEnv, {}, ["adversary"], "fe/TagPO-v0"),
    "pacman": (
        MsPacmanGoalEnv,
        {"obs_type": "ram", "function_data": "random"},
        ["goal"],
        "fe/MsPacmanGoal-v0",
    ),
}


def make(family: str, **kwargs) -> gym.Env:
    cls, extra, _, _ = FAMILIES[family]
    return cls(**extra, **kwargs)


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("value", [np.int64(16), np.int32(16), np.uint8(16), 16])
def test_n_example_points_accepts_python_and_numpy_integers(family, value):
    _, info = make(family, n_example_points=value).reset(seed=0)
    assert info["function_data"]["x"].shape[0] == 16


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("value", [True, False, 16.0, np.float64(16), -1, np.int64(-1), "16", None])
def test_n_example_points_refuses_everything_else_in_the_same_words(family, value):
    with pytest.raises(ValueError, match=r"^expected n_example_points to be an int >= 0, received "):
        make(family, n_example_points=value)


@pytest.mark.parametrize("family", FAMILIES)
def test_unknown_reset_options_are_named_with_the_accepted_ones(family):
    env = make(family, n_example_points=0)
    accepted = FAMILIES[family][2]
    message = f"unknown reset option(s) ['seed', 'tsak']; accepted: {accepted!r}"
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        env.reset(seed=0, options={"tsak": 1, "seed": 2})
    with pytest.raises(ValueError, match="reset options to be a dict or None"):
        env.reset(seed=0, options=["goal"])


def test_cheetah_refuses_unknown_keywords_by_name():
    with pytest.raises(TypeError) as error:
        HalfCheetahHiPEnv(n_example_point=5)
    message = str(error.value)
    assert message.startswith("HalfCheetahHiPEnv got unknown keyword argument(s) ['n_example_point']")
    assert "'n_example_points'" in message and "'render_mode'" in message and "MujocoEnv" not in message


def test_spawned_generators_are_the_seed_sequence_children():
    # The streams the environments drew before the shared helper existed: rollouts are unchanged.
    for seed in (0, 123):
        children = np.random.SeedSequence(seed).spawn(2)
        helper = spawn_generators(seed, 2)
        for child, generator in zip(children, helper, strict=True):
            assert np.random.default_rng(child).random(4).tolist() == generator.random(4).tolist()
    assert spawn_generators(None, 1)[0].random() != spawn_generators(None, 1)[0].random()


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("how", ["pickle", "deepcopy", "pickle gym.make"])
def test_copies_mid_episode_refuse_to_step_until_reset(family, how):
    env_id = FAMILIES[family][3]
    if how == "pickle gym.make":
        env = gym.make(env_id, n_example_points=0, **FAMILIES[family][1])
    else:
        env = make(family, n_example_points=0)
    env.reset(seed=5)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(6)]
    for action in actions[:3]:
        env.step(action)
    clone = copy.deepcopy(env) if how == "deepcopy" else pickle.loads(pickle.dumps(env))
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\).*pickle or copy.deepcopy"):
        clone.step(actions[3])
    # After a reset the copy is the same environment as the original.
    assert_same_rollout(env, clone, actions)


def assert_same_rollout(a: gym.Env, b: gym.Env, actions: list) -> None:
    for env in (a, b):
        env.reset(seed=9)
    for action in actions:
        step_a, step_b = a.step(action), b.step(action)
        np.testing.assert_array_equal(step_a[0], step_b[0])
        assert step_a[1:4] == step_b[1:4]


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_parallel_tag_copies_refuse_to_step_until_reset(how):
    env = TagParallelEnv()
    env.reset(seed=0)
    action = {agent: np.full(5, 0.5, np.float32) for agent in env.agents}
    env.step(action)
    clone = copy.deepcopy(env) if how == "deepcopy" else pickle.loads(pickle.dumps(env))
    with pytest.raises(RuntimeError, match=r"call reset\(\) first"):
        clone.step(action)
    fresh = TagParallelEnv()
    clone.reset()
    fresh.reset()
    assert clone.step(action)[1] == fresh.step(action)[1]


@pytest.mark.parametrize("env_cls", [TagPOEnv, TagParallelEnv])
def test_tag_frame_shows_both_players_and_the_runners_path(env_cls):
    env = env_cls(render_mode="rgb_array", **({"n_example_points": 0} if env_cls is TagPOEnv else {}))
    env.reset(seed=0)

    def colour_count(frame, rgb):
        return int(np.all(frame == rgb, axis=-1).sum())

    frame = env.render()
    assert frame.shape == (FRAME_SIZE, FRAME_SIZE, 3) and frame.dtype == np.uint8
    # Both start at the centre, the tagger drawn on top; there is no path yet.
    assert colour_count(frame, TAGGER_RGB) > 0 and colour_count(frame, PATH_RGB) == 0
    for _ in range(10):
        if env_cls is TagPOEnv:
            env.step(np.array([1.0, 0.0, 0.0, 0.0, 0.0]))  # no-op: the tagger stays put
        else:
            env.step({"tagger": np.array([1.0, 0, 0, 0, 0]), "runner": np.array([0.0, 1, 0, 1, 0])})
    frame = env.render()
    assert colour_count(frame, RUNNER_RGB) > 0 and colour_count(frame, PATH_RGB) > 0
    centre = FRAME_SIZE // 2
    assert tuple(frame[centre, centre]) == TAGGER_RGB


def test_pacman_frame_is_the_screen_with_the_goal_drawn():
    env = MsPacmanGoalEnv(obs_type="ram", n_example_points=0, render_mode="rgb_array")
    env.reset(seed=0, options={"goal": (100, 60)})
    env.step(2)
    frame = env.render()
    screen = env._emulator.rgb()
    changed = np.any(frame != screen, axis=-1)
    assert frame.shape == (210, 160, 3) and 20 < changed.sum() < 100
    assert np.all(frame[changed] == GOAL_RGB)
    rows, columns = np.nonzero(changed)
    # The success square, in sprite coordinates: the goal plus (-8.5, 5.5).
    assert (rows.min(), rows.max(), columns.min(), columns.max()) == (60, 72, 86, 98)


@pytest.mark.parametrize("family", ["tag", "pacman"])
def test_human_mode_shows_frames_in_a_window(family, monkeypatch):
    pygame = pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = make(family, n_example_points=0, render_mode="human")
    env.reset(seed=0)
    env.action_space.seed(0)
    assert env.step(env.action_space.sample()) is not None and env.render() is None
    assert pygame.display.get_surface() is not None and pygame.mixer.get_init() is None
    env.close()
    assert not pygame.display.get_init()


def test_cheetah_renders_headless_with_egl(tmp_path):
    code = (
        "import gymnasium as gym, fe_envs\n"
        "env = gym.make('fe/HalfCheetahHiP-v0', render_mode='rgb_array', width=64, height=48,\n"
        "               n_example_points=0)\n"
        "env.reset(seed=0)\n"
        "frame = env.render()\n"
        "print(frame.shape, frame.dtype, int(frame.std() > 0))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"},
    )
    if done.returncode != 0 and any(s in done.stderr for s in ("EGL", "egl", "OpenGL", "gladLoadGL")):
        pytest.skip(f"no EGL OpenGL backend for headless MuJoCo rendering: {done.stderr.strip()[-300:]}")
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["(48,", "64,", "3)", "uint8", "1"]
    assert os.listdir(tmp_path) == []


def write_fake_upstream(root: Path, failing: bool) -> None:
    """Three stand-in test files that check what the generated conftest selects."""
    folder = root / "tests" / "envs"
    folder.mkdir(parents=True)
    (folder / "test_envs.py").write_text(
        "from tests.envs.utils import all_testing_env_specs, all_testing_initialised_envs\n"
        "def test_selection():\n"
        "    ids = [spec.id for spec in all_testing_env_specs]\n"
        "    assert ids == ['fe/HalfCheetahHiP-v0', 'fe/TagPO-v0']\n"
        "    assert [env.spec.id for env in all_testing_initialised_envs] == ids\n"
    )
    (folder / "test_action_dim_check.py").write_text(
        "from tests.envs.utils import mujoco_testing_env_specs\n"
        "def test_mujoco():\n"
        "    assert [spec.id for spec in mujoco_testing_env_specs] == ['fe/HalfCheetahHiP-v0']\n"
    )
    (folder / "test_rendering.py").write_text(f"def test_render():\n    assert {not failing}\n")


@pytest.mark.parametrize("failing", [False, True])
def test_upstream_script_selects_the_fe_ids_and_reports_failures(tmp_path, failing):
    write_fake_upstream(tmp_path / "source", failing)
    (tmp_path / "cwd").mkdir()
    ids = ["--ids", "fe/HalfCheetahHiP-v0", "fe/TagPO-v0"]
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "--source", str(tmp_path / "source"), *ids],
        capture_output=True,
        text=True,
        cwd=tmp_path / "cwd",
    )
    assert done.returncode == (1 if failing else 0), done.stdout + done.stderr
    assert ("3 passed" in done.stdout) != failing
    assert os.listdir(tmp_path / "cwd") == []


def test_gymnasium_own_env_tests_pass_over_every_fe_id(tmp_path):
    """Gymnasium's tests/envs files, unchanged: from FE_GYMNASIUM_SOURCE or the PyPI sdist.

    The sdists published so far lack tests/envs/, so without FE_GYMNASIUM_SOURCE (a Gymnasium checkout
    at the installed version's tag) this skips, saying so.
    """
    source = os.environ.get("FE_GYMNASIUM_SOURCE")
    command = [sys.executable, str(SCRIPT), *(["--source", source] if source else [])]
    done = subprocess.run(command, capture_output=True, text=True, cwd=tmp_path, timeout=600)
    if done.returncode == 3:
        pytest.skip(f"Gymnasium's tests/envs files are not available: {done.stderr.strip()}")
    assert done.returncode == 0, done.stdout[-5000:] + done.stderr[-2000:]
    assert os.listdir(tmp_path) == []
