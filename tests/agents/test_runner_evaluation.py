"""Tag's evaluation protocol: every runner of a split played equally, the same episodes for every variant
of a seed, and the reference taggers measured on exactly those episodes."""

import json
from collections import Counter
from importlib import resources
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch

import fe_envs
from fe_envs import rl
from fe_envs.encoder import FunctionEncoder
from fe_envs.envs.tag_league import default_league

gym.register_envs(fe_envs)


def evaluations(context: str, n_envs: int, rounds: int = 2, encoder=None, eval_splits=None):
    args = SimpleNamespace(
        env_id="fe/TagPO-v0", context=context, context_source="examples", n_example_points=20,
        max_episode_steps=None, eval_rounds=rounds, eval_episodes=n_envs, eval_splits=eval_splits,
    )  # fmt: skip
    return rl.runner_evaluations(args, encoder)


def still(obs, reset_infos):
    """Zero force (the env's actions are intensities in [0, 1]; equal ones cancel)."""
    return np.zeros((len(reset_infos), 5), np.float32)


def test_every_runner_of_each_split_is_played_equally_often():
    evals = evaluations("none", n_envs=3, rounds=2)
    league = default_league()
    assert set(evals) == {"train", "test"}
    for split, runners in (("train", league.train_ids), ("test", league.test_ids)):
        evals[split].run(still, seed=5)
        counts = Counter(e["runner"] for e in evals[split].episodes)
        assert sorted(counts) == sorted(runners)
        assert set(counts.values()) == {2}
        assert len({e["seed"] for e in evals[split].episodes}) == 2 * len(runners)  # a seed per episode


def test_eval_splits_choose_the_splits_played_and_unknown_names_are_refused():
    evals = evaluations("none", n_envs=2, eval_splits=("train",))
    assert set(evals) == {"train"}
    evals["train"].close()
    with pytest.raises(ValueError, match=r"--eval-splits must name splits of fe/TagPO-v0, one or more of "
                       r"\['test', 'train'\]; received \['validation'\]"):  # fmt: skip
        evaluations("none", n_envs=2, eval_splits=("validation",))


def test_two_variants_of_a_seed_play_the_same_episodes():
    torch.manual_seed(0)
    encoder = FunctionEncoder(2, 5, n_basis=4, hidden_size=8, n_layers=1)
    seen: dict[str, list[float]] = {}

    def recording(name):
        """A fixed action; records each step's example points (fe keeps them, oracle has none)."""

        def act(obs, reset_infos):
            seen.setdefault(name, []).extend(
                float(info["function_data"]["x"].sum()) for info in reset_infos if "function_data" in info
            )
            return np.tile(np.linspace(0.0, 1.0, 5, dtype=np.float32), (len(reset_infos), 1))

        return act

    a, b = evaluations("fe", n_envs=2, encoder=encoder), evaluations("fe", n_envs=7, encoder=encoder)
    oracle = evaluations("oracle", n_envs=4)
    result_a, result_b = a["test"].run(recording("a"), 11), b["test"].run(recording("b"), 11)
    result_o = oracle["test"].run(recording("o"), 11)
    assert a["test"].episodes == b["test"].episodes == oracle["test"].episodes
    assert result_a == result_b == result_o
    assert not seen["o"] and len(set(seen["a"])) == 2 * 5  # a fresh example set per episode
    assert set(seen["a"]) == set(seen["b"])  # the same example points, whatever the envs stepped together
    other = evaluations("none", n_envs=2)["test"]
    other.run(still, 12)
    assert [e["seed"] for e in other.episodes] != [e["seed"] for e in a["test"].episodes]


@pytest.mark.parametrize("split", ["train", "test"])
def test_references_are_measured_on_the_played_episodes(split):
    evaluation = evaluations("none", n_envs=4, rounds=1)[split]
    result = evaluation.run(still, seed=3)
    # Standing still is what the agent did here, on the same episodes.
    assert result["reference/stand_still"] == pytest.approx(result["return"], abs=1e-9)
    # The league's README lists each runner's reference returns (scripts/train_league.py).
    stats_path = resources.files("fe_envs") / "assets" / "tag" / "league_stats.json"
    stats = json.loads(stats_path.read_text())["returns"]
    played = [e["runner"] for e in evaluation.episodes]
    for name, key in (("region", "go_to_region"), ("pursuer", "pursuer")):
        assert result[f"reference/{name}"] == pytest.approx(
            np.mean([stats[key][i] for i in played]), abs=2e-3
        )
    assert result["reference/region"] > result["reference/stand_still"] + 1.0  # knowing the runner pays
    for runner in set(played):
        assert result[f"return/runner_{runner}"] == pytest.approx(stats["stay_at_centre"][runner], abs=2e-3)


def test_rejects_an_empty_evaluation():
    with pytest.raises(ValueError, match="rounds >= 1"):
        evaluations("none", n_envs=2, rounds=0)


def test_ppo_summary_stores_every_runner_and_the_references(tmp_path):
    from tests.agents.test_agents import PPO_TINY, run_agent

    flags = ["--env-id", "fe/TagPO-v0", "--context", "oracle", "--eval-rounds", "2", *PPO_TINY]
    summary, scalars = run_agent("ppo_continuous.py", tmp_path, flags)
    league = default_league()
    for split, runners in (("train", league.train_ids), ("test", league.test_ids)):
        metrics = summary["eval"][split]
        assert {f"return/runner_{i}" for i in runners} | {
            f"reference/{r}" for r in rl.tag_evaluation.REFERENCES
        } <= set(metrics)
        assert np.mean([metrics[f"return/runner_{i}"] for i in runners]) == pytest.approx(metrics["return"])
        assert f"eval/{split}/reference/region" in scalars
