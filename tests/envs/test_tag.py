"""Tests of the partially observable tag environments and the shipped runner league."""

from __future__ import annotations

import importlib.util
import pickle
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from mpe2._mpe_utils.core import Agent, World
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    performance_benchmark,
    render_test,
)

import fe_envs  # noqa: F401  (registers fe/TagPO-v0)
from fe_envs.envs import tag
from fe_envs.envs.tag import TagParallelEnv, TagPOEnv
from fe_envs.envs.tag_league import default_league, default_league_path
from fe_envs.envs.tag_physics import RUNNER, TAGGER, WALL, action_force, integrate

ENV_ID = "fe/TagPO-v0"
LEAGUE = default_league()


def rollout(env: gym.Env, seed: int, resets: int = 3, steps: int = 12) -> list:
    """Seeded resets and fixed-action steps; everything the env returns, flattened to arrays."""
    actions = np.random.default_rng(123).uniform(0, 1, (steps, 5)).astype(np.float32)
    record = []
    for episode in range(resets):
        obs, info = env.reset(seed=seed if episode == 0 else None)
        record += [
            info["adversary_id"],
            obs,
            info["function_data"]["x"],
            info["function_data"]["y"],
        ]
        for action in actions:
            obs, reward, _, _, info = env.step(action)
            record += [obs, reward, info["function_sample"]["x"], info["function_sample"]["y"]]
    return record


def assert_same(a: list, b: list) -> None:
    assert len(a) == len(b)
    for left, right in zip(a, b, strict=True):
        np.testing.assert_array_equal(left, right)


def adversary_sequence(env: gym.Env, seed: int, resets: int = 8) -> list[int]:
    ids = [env.reset(seed=seed)[1]["adversary_id"]]
    return ids + [env.reset()[1]["adversary_id"] for _ in range(resets - 1)]


# --- Gymnasium API --------------------------------------------------------------------------


def test_check_env_passes_without_warnings() -> None:
    # Made outside the check: since fe/TagPO-v1 exists, gym.make of v0 warns that v0 is out of date.
    env = gym.make(ENV_ID, n_example_points=50).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert [str(w.message) for w in caught] == []


def test_making_v0_warns_that_a_newer_version_exists() -> None:
    with pytest.warns(DeprecationWarning, match=r"fe/TagPO-v0 is out of date.*`v2`"):
        gym.make(ENV_ID, n_example_points=0)


def test_registration_truncates_after_50_steps() -> None:
    env = gym.make(ENV_ID, n_example_points=0)
    env.reset(seed=0)
    action = np.full(5, 0.5, dtype=np.float32)
    for _ in range(49):
        assert env.step(action)[3] is False
    _, reward, terminated, truncated, _ = env.step(action)
    assert (terminated, truncated) == (False, True)
    assert isinstance(reward, float)


def test_info_contract() -> None:
    env = TagPOEnv(n_example_points=64)
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and obs.shape == (2,)
    assert np.array_equal(obs, [0.0, 0.0])
    data = info["function_data"]
    assert data["x"].dtype == data["y"].dtype == np.float32
    assert data["x"].shape == (64, 2) and data["y"].shape == (64, 5)
    assert np.all(np.abs(data["x"]) <= 1) and np.all((data["y"] > 0) & (data["y"] < 1))
    np.testing.assert_array_equal(data["y"], LEAGUE.actions(info["adversary_id"], data["x"]))
    assert type(info["adversary_id"]) is int and info["adversary_id"] in LEAGUE.train_ids
    assert info["task"].dtype == np.float32 and info["task"].shape == (LEAGUE.size,)
    assert info["task"][info["adversary_id"]] == 1.0 and info["task"].sum() == 1.0
    _, reward, terminated, truncated, step_info = env.step(np.full(5, 0.5, np.float32))
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    sample = step_info["function_sample"]
    assert sample["x"].dtype == sample["y"].dtype == np.float32
    assert sample["x"].shape == (2,) and sample["y"].shape == (5,)
    np.testing.assert_array_equal(sample["x"], [0.0, 0.0])  # the runner acted at the centre
    np.testing.assert_array_equal(sample["y"], LEAGUE.actions(info["adversary_id"], sample["x"][None])[0])
    assert step_info["adversary_id"] == info["adversary_id"]
    np.testing.assert_array_equal(step_info["task"], info["task"])


def test_returned_arrays_are_fresh_copies() -> None:
    env = TagPOEnv(n_example_points=8)
    obs, info = env.reset(seed=0, options={"adversary": 0})
    obs[:] = 5.0
    info["task"][:] = 7.0
    obs2, _, _, _, info2 = env.step(np.full(5, 0.5, np.float32))
    assert np.all(np.abs(obs2) <= WALL) and info2["task"].sum() == 1.0
    info2["function_sample"]["x"][:] = 9.0
    _, _, _, _, info3 = env.step(np.full(5, 0.5, np.float32))
    assert np.all(np.abs(info3["function_sample"]["x"]) <= WALL)


def test_ego_view_matches_the_two_player_game() -> None:
    env = TagPOEnv(n_example_points=0)
    env.reset(seed=0, options={"adversary": 3})
    game = TagParallelEnv(max_cycles=50)
    game.reset()
    actions = np.random.default_rng(0).uniform(0, 1, (30, 5)).astype(np.float32)
    for action in actions:
        obs, reward, _, _, info = env.step(action)
        runner_action = info["function_sample"]["y"]
        game_obs, rewards, _, _, _ = game.step({"tagger": action, "runner": runner_action})
        np.testing.assert_array_equal(obs, game_obs["tagger"])
        assert reward == rewards["tagger"] == -rewards["runner"]
        state = game.state()
        assert reward == pytest.approx(-0.1 * np.linalg.norm(state[0:2] - state[4:6]), rel=1e-6)


def test_runner_heads_for_its_region() -> None:
    env = TagPOEnv(adversary_set="all", n_example_points=0)
    env.reset(seed=0, options={"adversary": 7})  # anchor (0.675, -0.225)
    for _ in range(8):
        info = env.step(np.array([1, 0, 0, 0, 0], dtype=np.float32))[4]
    x, y = info["function_sample"]["x"]
    assert x > 0.3 and y < 0.0


# --- Seeding, pickling, vector envs ---------------------------------------------------------


def test_seeded_determinism_over_several_resets() -> None:
    first = rollout(gym.make(ENV_ID, n_example_points=32), seed=11)
    second = rollout(gym.make(ENV_ID, n_example_points=32), seed=11)
    assert_same(first, second)


def test_adversary_sequence_depends_on_seed_only() -> None:
    seq = adversary_sequence(TagPOEnv(n_example_points=0), seed=5)
    assert seq == adversary_sequence(TagPOEnv(n_example_points=500), seed=5)
    assert seq != adversary_sequence(TagPOEnv(n_example_points=0), seed=6)
    assert len(set(adversary_sequence(TagPOEnv(n_example_points=0), seed=5, resets=40))) > 5


def test_example_points_depend_on_seed() -> None:
    env = TagPOEnv(n_example_points=16)
    x0 = env.reset(seed=0)[1]["function_data"]["x"]
    x1 = env.reset(seed=1)[1]["function_data"]["x"]
    assert not np.array_equal(x0, x1)
    np.testing.assert_array_equal(x0, env.reset(seed=0)[1]["function_data"]["x"])


def test_pickle_round_trip_behaves_identically() -> None:
    env = TagPOEnv(adversary_set="test", n_example_points=16)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.adversary_set == "test" and clone.n_example_points == 16
    assert_same(rollout(env, seed=2), rollout(clone, seed=2))


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_envs_run_through_an_autoreset(mode: str) -> None:
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode=mode, n_example_points=20)
    try:
        obs, info = envs.reset(seed=[1, 2])
        assert obs.shape == (2, 2) and info["function_data"]["y"].shape == (2, 20, 5)
        assert info["task"].shape == (2, LEAGUE.size)
        actions = np.full((2, 5), 0.5, dtype=np.float32)
        for _ in range(50):
            obs, reward, terminated, truncated, info = envs.step(actions)
        assert truncated.all() and not terminated.any() and reward.dtype == np.float64
        obs, _, _, _, info = envs.step(actions)  # NEXT_STEP autoreset: the reset step
        np.testing.assert_array_equal(obs, np.zeros((2, 2)))
        assert info["function_data"]["x"].shape == (2, 20, 2)
    finally:
        envs.close()


def test_async_vector_env_matches_sync() -> None:
    def make() -> gym.Env:
        return gym.make(ENV_ID, n_example_points=10)

    results = []
    for vector_cls in (gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv):
        envs = vector_cls([make, make])
        _, info = envs.reset(seed=4)
        out = [info["adversary_id"], info["function_data"]["y"]]
        for _ in range(5):
            out += list(envs.step(np.full((2, 5), 0.3, dtype=np.float32))[:2])
        envs.close()
        results.append(out)
    assert_same(*results)


# --- Adversary sets and options -------------------------------------------------------------


def test_split_is_disjoint_and_covers_the_league() -> None:
    train, test = set(LEAGUE.train_ids), set(LEAGUE.test_ids)
    assert len(train) >= 10 and len(test) >= 5 and not train & test
    assert train | test == set(range(LEAGUE.size))
    for name, ids in (("train", train), ("test", test), ("all", train | test)):
        seen = set(adversary_sequence(TagPOEnv(name, n_example_points=0), seed=0, resets=200))
        assert seen == ids


def test_adversary_option_selects_the_runner() -> None:
    env = TagPOEnv(adversary_set="all", n_example_points=0)
    for index in (1, 12, np.int64(15)):
        assert env.reset(seed=0, options={"adversary": index})[1]["adversary_id"] == index
    assert env.reset(seed=0, options={"adversary": None})[1]["adversary_id"] in range(LEAGUE.size)


@pytest.mark.parametrize(
    ("adversary_set", "options", "match"),
    [
        ("all", {"adversary": LEAGUE.size}, "league index"),
        ("all", {"adversary": -1}, "league index"),
        ("train", {"adversary": LEAGUE.test_ids[0]}, "adversary_set='train'"),
        ("test", {"adversary": LEAGUE.train_ids[0]}, "adversary_set='test'"),
        ("all", {"adversary": True}, "to be an int"),
        ("all", {"adversary": 1.0}, "to be an int"),
        ("all", {"opponent": 1}, r"unknown reset option\(s\) \['opponent'\]; accepted: \['adversary'\]"),
    ],
)
def test_bad_reset_options_raise(adversary_set: str, options: dict, match: str) -> None:
    env = TagPOEnv(adversary_set=adversary_set, n_example_points=0)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"adversary_set": "held_out"}, "expected adversary_set in"),
        ({"n_example_points": -1}, "n_example_points to be an int >= 0"),
        ({"n_example_points": 10.0}, "n_example_points to be an int >= 0"),
        ({"n_example_points": True}, "n_example_points to be an int >= 0"),
        ({"example_inputs": "grid"}, r"expected example_inputs in \('uniform', 'fixed'\), received 'grid'"),
        ({"adversary_set": "validation"}, "league v0 has no validation runners; .* league v2"),
    ],
)
def test_bad_constructor_arguments_raise(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        TagPOEnv(**kwargs)


def test_fixed_example_inputs_are_the_same_at_every_reset_and_change_nothing_else() -> None:
    fixed = TagPOEnv(n_example_points=300, example_inputs="fixed")
    uniform = TagPOEnv(n_example_points=300)
    seen = []
    for seed in (0, 1, 2):
        _, info = fixed.reset(seed=seed)
        _, plain = uniform.reset(seed=seed)
        seen.append(info["function_data"]["x"])
        # The same runner and the same actions of it at the (fixed) positions.
        assert info["adversary_id"] == plain["adversary_id"]
        np.testing.assert_array_equal(
            info["function_data"]["y"], LEAGUE.actions(info["adversary_id"], info["function_data"]["x"])
        )
    assert all(np.array_equal(seen[0], x) for x in seen[1:])
    assert not np.array_equal(seen[0], plain["function_data"]["x"])
    # Fresh, writable copies; the first N of a larger fixed set; the option survives pickling.
    seen[0][0] = 5.0
    _, info = fixed.reset(seed=0)
    assert info["function_data"]["x"][0, 0] != 5.0
    larger = TagPOEnv(n_example_points=1000, example_inputs="fixed").reset(seed=0)[1]["function_data"]["x"]
    np.testing.assert_array_equal(larger[:300], info["function_data"]["x"])
    copy = pickle.loads(pickle.dumps(fixed))
    np.testing.assert_array_equal(copy.reset(seed=9)[1]["function_data"]["x"], info["function_data"]["x"])


def test_zero_example_points_turns_function_data_off() -> None:
    _, info = TagPOEnv(n_example_points=0).reset(seed=0)
    assert "function_data" not in info and "task" in info


@pytest.mark.parametrize(
    ("action", "match"),
    [
        (np.full(4, 0.5), r"Action dimension mismatch: .* shape \(5,\), received shape \(4,\)"),
        (np.full((1, 5), 0.5), r"shape \(5,\), received shape \(1, 5\)"),
        (np.array([0.5, 0.5, np.nan, 0.5, 0.5]), "finite"),
        (np.array([0.5, 0.5, np.inf, 0.5, 0.5]), "finite"),
        ("left", "to be 5 numbers"),
    ],
)
def test_invalid_actions_raise(action: object, match: str) -> None:
    env = TagPOEnv(n_example_points=0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)


def test_out_of_range_actions_are_clipped() -> None:
    clipped, raw = TagPOEnv(n_example_points=0), TagPOEnv(n_example_points=0)
    clipped.reset(seed=0)
    raw.reset(seed=0)
    for _ in range(5):
        expected = clipped.step(np.array([0.0, 1.0, 0.0, 0.3, 0.0]))
        got = raw.step(np.array([-5.0, 7.0, -0.5, 0.3, -1e9]))
        assert_same(list(expected[:2]), list(got[:2]))


def test_step_before_reset_raises() -> None:
    with pytest.raises(RuntimeError, match="reset"):
        TagPOEnv(n_example_points=0).step(np.full(5, 0.5))


# --- The league -----------------------------------------------------------------------------


def test_league_file_is_small_and_loads() -> None:
    assert default_league_path().stat().st_size < 200_000
    assert LEAGUE.size == 16 and LEAGUE.weights["w1"].shape == (16, 2, 32)
    with pytest.raises(ValueError):
        LEAGUE.weights["w1"][0, 0, 0] = 0.0  # read-only: envs share one cached copy


def test_league_produces_the_documented_actions() -> None:
    x = np.array([[0.0, 0.0], [0.5, -0.5]], dtype=np.float32)
    actions = LEAGUE.actions(0, x)
    assert actions.shape == (2, 5) and actions.dtype == np.float32
    # Pinned from the shipped file (fe_envs/assets/tag/README.md): runner 0 heads for (-x, -y).
    np.testing.assert_allclose(actions[0], [0.987544, 0.002183, 0.978734, 0.000188, 0.993328], atol=1e-5)
    np.testing.assert_array_equal(actions, LEAGUE.actions(0, x))  # deterministic
    # BLAS may round differently for another batch size; the values agree to float32 precision.
    np.testing.assert_allclose(actions[1:], LEAGUE.actions(0, x[1:]), rtol=1e-5, atol=1e-6)


def test_runners_give_different_function_data() -> None:
    env = TagPOEnv(adversary_set="all", n_example_points=2_000)
    data = [env.reset(seed=0, options={"adversary": i})[1]["function_data"] for i in range(16)]
    for d in data[1:]:
        np.testing.assert_array_equal(d["x"], data[0]["x"])  # same states for every runner
    y = np.stack([d["y"] for d in data])
    gaps = np.linalg.norm(y[:, None] - y[None], axis=-1).mean(axis=-1)
    assert gaps[~np.eye(16, dtype=bool)].min() > 0.3  # README: minimum 0.45


@pytest.mark.parametrize("pair", [(0, 1), (5, 10), (13, 14)])
def test_changing_the_adversary_changes_a_seeded_rollout(pair: tuple[int, int]) -> None:
    rewards = []
    for index in pair:
        env = TagPOEnv(adversary_set="all", n_example_points=0)
        env.reset(seed=0, options={"adversary": index})
        # A tagger drifting towards +x: mirror-image runners (e.g. 5 and 10) are equally far from
        # a tagger that stays at the centre.
        drift = np.array([0, 1, 0, 0, 0], dtype=np.float32)
        rewards.append([env.step(drift)[1] for _ in range(50)])
    assert np.abs(np.subtract(*rewards)).max() > 0.02


# --- Physics and the PettingZoo game ---------------------------------------------------------


def test_physics_matches_mpe2_world_step() -> None:
    world = World()
    world.dim_c = 0
    world.agents = [Agent(), Agent()]
    for agent, body in zip(world.agents, (TAGGER, RUNNER), strict=True):
        agent.collide, agent.silent = False, True
        agent.accel, agent.max_speed, agent.size = body.accel, body.max_speed, body.size
        agent.state.p_pos, agent.state.p_vel = np.zeros(2), np.zeros(2)
        agent.action.c = np.zeros(0)
    accel = np.array([TAGGER.accel, RUNNER.accel])
    max_speed = np.array([TAGGER.max_speed, RUNNER.max_speed])
    pos, vel = np.zeros((2, 2)), np.zeros((2, 2))
    walls_hit = 0
    for action in np.random.default_rng(0).uniform(0, 1, (200, 2, 5)):
        force = action_force(action, accel)
        for agent, f in zip(world.agents, force, strict=True):
            agent.action.u = f
        world.step()
        for agent in world.agents:  # the paper's hard walls, on top of mpe2's integrator
            outside = np.abs(agent.state.p_pos) > WALL
            agent.state.p_pos = np.clip(agent.state.p_pos, -WALL, WALL)
            agent.state.p_vel = np.where(outside, 0.0, agent.state.p_vel)
            walls_hit += int(outside.any())
        pos, vel = integrate(pos, vel, force, max_speed)
        np.testing.assert_array_equal(pos, [a.state.p_pos for a in world.agents])
        np.testing.assert_array_equal(vel, [a.state.p_vel for a in world.agents])
    assert walls_hit > 0  # the comparison did exercise the walls


def test_parallel_env_passes_the_pettingzoo_api_tests() -> None:
    parallel_api_test(TagParallelEnv(), num_cycles=60)
    parallel_seed_test(lambda: TagParallelEnv())


def test_aec_env_passes_the_pettingzoo_api_test() -> None:
    env = tag.env()
    api_test(env, num_cycles=60)
    assert env.metadata["render_modes"] == ["human", "rgb_array"] and env.metadata["render_fps"] == 10


def test_render_and_max_cycles_pass_the_pettingzoo_tests(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # render_test also opens the "human" window
    render_test(tag.env)
    max_cycles_test(tag)


def test_pettingzoo_performance_benchmark_runs(capsys: pytest.CaptureFixture[str]) -> None:
    performance_benchmark(tag.env())  # 5 s: PettingZoo's fixed duration
    assert "cycles per second" in capsys.readouterr().out


def test_parallel_env_truncates_and_validates() -> None:
    env = TagParallelEnv(max_cycles=3)
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"tagger", "runner"} and env.state().shape == (8,)
    good = np.full(5, 0.5, dtype=np.float32)
    with pytest.raises(ValueError, match="expected actions for exactly"):
        env.step({"tagger": good})
    with pytest.raises(ValueError, match="action for 'runner' with finite values"):
        env.step({"tagger": good, "runner": np.full(5, np.nan)})
    for _ in range(3):
        _, rewards, terminations, truncations, _ = env.step({"tagger": good, "runner": good})
    assert all(truncations.values()) and not any(terminations.values()) and env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({"tagger": good, "runner": good})
    with pytest.raises(ValueError, match="max_cycles"):
        TagParallelEnv(max_cycles=0)


def test_speed_benchmark_runs() -> None:
    path = Path(__file__).resolve().parents[2] / "benchmarks" / "env_speed_tag.py"
    spec = importlib.util.spec_from_file_location("env_speed_tag", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    report = module.run(duration_s=0.02)
    assert report["ratio"] > 0 and set(report["results"]) >= {"fe_TagPO_v0", "mpe2_simple_tag_1v1_parallel"}
