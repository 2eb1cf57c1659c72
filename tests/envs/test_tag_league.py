"""Tests of league v1 (``fe/TagPO-v1``) and of the script that makes the leagues.

The registry-wide tests (``tests/envs/test_registry.py``: check_env, determinism, pickling, sync and async
vector envs) cover ``fe/TagPO-v1`` through the catalog; v0's own tests are in ``test_tag.py``.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import fe_envs  # noqa: F401  (registers fe/TagPO-v1)
from fe_envs.catalog import family_of
from fe_envs.envs.tag import TagPOEnv
from fe_envs.envs.tag_league import RunnerLeague, league_path, load_league

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"
V1 = load_league("v1")
V1_STATS = json.loads((league_path("v1").parent / "league_stats_v1.json").read_text())


def load_script(name: str):
    """Imports ``scripts/<name>.py`` as a module (scripts/ is not a package)."""
    sys.path.insert(0, str(SCRIPTS))
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


measures = load_script("league_measures")


def shipped_distances(league: RunnerLeague, stats: dict) -> dict[str, np.ndarray]:
    """The path and action distances ``(8, R, R)`` of a shipped league, as its script measured them."""
    grid = measures.symmetric_grid(stats["arguments"]["grid"])
    return {
        "path": measures.path_distances(measures.centre_paths(league)),
        "action": measures.action_distances(measures.action_fields(league, grid), grid),
    }


TINY = ["--iterations", "2", "--pairs", "2", "--games", "2", "--horizon", "4", "--hidden", "4"]
TINY += ["--train-candidates", "40", "--min-train", "4", "--test-orbits", "1", "--grid", "8"]


# --- the generator ---------------------------------------------------------------------------------


def test_generator_is_deterministic_and_its_split_is_disjoint(tmp_path: Path) -> None:
    script = load_script("train_league")
    outputs = []
    for run in ("a", "b"):
        script.main(["--version", "v1", "--out-dir", str(tmp_path / run), *TINY])
        stats = json.loads((tmp_path / run / "league_stats_v1.json").read_text())
        for timing in ("training_seconds", "training_cpu_seconds", "total_seconds"):
            stats.pop(timing)
        outputs.append(((tmp_path / run / "runners_v1.npz").read_bytes(), stats))
    assert outputs[0][0] == outputs[1][0]  # the same bytes, not merely the same arrays
    assert outputs[0][1] == outputs[1][1]
    with np.load(tmp_path / "a" / "runners_v1.npz") as data:
        train, test = set(data["train_ids"].tolist()), set(data["test_ids"].tolist())
        size = len(data["w1"])
    assert len(test) == 8 and len(train) >= 2 and not train & test
    assert train | test == set(range(size))
    rule = outputs[0][1]["mirror_rule"]
    assert rule["path"]["holds"] and rule["action"]["holds"]


def test_v2_generator_is_deterministic_and_keeps_three_disjoint_sets(tmp_path: Path) -> None:
    script = load_script("train_league")
    tiny = [a if a != "4" or TINY[i - 1] != "--min-train" else "1" for i, a in enumerate(TINY)]
    outputs = []
    for run in ("a", "b"):
        script.main(["--version", "v2", "--out-dir", str(tmp_path / run), *tiny, "--validation-orbits", "1"])
        stats = json.loads((tmp_path / run / "league_stats_v2.json").read_text())
        for timing in ("training_seconds", "training_cpu_seconds", "total_seconds"):
            stats.pop(timing)
        outputs.append(((tmp_path / run / "runners_v2.npz").read_bytes(), stats))
    assert outputs[0] == outputs[1]
    league = RunnerLeague.from_file(tmp_path / "a" / "runners_v2.npz")
    train, validation, test = set(league.train_ids), set(league.validation_ids), set(league.test_ids)
    assert len(test) == 8 and len(validation) == 8 and train
    # League order: training runners first, then validation, then held out.
    assert max(train) < min(validation) and max(validation) < min(test)
    for key in ("mirror_rule", "mirror_rule_validation"):
        rule = outputs[0][1][key]
        assert rule["path"]["holds"] and rule["action"]["holds"], key


def test_a_league_without_a_partition_is_refused() -> None:
    weights = {key: V1.weights[key][:4] for key in V1.weights}
    with pytest.raises(ValueError, match=r"validation_ids and test_ids to partition range\(4\)"):
        RunnerLeague(weights, np.array([0, 1]), np.array([2, 3]), np.array([1]))


def test_choose_training_drops_the_runners_that_break_the_mirror_rule() -> None:
    # Points on a line; runner 0 is held out and runner 1 sits on its mirror image (-x for x).
    x = np.array([0.5, -0.52, 2.0, 3.0, 4.0, 5.0])
    plain = np.abs(x[:, None] - x[None])
    mirrored = np.abs(x[:, None] + x[None])
    by_symmetry = np.stack([plain, mirrored])
    kept = measures.choose_training([by_symmetry], np.arange(1, 6), np.array([0]), minimum=3)
    assert kept.tolist() == [2, 3, 4, 5]
    rule = measures.mirror_rule(by_symmetry, kept, np.array([0]))
    assert rule["holds"] and rule["threshold_median_nearest_training"] == 1.0
    assert not measures.mirror_rule(by_symmetry, np.arange(1, 6), np.array([0]))["holds"]
    with pytest.raises(RuntimeError, match="fewer than 5 training runners"):
        measures.choose_training([by_symmetry], np.arange(1, 6), np.array([0]), minimum=5)


def test_images_of_a_runner_are_exact_under_the_square_symmetries() -> None:
    grid = measures.symmetric_grid(8)
    for symmetry in measures.SYMMETRIES:
        assert np.allclose(grid[measures.grid_permutation(grid, symmetry)], grid @ symmetry)
    # A field and its own image under every symmetry are at distance 0 from one another.
    fields = V1.actions(0, grid)[None]
    images = measures.action_distances(np.concatenate([fields, fields]), grid)
    assert images[0, 0, 1] == 0.0 and images[1:, 0, 1].min() > 0.05  # a runner is not its own rotation


# --- the shipped league v1 -------------------------------------------------------------------------


def test_v1_league_is_large_and_its_split_is_disjoint() -> None:
    train, test = set(V1.train_ids), set(V1.test_ids)
    assert len(train) >= 96 and len(test) >= 24 and not train & test
    assert train | test == set(range(V1.size))
    assert V1.size == family_of("fe/TagPO-v1").task_dim == len(V1_STATS["per_runner"]["pull"])


def test_shipped_v1_league_satisfies_the_mirror_rule() -> None:
    train, test = np.array(V1.train_ids), np.array(V1.test_ids)
    for name, by_symmetry in shipped_distances(V1, V1_STATS).items():
        rule = measures.mirror_rule(by_symmetry, train, test)
        assert rule["holds"], (name, rule)
        # The README's figures are these (recomputed from the shipped weights).
        assert rule == V1_STATS["mirror_rule"][name]


def test_v1_league_produces_the_documented_actions() -> None:
    x = np.array([[0.0, 0.0], [0.5, -0.5]], dtype=np.float32)
    actions = V1.actions(0, x)
    assert actions.shape == (2, 5) and actions.dtype == np.float32
    # Pinned from the shipped file (fe_envs/assets/tag/README.md): runner 0, anchored at (-0.67, -0.16),
    # pushes towards -x and -y from the centre. Retraining league v1 changes it.
    np.testing.assert_allclose(actions[0], [0.512876, 0.000176, 0.999333, 0.017095, 0.980386], atol=1e-5)
    np.testing.assert_array_equal(actions, V1.actions(0, x))  # deterministic


# --- fe/TagPO-v1 -----------------------------------------------------------------------------------


def test_v1_env_plays_league_v1_and_v0_keeps_its_league() -> None:
    env = gym.make("fe/TagPO-v1", n_example_points=32)
    _, info = env.reset(seed=0)
    assert env.unwrapped.league is V1 and info["task"].shape == (V1.size,)
    assert info["adversary_id"] in V1.train_ids and info["task"][info["adversary_id"]] == 1.0
    np.testing.assert_array_equal(
        info["function_data"]["y"], V1.actions(info["adversary_id"], info["function_data"]["x"])
    )
    seen = set()
    test_env = TagPOEnv("test", n_example_points=0, league_version="v1")
    for seed in range(300):
        seen.add(test_env.reset(seed=seed)[1]["adversary_id"])
    assert seen == set(V1.test_ids)
    assert TagPOEnv(n_example_points=0).league.size == 16  # the default stays v0
    assert gym.make("fe/TagPO-v0").unwrapped.league.size == 16


def test_bad_league_version_raises() -> None:
    with pytest.raises(ValueError, match=r"expected league_version in \('v0', 'v1', 'v2'\), received 'v3'"):
        TagPOEnv(league_version="v3")


@pytest.mark.parametrize("env_id", ["fe/TagPO-v0", "fe/TagPO-v1", "fe/TagPO-v2"])
def test_encoder_cards_report_the_training_runners_mse_they_have(env_id: str) -> None:
    from fe_envs.encoder import FunctionEncoder
    from fe_envs.wrappers.pretrained import pretrained_path

    path = Path(pretrained_path(env_id))
    card = json.loads(path.with_suffix(".json").read_text())
    split_mse = load_script("tag_encoder_split_mse")
    mse = split_mse.training_runners_mse(env_id, FunctionEncoder.load(path), card)
    assert mse == pytest.approx(card["training_runners_mse"], rel=1e-4)
    assert card["held_out_over_training"] == pytest.approx(card["held_out_mse"] / mse, rel=1e-4)


# --- league v2 and fe/TagPO-v2 ---------------------------------------------------------------------

V2 = load_league("v2")
V2_STATS = json.loads((league_path("v2").parent / "league_stats_v2.json").read_text())


def test_shipped_v2_league_has_six_held_out_and_two_validation_orbits_under_the_mirror_rule() -> None:
    train, validation, test = (np.array(ids) for ids in (V2.train_ids, V2.validation_ids, V2.test_ids))
    assert len(test) == 48 and len(validation) == 16 and len(train) >= 96
    assert V2.size == family_of("fe/TagPO-v2").task_dim == len(V2_STATS["per_runner"]["pull"])
    for name, by_symmetry in shipped_distances(V2, V2_STATS).items():
        for key, others in (("mirror_rule", test), ("mirror_rule_validation", validation)):
            rule = measures.mirror_rule(by_symmetry, train, others)
            assert rule["holds"], (name, key, rule)
            assert rule == V2_STATS[key][name]  # the README's figures, recomputed from the shipped weights


def test_v2_env_draws_each_set_and_its_splits_reach_the_evaluation() -> None:
    from fe_envs.evaluation import splits

    for adversary_set, ids in (
        ("validation", V2.validation_ids),
        ("test", V2.test_ids),
        ("train", V2.train_ids),
    ):
        env = TagPOEnv(adversary_set, n_example_points=0, league_version="v2")
        seen = {env.reset(seed=seed)[1]["adversary_id"] for seed in range(400)}
        assert seen <= set(ids) and len(seen) > len(ids) // 2, adversary_set
    standard = splits("fe/TagPO-v2")
    assert sorted(standard) == ["test", "train", "validation"]
    assert standard["validation"].env_kwargs == {"adversary_set": "validation"}
    assert not set(standard["validation"].seeds) & set(standard["test"].seeds)


def test_v2_league_produces_the_documented_actions() -> None:
    # fe_envs/assets/tag/README.md pins training runner 0's action at the centre; retraining changes it.
    np.testing.assert_allclose(
        V2.actions(0, np.zeros((1, 2), np.float32))[0],
        [0.824248, 0.002703, 0.999676, 0.002595, 0.978031],
        atol=1e-6,
    )
