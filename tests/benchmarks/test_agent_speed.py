"""benchmarks.agent_speed's rows: the old agent comes from git, and every row is a command a user types."""

import pytest

from benchmarks import agent_speed


def test_the_before_row_runs_the_agent_as_it_was_at_a_revision(tmp_path):
    path = agent_speed.agent_at("c2d18eeaea03f5d673d0d43ad6cc5c05fc89b01e", str(tmp_path))
    old = open(path).read()
    assert "class RunningMeanStd(nn.Module)" in old  # before it moved to fe_envs.rl.normalization
    assert "rl.RunningMeanStd" not in old
    cmd = agent_speed.command("ours_before", 4096, str(tmp_path), path)
    assert cmd[1] == path and cmd[cmd.index("--total-timesteps") + 1] == "4096"
    assert agent_speed.command("ours", 4096, str(tmp_path))[1] == "agents/ppo_continuous.py"


def test_an_unknown_revision_is_refused_with_gits_reason(tmp_path):
    with pytest.raises(SystemExit, match="--before no-such-rev: git cannot show"):
        agent_speed.agent_at("no-such-rev", str(tmp_path))
