"""benchmarks._report's intervals over seeds x tasks, as the tag study reports them."""

import numpy as np

from benchmarks._report import intervals_markdown, per_task_scores, task_intervals


def summaries(offset: float, seeds: int, runners=(0, 1, 2, 9, 10), per_seed: float = 0.01) -> dict[int, dict]:
    """Per-runner final returns ``offset + runner / 10 + per_seed * seed`` for each seed."""
    return {
        seed: {
            "eval": {
                "test": {
                    "return": 0.0,
                    **{f"return/runner_{r}": offset + r / 10 + per_seed * seed for r in runners},
                }
            }
        }
        for seed in range(1, seeds + 1)
    }


def test_per_task_scores_orders_runners_numerically_and_refuses_mismatched_sets():
    scores = per_task_scores(summaries(0.0, 2), "test", "return/runner_")
    # runner_10 after runner_9 (a string sort would put it second)
    np.testing.assert_allclose(scores[0], [0.01, 0.11, 0.21, 0.91, 1.01])
    assert scores.shape == (2, 5)
    mixed = summaries(0.0, 2)
    mixed[2] = summaries(0.0, 2, runners=(0, 1, 2, 9, 11))[2]
    assert per_task_scores(mixed, "test", "return/runner_") is None


def test_task_intervals_pair_the_tasks_and_skip_variants_with_too_few_seeds():
    runs = {
        "better": summaries(1.0, 3, per_seed=0),
        "worse": summaries(0.0, 3, per_seed=0),
        "one_seed": summaries(5.0, 1),
    }
    out = task_intervals(runs, ["test"], "return/runner_", [("better", "worse"), ("one_seed", "worse")])
    assert set(out["iqm"]) == {"better", "worse"}
    [row] = out["paired"]
    assert (row["x"], row["y"], row["split"]) == ("better", "worse", "test")
    # Every run of every task is exactly 1.0 higher: the paired interval collapses onto it, while each
    # variant's own interval spans its tasks' spread.
    assert (
        abs(row["difference"] - 1.0) < 1e-9 and abs(row["low"] - 1.0) < 1e-9 and abs(row["high"] - 1.0) < 1e-9
    )
    assert row["fraction_better"] == 1.0 and row["probability_of_improvement"]["probability"] == 1.0
    better = out["iqm"]["better"]["test"]
    assert better["low"] < better["iqm"] < better["high"]
    table = intervals_markdown(out, {"better": "B"}, ["test"], tasks="runners")
    assert "| B |" in table and "runners better" in table and "+1.00 [+1.00, +1.00]" in table
