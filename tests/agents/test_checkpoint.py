"""fe_envs.rl.checkpoint: the budget arithmetic; checkpoints that restore exactly, atomically, safely."""

import os

import numpy as np
import pytest
import torch

from fe_envs import rl

ARGS = {"seed": 1, "learning_rate": 3e-4, "total_timesteps": 40, "eval_every": 1, "resume": None}


def test_plan_iterations_exact_budget_runs_silently(capsys):
    assert rl.plan_iterations(40, 20, "update") == 2
    assert capsys.readouterr().out == ""


def test_plan_iterations_rounds_down_with_a_notice(capsys):
    assert rl.plan_iterations(20_000, 2048, "update (1 envs x 2048 steps)") == 9
    out = capsys.readouterr().out
    assert "--total-timesteps 20000 is not a multiple" in out
    assert "18432 env steps" in out


def test_plan_iterations_rejects_a_budget_below_one_iteration():
    with pytest.raises(ValueError, match="--total-timesteps 10 is smaller than one update = 2048 env steps"):
        rl.plan_iterations(10, 2048, "update")


def test_plan_iterations_rejects_a_resume_with_nothing_left():
    assert rl.plan_iterations(60, 20, "update", done=2) == 3
    with pytest.raises(ValueError, match="checkpoint has done 2 .*give at least 60"):
        rl.plan_iterations(40, 20, "update", done=2)


def trained(seed: int) -> tuple[torch.nn.Module, torch.optim.Optimizer]:
    """A small network and an Adam optimiser with one step taken, so that its moments are non-zero."""
    torch.manual_seed(seed)
    model = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Tanh(), torch.nn.Linear(4, 1))
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    model(torch.randn(5, 3)).pow(2).mean().backward()
    optimizer.step()
    return model, optimizer


def save(path, model, optimizer, rng, log=None) -> None:
    rl.save_checkpoint(
        path, args=ARGS, run_name="run", global_step=40, iteration=2,
        objects={"model": model, "optimizer": optimizer}, rng=rng, log=log or rl.RunLog(),
    )  # fmt: skip


def test_restore_gives_the_saved_weights_optimiser_and_random_streams(tmp_path):
    model, optimizer = trained(seed=0)
    rng = np.random.default_rng(7)
    rng.random(3)
    log = rl.RunLog({"global_step": [20], "return": [-1.5], "length": [10]}, [{"global_step": 20}])
    path = tmp_path / "checkpoint.pt"
    save(path, model, optimizer, rng, log)
    expected_numpy, expected_torch = rng.random(4), torch.rand(4)  # what the saved run would draw next

    other_model, other_optimizer = trained(seed=1)  # different weights and moments
    other_rng = np.random.default_rng(99)
    state = rl.load_checkpoint(path, ARGS)
    restored_log = rl.restore(state, {"model": other_model, "optimizer": other_optimizer}, other_rng)

    assert (state["global_step"], state["iteration"], state["run_name"]) == (40, 2, "run")
    for name, tensor in model.state_dict().items():
        assert torch.equal(other_model.state_dict()[name], tensor), name
    saved_moments, restored_moments = optimizer.state_dict()["state"], other_optimizer.state_dict()["state"]
    for i, moments in saved_moments.items():
        for key, value in moments.items():
            assert torch.equal(restored_moments[i][key], value), (i, key)
    np.testing.assert_array_equal(other_rng.random(4), expected_numpy)
    assert torch.equal(torch.rand(4), expected_torch)
    assert restored_log == log


def test_resume_accepts_a_new_budget_but_not_new_hyperparameters(tmp_path):
    path = tmp_path / "checkpoint.pt"
    save(path, *trained(seed=0), np.random.default_rng(0))
    rl.load_checkpoint(path, {**ARGS, "total_timesteps": 80, "eval_every": 5, "resume": str(path)})
    with pytest.raises(ValueError, match=r"--learning-rate 0.0003 \(checkpoint\) vs 0.1 \(now\)"):
        rl.load_checkpoint(path, {**ARGS, "learning_rate": 0.1})


def test_resume_of_a_checkpoint_older_than_a_new_argument_needs_that_argument_at_its_default(tmp_path):
    path = tmp_path / "checkpoint.pt"
    save(path, *trained(seed=0), np.random.default_rng(0))  # ARGS has no "loss": an older agent
    defaults = {"loss": "mse"}
    rl.load_checkpoint(path, {**ARGS, "loss": "mse"}, defaults=defaults)  # what the old code did
    with pytest.raises(ValueError, match=r"--loss None \(checkpoint\) vs 'huber' \(now\)"):
        rl.load_checkpoint(path, {**ARGS, "loss": "huber"}, defaults=defaults)
    with pytest.raises(ValueError, match="--loss None"):  # without the defaults nothing says so
        rl.load_checkpoint(path, {**ARGS, "loss": "mse"})


def test_load_refuses_what_is_not_a_checkpoint(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such file"):
        rl.load_checkpoint(tmp_path / "missing.pt", ARGS)
    plain = tmp_path / "model.cleanrl_model"
    torch.save(trained(seed=0)[0].state_dict(), plain)
    with pytest.raises(ValueError, match="expected a checkpoint"):
        rl.load_checkpoint(plain, ARGS)


class Payload:
    """An arbitrary class: unpickling it would run code of the file's choosing."""


def test_load_executes_no_pickled_code(tmp_path):
    path = tmp_path / "checkpoint.pt"
    torch.save({"format": rl.CHECKPOINT_FORMAT, "args": ARGS, "payload": Payload()}, path)
    with pytest.raises(Exception, match="Weights only load failed"):
        rl.load_checkpoint(path, ARGS)


def test_a_failed_save_leaves_the_previous_checkpoint_whole(tmp_path, monkeypatch):
    path = tmp_path / "checkpoint.pt"
    model, optimizer = trained(seed=0)
    save(path, model, optimizer, np.random.default_rng(0))
    before = path.read_bytes()

    def killed_midway(obj, f):
        with open(f, "wb") as out:
            out.write(b"half a checkpoint")
        raise KeyboardInterrupt

    monkeypatch.setattr(torch, "save", killed_midway)
    with pytest.raises(KeyboardInterrupt):
        save(path, model, optimizer, np.random.default_rng(0))
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["checkpoint.pt"]  # no temporary file left behind


def test_resume_seed_differs_from_the_run_seed_and_between_checkpoints():
    seeds = {rl.resume_seed(1, step) for step in (20, 40, 60)}
    assert len(seeds) == 3 and 1 not in seeds
    assert rl.resume_seed(1, 20) == rl.resume_seed(1, 20)


def test_action_history_survives_a_safe_checkpoint_and_replays_the_envs(tmp_path):
    import gymnasium as gym

    envs = gym.make_vec("CartPole-v1", num_envs=2, vectorization_mode="sync")
    envs.action_space.seed(3)
    history = rl.ActionHistory(envs.action_space, seed=7)
    obs, _ = envs.reset(seed=7)
    seen = []
    for _ in range(30):  # episodes end and autoreset on the way
        actions = envs.action_space.sample()
        obs, *_ = envs.step(actions)
        history.append(actions)
        seen.append(obs)
    path = tmp_path / "history.pt"
    torch.save({"history": history.state_dict()}, path)
    next_draws = np.stack([envs.action_space.sample() for _ in range(20)])

    replayed = gym.make_vec("CartPole-v1", num_envs=2, vectorization_mode="sync")
    restored = rl.ActionHistory(replayed.action_space, seed=0)
    restored.load_state_dict(torch.load(path, weights_only=True)["history"])
    assert (restored.seed, len(restored)) == (7, 30)
    steps = []
    last = restored.replay(replayed, lambda _o, _a, next_obs, *_: steps.append(next_obs))
    np.testing.assert_array_equal(np.stack(steps), np.stack(seen))
    np.testing.assert_array_equal(last, obs)
    # The random stream goes on (20 draws: one draw of 2 binary actions would match by chance 1 in 4).
    np.testing.assert_array_equal(np.stack([replayed.action_space.sample() for _ in range(20)]), next_draws)


def test_an_evaluation_prints_one_short_line_whatever_its_size():
    from fe_envs.rl.tracking import eval_line

    # Tag's evaluation: a return per runner and three references each, hundreds of numbers.
    result = {
        "train": {"return": -2.25, **{f"runner_{i}_return": -1.0 for i in range(121)}},
        "test": {"return": -2.5, "success_rate": 0.4, **{f"runner_{i}_return": -1.0 for i in range(24)}},
    }
    line = eval_line(result)
    assert line == (
        "train return -2.250; test return -2.500, success_rate 0.400 "
        "(148 metrics in TensorBoard and the summary)"
    )
