"""Checkpoints, --resume and the step budget, through the agents' real command lines (one or two updates)."""

import json
import shutil

import pytest
import torch

from tests.agents.test_agents import check_run, run_agent, run_cli, tensorboard_scalars
from tests.agents.test_transformer_context import TINY_TRANSFORMER

PPO = [
    "--env-id", "fe/TagPO-v0", "--context", "none", "--num-envs", "2", "--num-steps", "10",
    "--max-episode-steps", "10", "--num-minibatches", "2", "--update-epochs", "1", "--hidden-size", "8",
    "--eval-episodes", "2", "--eval-every", "1",
]  # fmt: skip
DQN = [
    "--env-id", "fe/MsPacmanGoal-v0", "--obs-type", "ram", "--context", "none", "--learning-starts", "10",
    "--train-frequency", "1", "--gradient-steps", "1", "--batch-size", "8", "--buffer-size", "64",
    "--max-episode-steps", "10",
    "--hidden-size", "8", "--n-layers", "1", "--eval-episodes", "1",
]  # fmt: skip


def load(path):
    return torch.load(path, weights_only=True)


def assert_same_tensors(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for name in a:
        assert torch.equal(a[name], b[name]), name


def test_ppo_checkpoints_and_resumes_where_it_stopped(tmp_path):
    first, _ = run_agent(
        "ppo_continuous.py", tmp_path, [*PPO, "--total-timesteps", "20", "--save-model"], "first.json"
    )
    (run_dir,) = (tmp_path / "runs").iterdir()
    saved = load(run_dir / "checkpoint.pt")
    assert (saved["global_step"], saved["iteration"]) == (20, 1)
    assert_same_tensors(saved["state_dicts"]["agent"], load(run_dir / "ppo_continuous.cleanrl_model"))
    assert saved["state_dicts"]["agent"]["obs_rms.count"] > 20  # normalisation statistics travel along

    flags = [*PPO, "--total-timesteps", "40", "--save-model", "--resume", str(run_dir / "checkpoint.pt")]
    second, _ = run_agent("ppo_continuous.py", tmp_path, flags, "second.json")
    assert second["global_step"] == 40
    assert second["resumed_from"]["global_step"] == 20
    # The whole run's wall time: the first process's, up to its checkpoint, plus the second's.
    assert saved["wall_time_s"] > 0
    assert second["wall_time_s"] == pytest.approx(saved["wall_time_s"] + second["process_wall_time_s"])
    assert first["wall_time_s"] == first["process_wall_time_s"]
    # Evaluation time is part of the wall time, kept apart, and accumulates across the processes too.
    assert 0 < saved["eval_wall_time_s"] < saved["wall_time_s"]
    assert saved["eval_wall_time_s"] < second["eval_wall_time_s"] < second["wall_time_s"]
    assert second["train_sps"] > second["sps"] > 0
    n = len(first["episodes"]["global_step"])
    assert {k: v[:n] for k, v in second["episodes"].items()} == first["episodes"]  # the whole run's log
    assert second["episodes"]["global_step"][n:] and min(second["episodes"]["global_step"][n:]) > 20
    assert [h["global_step"] for h in second["eval_history"]] == [20, 40]
    assert second["eval_history"][0] == first["eval_history"][0]
    # One TensorBoard run (the same folder) holds both parts, each update logged once.
    (same_dir,) = (tmp_path / "runs").iterdir()
    assert same_dir == run_dir
    scalars = tensorboard_scalars(run_dir)
    assert [step for step, _ in scalars["losses/value_loss"]] == [20, 40]
    assert {step for step, _ in scalars["charts/episodic_return"]} == {20, 40}
    resumed = load(run_dir / "checkpoint.pt")
    assert resumed["global_step"] == 40
    # Normalisation statistics go on from the saved ones: 2 x 10 steps more (the replay counts nothing twice).
    agent_20, agent_40 = saved["state_dicts"]["agent"], resumed["state_dicts"]["agent"]
    assert agent_40["obs_rms.count"] - agent_20["obs_rms.count"] == pytest.approx(20)
    # One update of two minibatches (lr at most 3e-4) from the saved weights, not from a fresh network.
    for name in ("actor_mean.head.weight", "critic.body.0.weight"):
        assert 0 < (agent_40[name] - agent_20[name]).abs().max().item() < 3e-3, name


@pytest.mark.parametrize("context", ["none", "transformer"])
def test_ppo_resumed_run_is_the_run_that_was_never_stopped(tmp_path, context):
    # 15-step episodes: the checkpoint after the first update (20 steps) is mid-episode. No learning-rate
    # annealing: its schedule depends on --total-timesteps, which the parts differ in.
    flags = [*PPO, "--context", context, "--max-episode-steps", "15", "--no-anneal-lr", "--eval-every", "0"]
    script = "ppo_continuous.py"
    if context == "transformer":  # its own file, whose only context it is
        i = flags.index("none")  # PPO's own --context none goes; --context transformer stays
        flags = [*flags[: i - 1], *flags[i + 1 :], "--n-example-points", "20", *TINY_TRANSFORMER]
        script = "ppo_transformer.py"
    flags += ["--save-model"]
    whole, _ = run_agent(script, tmp_path / "whole", [*flags, "--total-timesteps", "60"])
    run_agent(script, tmp_path / "cut", [*flags, "--total-timesteps", "20"], "first.json")
    (run_dir,) = (tmp_path / "cut" / "runs").iterdir()
    resume = ["--total-timesteps", "60", "--resume", str(run_dir / "checkpoint.pt")]
    second, _ = run_agent(script, tmp_path / "cut", [*flags, *resume], "second.json")
    assert second["resumed_from"]["global_step"] == 20
    assert second["episodes"] == whole["episodes"] and second["eval"] == whole["eval"]
    (whole_dir,) = (tmp_path / "whole" / "runs").iterdir()
    ends = load(whole_dir / "checkpoint.pt"), load(run_dir / "checkpoint.pt")
    for name in ("agent", "return_rms"):
        assert_same_tensors(*(end["state_dicts"][name] for end in ends))


@pytest.mark.parametrize(("context", "exploration"), [("none", "epsilon"), ("transformer", "boltzmann")])
def test_dqn_resumed_run_is_the_run_that_was_never_stopped(tmp_path, context, exploration):
    # Exploration that does not depend on --total-timesteps, which the parts differ in: Boltzmann, or a
    # constant epsilon, whose random actions after the resume come from the action space's random stream.
    flags = [*DQN, "--exploration", exploration, "--start-e", "0.5", "--end-e", "0.5"]
    flags += ["--eval-every", "0", "--save-model"]
    if context == "transformer":  # the current episodes' example sets come back with the replay
        flags += ["--env-id", "fe/MsPacmanGoal-v1", "--context", "transformer", "--n-example-points", "16"]
        flags += ["--relabel-goals", "4", *TINY_TRANSFORMER]
    whole, _ = run_agent("dqn.py", tmp_path / "whole", [*flags, "--total-timesteps", "42"])
    # Stopped at 25: mid-episode (10-step episodes), 15 one-step training cycles done.
    first, _ = run_agent("dqn.py", tmp_path / "cut", [*flags, "--total-timesteps", "25"], "first.json")
    (run_dir,) = (tmp_path / "cut" / "runs").iterdir()
    saved = load(run_dir / "checkpoint.pt")
    assert (saved["global_step"], saved["iteration"]) == (25, 25)
    assert saved["state_dicts"]["actions"]["actions"].shape == (25, 1)
    assert_same_tensors(saved["state_dicts"]["q_network"], load(run_dir / "dqn.cleanrl_model"))

    resume = ["--total-timesteps", "42", "--resume", str(run_dir / "checkpoint.pt")]
    second, _ = run_agent("dqn.py", tmp_path / "cut", [*flags, *resume], "second.json")
    assert second["resumed_from"]["global_step"] == 25
    assert second["episodes"] == whole["episodes"]  # the same episodes, the interrupted one included
    assert second["eval"] == whole["eval"]
    (whole_dir,) = (tmp_path / "whole" / "runs").iterdir()
    ends = load(whole_dir / "checkpoint.pt"), load(run_dir / "checkpoint.pt")
    for name in ("q_network", "target_network"):
        assert_same_tensors(*(end["state_dicts"][name] for end in ends))
    adam = [[s["exp_avg"] for s in end["state_dicts"]["optimizer"]["state"].values()] for end in ends]
    assert all(torch.equal(a, b) for a, b in zip(*adam, strict=True))
    actions = [end["state_dicts"]["actions"]["actions"] for end in ends]
    assert len(torch.unique(actions[1][25:])) > 2  # explored after the resume, not one greedy action
    assert torch.equal(*actions)


def test_dqn_resumes_a_checkpoint_without_actions_with_new_episodes(tmp_path):
    # Checkpoints written before the action history: the networks and optimiser go on, the envs start new
    # episodes and the replay buffer refills for --learning-starts steps before learning.
    flags = [*DQN, "--total-timesteps", "30", "--eval-every", "20", "--checkpoint-every", "20"]
    first, _ = run_agent("dqn.py", tmp_path, [*flags, "--save-model"], "first.json")
    (run_dir,) = (tmp_path / "runs").iterdir()
    saved = load(run_dir / "checkpoint.pt")
    assert (saved["global_step"], saved["iteration"]) == (30, 30)  # the end overwrote step 20's
    del saved["state_dicts"]["actions"]
    torch.save(saved, run_dir / "checkpoint.pt")
    shutil.copytree(tmp_path, tmp_path.parent / "direct")

    # Resumed at 30, the buffer refills until 40 (learning-starts 10); steps 41 and 42 are one-step
    # training cycles, each ending with a soft target update (tau 0.05) from the saved target network.
    flags = [*DQN, "--total-timesteps", "42", "--eval-every", "0", "--save-model"]
    second, _ = run_agent("dqn.py", tmp_path, [*flags, "--resume", str(run_dir / "checkpoint.pt")], "2.json")
    assert second["global_step"] == 42 and second["resumed_from"]["global_step"] == 30
    assert [h["global_step"] for h in second["eval_history"]] == [20, 30, 42]
    resumed = load(run_dir / "checkpoint.pt")
    assert resumed["global_step"] == 42
    assert resumed["state_dicts"]["actions"]["actions"].shape == (12, 1)  # from here on, recorded
    for name, before in saved["state_dicts"]["target_network"].items():
        after = resumed["state_dicts"]["target_network"][name]
        online = saved["state_dicts"]["q_network"][name]
        assert 0 < (after - before).abs().max() <= 0.1 * (online - before).abs().max() + 1e-3, name
    adam = [s["step"].item() for s in saved["state_dicts"]["optimizer"]["state"].values()]
    assert [s["step"].item() for s in resumed["state_dicts"]["optimizer"]["state"].values()] == [
        n + 2 for n in adam
    ]
    # Two Adam steps (lr 5e-4) from the saved weights: moved, but by far less than a fresh network differs.
    for name, before in saved["state_dicts"]["q_network"].items():
        change = (resumed["state_dicts"]["q_network"][name] - before).abs().max().item()
        assert 0 < change < 5e-3, (name, change)

    # From here on the run is exact again: resumed at 42 and run to 50, it is the run resumed at 30 and
    # run to 50 at once (the history replays from that resume's new episodes).
    again = [*DQN, "--total-timesteps", "50", "--eval-every", "0", "--save-model", "--resume"]
    again.append(str(run_dir / "checkpoint.pt"))
    third, _ = run_agent("dqn.py", tmp_path, again, "3.json")
    direct = tmp_path.parent / "direct"
    (direct_dir,) = (direct / "runs").iterdir()
    at_once = [*again[:-1], str(direct_dir / "checkpoint.pt")]
    fourth, _ = run_agent("dqn.py", direct, at_once, "4.json")
    assert third["episodes"] == fourth["episodes"] and third["eval"] == fourth["eval"]
    ends = load(run_dir / "checkpoint.pt"), load(direct_dir / "checkpoint.pt")
    assert_same_tensors(*(end["state_dicts"]["q_network"] for end in ends))


@pytest.mark.parametrize(
    ("script", "flags", "message"),
    [
        ("ppo_continuous.py", [*PPO, "--total-timesteps", "10"],
         "--total-timesteps 10 is smaller than one update (2 envs x 10 steps) = 20 env steps"),
        ("dqn.py", [*DQN, "--total-timesteps", "10"],
         "--total-timesteps 10 (10 env steps) is not larger than --learning-starts 10"),
    ],
)  # fmt: skip
def test_a_budget_that_cannot_train_is_an_error(tmp_path, script, flags, message):
    done = run_cli(script, tmp_path, flags)
    assert done.returncode != 0
    assert message in done.stderr
    assert not (tmp_path / "runs").exists()  # rejected before any run folder is started


def test_ppo_budget_off_the_batch_rounds_down_and_says_so(tmp_path):
    done = run_cli("ppo_continuous.py", tmp_path, [*PPO, "--total-timesteps", "25"])
    assert done.returncode == 0, done.stderr[-4000:]
    assert "running 1 x update (2 envs x 10 steps) = 20 env steps" in done.stdout
    (run_dir,) = (tmp_path / "runs").iterdir()
    scalars = {tag: [v for _, v in pairs] for tag, pairs in tensorboard_scalars(run_dir).items()}
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    check_run(summary, scalars, {"train", "test"}, steps=20)  # the summary has the steps really run
