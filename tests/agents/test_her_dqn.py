"""DQN + HER (agents/her_dqn.py, the baseline that sees the goal) through its command line, tiny runs."""

import io
import pickle

import numpy as np
import pytest
import torch
import tyro

from tests.agents.test_agents import agent_module, check_run, run_agent, run_cli, tensorboard_scalars

# 5-step episodes; cycles of 10 steps with 2 gradient steps, learning from step 100.
TINY = [
    "--env-id", "fe/MsPacmanGoal-v1", "--obs-type", "ram", "--max-episode-steps", "5",
    "--learning-starts", "100", "--train-frequency", "10", "--gradient-steps", "2", "--batch-size", "16",
    "--buffer-size", "500", "--target-update-interval", "10", "--net-arch", "16", "--eval-episodes", "2",
]  # fmt: skip
# The flags benchmarks/_agent_runs.py adds to every run.
BENCHMARK = ["--seed", "1", "--torch-threads", "1"]


def her_module():
    return agent_module("her_dqn")


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """One run of 300 steps, checkpointing at the end: (summary, scalars)."""
    tmp_path = tmp_path_factory.mktemp("her")
    flags = [*TINY, *BENCHMARK, "--total-timesteps", "300", "--eval-every", "150", "--save-model"]
    return run_agent("her_dqn.py", tmp_path, flags)


def test_cli_writes_the_summary_the_benchmark_reads(uninterrupted):
    summary, scalars = uninterrupted
    check_run(summary, scalars, {"train", "test"}, steps=300)
    assert summary["args"]["context"] == "goal"  # labelled as seeing the goal
    assert [h["global_step"] for h in summary["eval_history"]] == [150, 300]
    for split, n_goals in (("train", 108), ("test", 36)):
        metrics = summary["eval"][split]
        assert {"success_rate", "final_distance", "return"} <= set(metrics)
        # Every goal once: the success rate is a whole number of goals.
        assert round(metrics["success_rate"] * n_goals, 6) == pytest.approx(
            round(metrics["success_rate"] * n_goals)
        )
        assert metrics["final_distance"] >= 0.0
        assert summary["eval_history"][-1][split] == metrics
    assert summary["sps"] > 0 and summary["wall_time_s"] > 0
    assert "charts/success" in scalars and "losses/td_loss" in scalars


def test_stopped_and_resumed_run_ends_where_the_uninterrupted_one_does(tmp_path, uninterrupted):
    whole, _ = uninterrupted
    flags = [*TINY, *BENCHMARK, "--eval-every", "150", "--save-model"]
    first, _ = run_agent("her_dqn.py", tmp_path, [*flags, "--total-timesteps", "200"], "first.json")
    (run_dir,) = (tmp_path / "runs").iterdir()
    checkpoint = run_dir / "checkpoint.pt"
    # Up to the stop the runs are the same (same seeds): the first evaluation and the episodes.
    assert first["eval_history"][0] == whole["eval_history"][0]
    n = len(first["episodes"]["return"])
    assert first["episodes"]["return"] == whole["episodes"]["return"][:n]

    resumed, _ = run_agent(
        "her_dqn.py", tmp_path, [*flags, "--total-timesteps", "300", "--resume", str(checkpoint)], "2.json"
    )
    assert resumed["global_step"] == whole["global_step"] == 300
    assert resumed["resumed_from"]["global_step"] == 200
    # The log goes on: the first part's evaluations (its final one at 200 too), then the new ones.
    assert [h["global_step"] for h in resumed["eval_history"]] == [150, 200, 300]
    assert resumed["eval_history"][:2] == first["eval_history"]
    assert set(resumed["eval"]) == {"train", "test"}
    # The buffer travelled: the first 200 transitions and the 100 new ones.
    state = torch.load(checkpoint, weights_only=True)
    assert state["global_step"] == 300
    buffer = pickle.loads(state["state_dicts"]["sb3"]["replay_buffer"].numpy().tobytes())
    assert buffer.size() == 300


def test_resume_without_the_buffer_refills_it_first(tmp_path):
    flags = [*TINY, "--eval-every", "0", "--save-model", "--no-save-replay-buffer"]
    run_agent("her_dqn.py", tmp_path, [*flags, "--total-timesteps", "150"], "first.json")
    (checkpoint,) = (tmp_path / "runs").glob("*/checkpoint.pt")
    assert "replay_buffer" not in torch.load(checkpoint, weights_only=True)["state_dicts"]["sb3"]
    resumed, _ = run_agent(
        "her_dqn.py", tmp_path, [*flags, "--total-timesteps", "400", "--resume", str(checkpoint)], "2.json"
    )
    assert resumed["global_step"] == 400
    # The loss is logged every 100 steps before the end once there is one. Resumed at 150, the buffer
    # refills until 250 (learning-starts 100): no gradient step before 260, so none at 200 (with the
    # buffer: from 160 on).
    losses = tensorboard_scalars(checkpoint.parent)["losses/td_loss"]
    assert [step for step, _ in losses] == [300]


def test_a_non_goal_env_is_refused(tmp_path):
    done = run_cli("her_dqn.py", tmp_path, ["--env-id", "fe/PendulumHiP-v0", "--total-timesteps", "300"])
    assert done.returncode != 0
    assert "needs a goal env" in done.stderr and "fe/PendulumHiP-v0" in done.stderr


def test_boltzmann_exploration_samples_the_softmax_of_q():
    her = her_module()
    args = tyro.cli(her.Args, args=[*TINY, "--exploration", "boltzmann", "--temperature", "0.2"])
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([her.make_env(args.env_id, args, {"goal_set": "train"})])
    model = her.new_model(args, venv, torch.device("cpu"))
    assert isinstance(model, her.BoltzmannDQN) and model.temperature == 0.2
    obs = venv.reset()
    batch = {key: np.repeat(value, 4000, axis=0) for key, value in obs.items()}
    with torch.no_grad():
        q = model.q_net(model.policy.obs_to_tensor(obs)[0])[0]
    expected = torch.softmax(q / 0.2, 0).numpy()
    assert expected.max() < 0.9, f"the test needs Q-values that are not one-hot at this temperature: {q}"
    actions, _ = model.predict(batch)
    frequencies = np.bincount(actions, minlength=len(expected)) / len(actions)
    np.testing.assert_allclose(frequencies, expected, atol=0.03)
    greedy, _ = model.predict(batch, deterministic=True)
    assert (greedy == int(q.argmax())).all()
    # The checkpoint's model is the same class, with its temperature.
    file = io.BytesIO()
    model.save(file)
    file.seek(0)
    assert her.BoltzmannDQN.load(file, env=venv).temperature == 0.2


def test_the_boltzmann_target_is_the_expectation_under_the_online_policy():
    her = her_module()
    flags = [*TINY, "--target", "boltzmann", "--temperature", "0.5", "--learning-starts", "60"]
    args = tyro.cli(her.Args, args=flags)
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([her.make_env(args.env_id, args, {"goal_set": "train"})])
    model = her.new_model(args, venv, torch.device("cpu"))
    assert isinstance(model, her.BoltzmannDQN) and model.boltzmann_target
    assert not model.boltzmann_exploration  # epsilon-greedy, as asked
    model.learn(80)  # fills the buffer past learning-starts
    torch.manual_seed(0)
    state = {k: v.clone() for k, v in model.q_net.state_dict().items()}
    batch = model.replay_buffer.sample(16)
    # The loss the subclass minimises, written out from its definition.
    with torch.no_grad():
        pi = torch.softmax(model.q_net(batch.next_observations) / 0.5, dim=1)
        value = (pi * model.q_net_target(batch.next_observations)).sum(1, keepdim=True)
        target = batch.rewards + (1 - batch.dones) * model.gamma * value
        max_target = (
            batch.rewards
            + (1 - batch.dones)
            * model.gamma
            * model.q_net_target(batch.next_observations).max(1, keepdim=True).values
        )
    assert not torch.allclose(target, max_target)  # the two targets differ on this batch
    model.replay_buffer.sample = lambda *_, **__: batch  # the same batch for the step under test
    model.train(gradient_steps=1, batch_size=16)
    expected = torch.nn.functional.smooth_l1_loss(
        torch.func.functional_call(model.q_net, state, (batch.observations,)).gather(1, batch.actions.long()),
        target,
    )
    assert model.logger.name_to_value["train/loss"] == pytest.approx(expected.item(), rel=1e-5)
