"""--context transformer: the context network's shapes, gradients from the PPO loss into it, a CLI run."""

import numpy as np
import pytest
import torch
import tyro

from fe_envs import rl
from tests.agents.test_agents import PPO_TINY, agent_module, check_run, run_agent

TINY_TRANSFORMER = ["--transformer-d-model", "16", "--transformer-heads", "2", "--transformer-layers", "1"]


def small_net(context_dim: int = 6) -> rl.ExampleSetTransformer:
    torch.manual_seed(0)
    return rl.ExampleSetTransformer(2, 5, context_dim, d_model=16, n_heads=2, n_layers=1, dim_feedforward=32)


def test_context_shapes_and_set_invariance():
    net = small_net()
    x, y = torch.randn(3, 20, 2), torch.rand(3, 20, 5)
    context = net(x, y)
    assert context.shape == (3, 6)
    order = torch.randperm(20, generator=torch.Generator().manual_seed(1))
    torch.testing.assert_close(net(x[:, order], y[:, order]), context)  # a set: no positional encoding
    assert not torch.allclose(context[0], context[1])
    with pytest.raises(ValueError, match=r"expected ex_x \(f, e, 2\) and ex_y \(f, e, 5\)"):
        net(x, y[..., :4])


def test_episode_contexts_hand_each_step_its_episodes_context():
    net, episodes = small_net(), rl.EpisodeContexts(2, torch.device("cpu"))
    rng = np.random.default_rng(0)
    infos = [
        {"function_data": {"x": rng.uniform(-1, 1, (10, 2)), "y": rng.uniform(0, 1, (10, 5))}}
        for _ in range(3)
    ]
    episodes.start(0, infos[0])
    episodes.start(1, infos[1])
    episodes.start(0, infos[2])  # slot 0's next episode
    rows = torch.tensor([2, 1, 2, 0])
    expected = rl.contexts_of_infos(net, [infos[2], infos[1], infos[2], infos[0]], "cpu")
    torch.testing.assert_close(episodes.contexts(net, rows), expected)
    episodes.keep_current()  # a new rollout keeps the running episodes only
    torch.testing.assert_close(episodes.contexts(net, torch.tensor([0, 1])), expected[:2])
    with pytest.raises(ValueError, match="function_data"):
        episodes.start(0, {"task": 1})


def test_ppo_loss_reaches_the_transformer():
    ppo = agent_module("ppo_transformer")
    args = tyro.cli(ppo.Args, args=["--context-skip", "--hidden-size", "8"])
    net = small_net(args.transformer_context_dim)
    agent = ppo.Agent(2, args.transformer_context_dim, 5, args, net)
    assert any(p is net.head.weight for p in agent.parameters())  # the optimizer gets it
    episodes = rl.EpisodeContexts(2, torch.device("cpu"))
    rng = np.random.default_rng(0)
    for slot in range(2):
        episodes.start(
            slot, {"function_data": {"x": rng.uniform(-1, 1, (10, 2)), "y": rng.uniform(0, 1, (10, 5))}}
        )
    obs, rows = torch.randn(6, 2), torch.tensor([0, 1, 0, 1, 1, 0])
    x = agent.inputs(obs, episodes.contexts(agent.context_net, rows))
    _, logprob, _, value = agent.get_action_and_value(x, torch.randn(6, 5))
    (-(logprob * torch.randn(6)).mean() + (value**2).mean()).backward()
    for name, parameter in net.named_parameters():
        assert parameter.grad is not None and parameter.grad.abs().sum() > 0, name


def assert_training_moved_the_transformer(script: str, tmp_path, flags: list[str]) -> None:
    """The same seed without learning (lr 0) keeps the initial weights: the run saved in
    ``tmp_path / "trained"`` has moved some of its transformer's."""
    run_agent(script, tmp_path / "frozen", [*flags, "--learning-rate", "0"])
    trained, frozen = (
        torch.load(next((tmp_path / d / "runs").glob("*/*.cleanrl_model"))) for d in ("trained", "frozen")
    )
    keys = [k for k in trained if k.startswith("context_net.")]
    assert keys
    assert any(not torch.equal(trained[k], frozen[k]) for k in keys)


def test_ppo_transformer_cli_logs_a_return_and_trains_the_transformer(tmp_path):
    flags = [
        "--env-id",
        "fe/TagPO-v0",
        "--context",
        "transformer",
        "--n-example-points",
        "20",
        "--context-skip",
    ]
    flags += [*PPO_TINY, *TINY_TRANSFORMER, "--save-model", "--seed", "2"]
    summary, scalars = run_agent("ppo_transformer.py", tmp_path / "trained", flags)
    check_run(summary, scalars, {"train", "test"}, steps=40)
    assert summary["args"]["context"] == "transformer"
    assert {"reference/region", "return/runner_1"} <= set(summary["eval"]["test"])
    assert_training_moved_the_transformer("ppo_transformer.py", tmp_path, flags)


def test_transformer_context_needs_an_evaluation_with_examples(tmp_path):
    from tests.agents.test_agents import run_cli

    done = run_cli("ppo_transformer.py", tmp_path, ["--env-id", "fe/PendulumHiP-v0", *PPO_TINY])
    assert done.returncode != 0 and "only tag's evaluation" in done.stderr
    # and ppo_continuous.py points at the file that has it
    done = run_cli("ppo_continuous.py", tmp_path, ["--env-id", "fe/TagPO-v0", "--context", "transformer"])
    assert done.returncode != 0 and "agents/ppo_transformer.py" in done.stderr


def test_ppo_transformer_run_resumes(tmp_path):  # with episode minibatches, the benchmark's setting
    flags = ["--env-id", "fe/TagPO-v0", "--context", "transformer", "--n-example-points", "20"]
    flags += ["--episode-minibatches"]
    flags += [*PPO_TINY, *TINY_TRANSFORMER, "--save-model", "--checkpoint-every", "1"]
    half = [*flags, "--total-timesteps", "20"]  # the later --total-timesteps wins (tyro)
    run_agent("ppo_transformer.py", tmp_path, half, summary="first.json")
    (checkpoint,) = (tmp_path / "runs").glob("*/checkpoint.pt")
    summary, scalars = run_agent(
        "ppo_transformer.py", tmp_path, [*flags, "--resume", str(checkpoint)], "second.json"
    )
    check_run(summary, scalars, {"train", "test"}, steps=40)
    assert summary["resumed_from"]["global_step"] == 20


DQN_TRANSFORMER = [
    "--env-id", "fe/MsPacmanGoal-v1", "--obs-type", "ram", "--context", "transformer", "--head", "psi",
    "--n-example-points", "16", "--relabel-goals", "4", *TINY_TRANSFORMER,
]  # fmt: skip


def test_dqn_transformer_cli_trains_the_transformer_on_relabelled_goals(tmp_path):
    from tests.agents.test_agents import DQN_TINY

    flags = [*DQN_TRANSFORMER, *DQN_TINY, "--save-model"]
    summary, scalars = run_agent("dqn.py", tmp_path / "trained", flags)
    check_run(summary, scalars, {"train", "test"}, steps=30)
    assert summary["args"]["context"] == "transformer"
    assert_training_moved_the_transformer("dqn.py", tmp_path, flags)


def test_dqn_transformer_needs_relabelled_goals(tmp_path):
    from tests.agents.test_agents import DQN_TINY, run_cli

    done = run_cli("dqn.py", tmp_path, [*DQN_TRANSFORMER, *DQN_TINY, "--relabel-goals", "0"])
    assert done.returncode != 0
    assert "--context transformer trains the transformer on relabelled goals' example sets" in done.stderr


def test_episode_minibatches_deal_whole_episodes():
    # two slots over 6 steps; slot 0 starts new episodes at steps 2 and 5, slot 1 at step 3
    first = np.zeros((6, 2))
    first[2, 0] = first[5, 0] = first[3, 1] = 1
    episodes = rl.step_episodes(first)
    assert episodes.reshape(6, 2)[:, 0].tolist() == [0, 0, 2, 2, 2, 4]
    assert episodes.reshape(6, 2)[:, 1].tolist() == [1, 1, 1, 3, 3, 3]
    minibatches = rl.episode_minibatches(episodes, 2, np.random.default_rng(0))
    assert len(minibatches) == 2
    assert sorted(np.concatenate(minibatches).tolist()) == list(range(12))  # each step once
    for mb in minibatches:  # an episode is wholly in a minibatch or not at all
        for episode in np.unique(episodes[mb]):
            assert set(np.flatnonzero(episodes == episode)) <= set(mb.tolist())
    assert len(rl.episode_minibatches(episodes, 10, np.random.default_rng(0))) == 5  # 5 episodes
    with pytest.raises(ValueError, match="n_minibatches >= 1"):
        rl.episode_minibatches(episodes, 0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="1-D integer"):
        rl.episode_minibatches(episodes.astype(float), 2, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"\(T, N\)"):
        rl.step_episodes(first.reshape(-1))
