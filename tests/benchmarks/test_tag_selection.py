"""benchmarks/tag_selection.py: choices read validation runners only, with equal budgets per method."""

import copy

import pytest

from benchmarks import tag_selection
from fe_envs.envs.tag_league import load_league


def fake_summaries(validation: dict[str, list[float]], test: float = 0.0) -> dict:
    """Summaries with a validation return per seed and a held-out return that would change any choice."""
    return {
        name: {
            seed: {"eval": {"validation": {"return": v}, "test": {"return": test - 100 * v}}}
            for seed, v in enumerate(values, start=1)
        }
        for name, values in validation.items()
    }


def every_candidate(value: float = -3.0) -> dict[str, list[float]]:
    return {name: [value] * 3 for c in tag_selection.CANDIDATES.values() for name in c}


def test_every_method_has_the_same_tuning_budget():
    sizes = {method: len(c) for method, c in tag_selection.CANDIDATES.items()}
    assert len(set(sizes.values())) == 1, sizes
    spec = tag_selection.selection_spec("cpu", [1, 2, 3])
    per_method = {
        method: sum(1 for name, _, _ in spec if name in candidates)
        for method, candidates in tag_selection.CANDIDATES.items()
    }
    assert set(per_method.values()) == {12}, per_method


def test_selection_runs_never_play_held_out_runners():
    for name, _, cmd in tag_selection.selection_spec("cpu", [1, 2, 3]):
        i = cmd.index("--eval-splits")
        assert cmd[i + 1 : i + 3] == ["train", "validation"] and "test" not in cmd, (name, cmd)
        assert cmd[cmd.index("--env-id") + 1] == "fe/TagPO-v2"
        # The transformer candidates go to their own agent file; the FE ones to ppo_continuous.py.
        assert cmd[0] == (
            "agents/ppo_transformer.py" if "transformer" in name else "agents/ppo_continuous.py"
        )


def test_the_choice_follows_validation_returns_and_ignores_everything_else():
    values = every_candidate()
    values["fe_lambda_1e-1"] = [-2.0, -2.2, -2.1]
    values["transformer_w32_lr3e-4"] = [-1.5, -1.9, -1.7]
    chosen = tag_selection.select(fake_summaries(values))
    assert (
        chosen["fe"]["chosen"] == "fe_lambda_1e-1"
        and chosen["transformer"]["chosen"] == "transformer_w32_lr3e-4"
    )
    # Held-out returns that favour another candidate change nothing; validation returns do.
    summaries = fake_summaries(values)
    tampered = copy.deepcopy(summaries)
    for seed in tampered["fe_lambda_1"].values():
        seed["eval"]["test"]["return"] = 100.0
    assert tag_selection.select(tampered) == tag_selection.select(summaries)
    values["fe_lambda_1"] = [0.0] * 3
    assert tag_selection.select(fake_summaries(values))["fe"]["chosen"] == "fe_lambda_1"


def test_a_method_with_unequal_seeds_is_not_chosen_yet():
    values = every_candidate()
    values["fe_lambda_1e-2"] = [-1.0, -1.0]  # one seed short
    chosen = tag_selection.select(fake_summaries(values))
    assert chosen["fe"]["chosen"] is None and chosen["transformer"]["chosen"] is not None


def test_the_final_stage_varies_only_what_it_says():
    chosen = {"fe": "fe_lambda_1e-1", "transformer": "transformer_w64_lr1e-4"}
    variants = tag_selection.final_variants(chosen)
    fe, fe_200 = variants["fe_selected"][1], variants["fe_selected_200"][1]
    assert fe == tag_selection.CANDIDATES["fe"]["fe_lambda_1e-1"]
    assert [a for a in fe_200 if a != "200"] == [a for a in fe if a != "10000"]
    assert (
        variants["transformer_selected_1000"][1][-1] != "200"
        and "1000" in variants["transformer_selected_1000"][1]
    )


def test_validation_and_held_out_runners_are_disjoint():
    league = load_league("v2")
    train, validation, test = set(league.train_ids), set(league.validation_ids), set(league.test_ids)
    assert len(validation) >= 16 and len(test) >= 48
    assert not (train & validation or train & test or validation & test)
    assert train | validation | test == set(range(league.size))


@pytest.mark.parametrize("stage", ["final"])
def test_the_final_stage_refuses_to_start_before_the_selection(tmp_path, monkeypatch, capsys, stage):
    monkeypatch.setattr("sys.argv", ["tag_selection", "--stage", stage, "--out-dir", str(tmp_path)])
    with pytest.raises(SystemExit):
        tag_selection.main()
    assert "the selection is not finished" in capsys.readouterr().err
