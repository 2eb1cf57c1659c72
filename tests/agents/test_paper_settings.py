"""The tag benchmark runs PPO with the paper's settings: a constant learning rate, an unclipped value loss."""

import tyro

from benchmarks.tag import TAG_AGENT
from tests.agents.test_agents import agent_module


def ppo_args(flags: list[str]):
    return tyro.cli(agent_module("ppo_continuous").Args, args=flags)


def test_tag_benchmark_passes_the_papers_ppo_settings():
    args = ppo_args(TAG_AGENT[1:])  # the agent's flags, without the script's path
    assert args.anneal_lr is False and args.clip_vloss is False
    assert (args.learning_rate, args.gamma, args.vf_coef) == (1e-4, 0.9, 0.25)


def test_cleanrl_defaults_stay_without_the_flags():
    args = ppo_args([])
    assert args.anneal_lr is True and args.clip_vloss is True
