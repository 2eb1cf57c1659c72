"""--context-bottleneck: the context tail through one learned linear layer, shared by actor and critic."""

import pytest
import torch
import tyro

from tests.agents.test_agents import agent_module, run_agent, run_cli
from tests.agents.test_context_noise import PPO


def test_only_the_tail_is_projected_and_the_loss_trains_the_projection():
    ppo = agent_module("ppo_continuous")
    args = tyro.cli(ppo.Args, args=["--context", "fe", "--context-skip", "--context-bottleneck", "2"])
    torch.manual_seed(0)
    agent = ppo.Agent(6, 4, 3, args)  # observation of 6 entries, the last 4 the context
    obs = torch.randn(5, 6)
    x = agent.inputs(obs, None)
    assert x.shape == (5, 4)  # 2 own entries, then 2 features of the context
    torch.testing.assert_close(x[:, :2], obs[:, :2])
    torch.testing.assert_close(x[:, 2:], agent.context_proj(obs[:, 2:]))
    assert agent.critic.body[0].in_features == 4 and agent.actor_mean.skip_dim == 2
    _, logprob, _, value = agent.get_action_and_value(x, torch.randn(5, 3))
    (-(logprob * torch.randn(5)).mean() + (value**2).mean()).backward()
    assert agent.context_proj.weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="needs a context at the observation's tail"):
        ppo.Agent(6, 0, 3, args)


@pytest.mark.parametrize("context", ["none", "transformer"])
def test_the_agent_refuses_a_bottleneck_without_a_context_in_the_observation(tmp_path, context):
    done = run_cli("ppo_continuous.py", tmp_path, [*PPO, "--context", context, "--context-bottleneck", "4"])
    assert done.returncode != 0 and "--context-bottleneck needs a context" in done.stderr


def test_a_run_with_a_bottleneck_saves_the_projection(tmp_path):
    flags = [*PPO, "--context", "fe", "--context-bottleneck", "3", "--save-model", "--total-timesteps", "40"]
    summary, _ = run_agent("ppo_continuous.py", tmp_path, flags)
    assert summary["global_step"] == 40 and summary["args"]["context_bottleneck"] == 3
    (model,) = (tmp_path / "runs").glob("*/*.cleanrl_model")
    weight = torch.load(model, weights_only=True)["context_proj.weight"]
    assert weight.shape[0] == 3 and weight.shape[1] > 3  # the tag encoder's coefficients, to 3 features
