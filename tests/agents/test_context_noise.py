"""--context-noise: each training episode's context shifted by its own draw, the same on every replay."""

import pytest
import torch

from fe_envs.rl.learned_context import ContextNoise
from tests.agents.test_agents import run_agent, run_cli


def noise(sigma=0.5, seed=3, n_envs=3, obs_dim=6, ctx_dim=4):
    return ContextNoise(n_envs, obs_dim, ctx_dim, sigma, seed, torch.device("cpu"))


def test_the_shift_touches_only_the_context_and_stays_for_the_episode():
    shift = noise()
    obs = torch.zeros(3, 6)
    first = shift(obs)
    assert torch.equal(first[:, :2], obs[:, :2])  # the env's own observation is left alone
    assert (first[:, 2:] != 0).all()
    assert torch.equal(shift(obs), first)  # the same shift at every step of the episode
    assert torch.equal(shift(obs[1:2], [1]), first[1:2])
    shift.start([1])
    second = shift(obs)
    assert torch.equal(second[[0, 2]], first[[0, 2]])  # only slot 1 began a new episode
    assert not torch.equal(second[1], first[1])


def test_shifts_depend_on_the_seed_slot_and_episode_only():
    a, b = noise(), noise()
    for _ in range(3):
        a.start([0])
        b.start([0])
    assert torch.equal(a.shift, b.shift)
    assert not torch.equal(noise(seed=4).shift, noise(seed=3).shift)
    draws = noise(sigma=2.0, n_envs=200, obs_dim=50, ctx_dim=50).shift
    assert draws.std().item() == pytest.approx(2.0, rel=0.05)


def test_zero_noise_is_the_identity_and_bad_values_are_refused():
    obs = torch.randn(3, 6)
    assert torch.equal(noise(sigma=0.0)(obs), obs)
    assert torch.equal(noise(sigma=0.0, ctx_dim=0)(obs), obs)  # no context, no noise: fine
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="finite std >= 0"):
            noise(sigma=bad)
    with pytest.raises(ValueError, match="use --context fe or oracle"):
        noise(ctx_dim=0)


PPO = [
    "--env-id", "fe/TagPO-v0", "--num-envs", "2", "--num-steps", "10", "--max-episode-steps", "15",
    "--num-minibatches", "2", "--update-epochs", "1", "--hidden-size", "8", "--eval-episodes", "2",
    "--n-example-points", "50", "--no-anneal-lr", "--eval-every", "0",
]  # fmt: skip


@pytest.mark.parametrize("context", ["none", "transformer"])
def test_the_agent_refuses_noise_without_a_context_in_the_observation(tmp_path, context):
    done = run_cli("ppo_continuous.py", tmp_path, [*PPO, "--context", context, "--context-noise", "0.5"])
    assert done.returncode != 0 and "use --context fe or oracle" in done.stderr


def test_noise_changes_training_and_a_resumed_run_replays_the_same_shifts(tmp_path):
    flags = [*PPO, "--context", "fe", "--save-model"]
    plain, _ = run_agent("ppo_continuous.py", tmp_path / "plain", [*flags, "--total-timesteps", "40"])
    noisy = [*flags, "--context-noise", "1.0"]
    whole, _ = run_agent("ppo_continuous.py", tmp_path / "whole", [*noisy, "--total-timesteps", "40"])
    assert whole["episodes"] != plain["episodes"]  # the policy saw other contexts, so it acted otherwise
    run_agent("ppo_continuous.py", tmp_path / "cut", [*noisy, "--total-timesteps", "20"], "first.json")
    (run_dir,) = (tmp_path / "cut" / "runs").iterdir()
    resume = ["--total-timesteps", "40", "--resume", str(run_dir / "checkpoint.pt")]
    second, _ = run_agent("ppo_continuous.py", tmp_path / "cut", [*noisy, *resume], "second.json")
    assert second["episodes"] == whole["episodes"] and second["eval"] == whole["eval"]
    (whole_dir,) = (tmp_path / "whole" / "runs").iterdir()
    ends = [torch.load(d / "checkpoint.pt", weights_only=True) for d in (whole_dir, run_dir)]
    for name, tensor in ends[0]["state_dicts"]["agent"].items():
        assert torch.equal(tensor, ends[1]["state_dicts"]["agent"][name]), name
