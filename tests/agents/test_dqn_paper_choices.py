"""agents/dqn.py's paper choices (fe_envs.rl.goals): both evaluation modes, HER's future goals, the env's
defaults of the unset choices and the target network's Boltzmann weights."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch

import fe_envs
from fe_envs import rl
from fe_envs.envs.pacman_goals import load_goal_set
from fe_envs.rl import goals

gym.register_envs(fe_envs)


def load_dqn():
    from benchmarks.pacman_relabel_speed import load_dqn as load

    return load()


class FixedQ(torch.nn.Module):
    """A stub Q-network: the same Q-values (1, A) for every state."""

    context_net = None

    def __init__(self, q: list[float]) -> None:
        super().__init__()
        self.values = torch.tensor([q])

    def forward(self, obs: torch.Tensor, ctx: torch.Tensor) -> torch.Tensor:
        return self.values.expand(len(obs), -1)


def test_the_boltzmann_policy_samples_softmax_of_q_over_the_temperature_and_greedy_takes_the_argmax():
    q = [0.0, 0.1, 0.2, -0.3, 0.05]
    obs = np.zeros((20_000, 3), np.float32)  # base dim 3, no context
    greedy = goals.q_policy(FixedQ(q), (3, 0), torch.device("cpu"))
    assert (greedy(obs) == 2).all()
    sampled = goals.q_policy(FixedQ(q), (3, 0), torch.device("cpu"), 0.1, np.random.default_rng(0))(obs)
    expected = np.exp(np.array(q) / 0.1) / np.exp(np.array(q) / 0.1).sum()
    frequency = np.bincount(sampled, minlength=5) / len(sampled)
    np.testing.assert_allclose(frequency, expected, atol=0.01)
    with pytest.raises(ValueError, match="temperature > 0 and an rng"):
        goals.q_policy(FixedQ(q), (3, 0), torch.device("cpu"), 0.1, None)


def agent_args(**overrides):
    dqn = load_dqn()
    base = dict(env_id="fe/MsPacmanGoal-v2", context="oracle", max_episode_steps=3, eval_episodes=8)
    return dqn.Args(**{**base, **overrides})


def test_both_evaluation_modes_play_every_goal_of_both_splits_and_keep_the_greedy_keys_meaning():
    args = agent_args()
    evaluations = rl.goal_evaluations(args, None)
    layout = rl.observation_layout(gym.vector.SyncVectorEnv([rl.make_env(args.env_id, args, None, {})]))[1]
    q = FixedQ([0.0, 0.3, 0.25, 0.28, 0.1])  # a near tie: Boltzmann at 0.1 often leaves the argmax

    def policy(temperature, rng):
        return goals.q_policy(q, layout, torch.device("cpu"), temperature, rng)

    result = goals.evaluate_goal_policy(evaluations, policy, 7, 0.1, 3, step=100)
    assert set(result) == {"train", "test", "train_boltzmann", "test_boltzmann"}
    for split, evaluation in evaluations.items():
        n = len(evaluation.goals)
        assert n == {"train": 112, "test": 38}[split]
        greedy_only = evaluation.run(policy(None, None), 7)
        assert result[split] == greedy_only  # the split's own key: greedy, one episode per goal
        sampled = result[split + "_boltzmann"]
        evaluation.run(policy(0.1, np.random.default_rng([7, 100])), 7, 3)  # not the draws of the split
        assert len(evaluation.episodes) == 3 * n
        played = np.array([e["goal"] for e in evaluation.episodes]).reshape(n, 3, 2)
        np.testing.assert_array_equal(played, np.repeat(evaluation.goals[:, None], 3, 1))
        per_goal = np.array([sampled[f"success/goal_{i}"] for i in range(n)])
        assert np.all(np.isin(per_goal * 3, [0, 1, 2, 3]))  # a mean over the goal's three episodes
        assert sampled["final_distance"] != greedy_only["final_distance"]  # sampling moved her elsewhere
    again = goals.evaluate_goal_policy(evaluations, policy, 7, 0.1, 3, step=100)
    assert again == result  # the draws come from (seed, step): a resumed run evaluates as the whole one
    greedy_alone = goals.evaluate_goal_policy(evaluations, policy, 7, 0.1, 0, step=100)
    assert set(greedy_alone) == {"train", "test"}


def test_unset_choices_are_the_papers_at_v2_and_the_earlier_behaviour_elsewhere():
    v2 = goals.resolve_choices(agent_args())
    assert (v2.target_weights, v2.relabel_replacement, v2.end_on_success) == ("target", False, False)
    v1 = goals.resolve_choices(agent_args(env_id="fe/MsPacmanGoal-v1"))
    assert (v1.target_weights, v1.relabel_replacement, v1.end_on_success) == ("online", True, True)
    assert (v2.eval_boltzmann_episodes, v1.eval_boltzmann_episodes) == (3, 0)  # v1's summaries: as before
    given = goals.resolve_choices(agent_args(target_weights="online", end_on_success=True))
    assert (given.target_weights, given.end_on_success) == ("online", True)
    assert agent_args().target_weights is None  # the run's own args (its checkpoint) keep them unset
    deviations = goals.paper_deviations(dataclasses.replace(v2, loss="huber", exploration="boltzmann"))
    assert deviations["loss"] == {"ours": "huber", "paper": "mse"}
    assert "exploration" not in deviations and "eval_boltzmann_episodes" not in deviations
    with pytest.raises(
        ValueError, match="needs --context oracle and --relabel-goals >= 2; received --context fe"
    ):
        goals.resolve_choices(agent_args(relabel="future", context="fe"))
    with pytest.raises(ValueError, match="draws --relabel-goals 200 distinct training goals"):
        goals.resolve_choices(agent_args(relabel_goals=200))


def test_the_papers_training_episodes_go_on_after_the_goal_is_reached():
    data = load_goal_set(3)
    i = int(np.argmin(data.goal_steps))
    goal, path = data.goals[i], [int(a) for a in data.goal_actions[i] if a >= 0]
    kwargs = dict(obs_type="ram", n_example_points=0, max_episode_steps=50)
    ends, goes_on = (gym.make("fe/MsPacmanGoal-v2", end_on_success=flag, **kwargs) for flag in (True, False))
    for env in (ends, goes_on):
        env.reset(seed=0, options={"goal": tuple(goal)})
    for action in path:
        a, b = ends.step(action), goes_on.step(action)
        assert a[1] == b[1] and a[4]["position"].tolist() == b[4]["position"].tolist()
    assert a[2] and a[4]["is_success"]  # today's: the goal ends the episode
    assert b[4]["is_success"] and not b[2]  # the paper's: it goes on, paying the bonus on the step
    with pytest.raises(TypeError, match="end_on_success must be True or False"):
        gym.make("fe/MsPacmanGoal-v2", end_on_success=1)


def test_her_future_goals_are_reached_later_in_the_episode_and_their_rewards_are_the_envs():
    """Random episodes of v2 stored as dqn.py stores them; every sampled (transition, future goal) pair's
    relabelled reward and termination equal the env's, replaying the episode with that goal."""
    env_kwargs = dict(obs_type="ram", n_example_points=0, max_episode_steps=12, end_on_success=False)
    envs = gym.vector.SyncVectorEnv(
        [lambda: gym.make("fe/MsPacmanGoal-v2", **env_kwargs) for _ in range(2)],
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
    )
    rb = goals.ReplayBuffer(200, gym.spaces.Box(0, 255, (128,), np.uint8), 0)
    obs, _ = envs.reset(seed=3)
    rng = np.random.default_rng(0)
    actions_of = {0: [[]], 1: [[]]}  # env -> its episodes' actions
    rows_of = {0: [[]], 1: [[]]}
    for _ in range(30):
        actions = rng.integers(0, 5, 2)
        next_obs, rewards, terminated, truncated, infos = envs.step(actions)
        position, caught, goal = goals.transition_goal_info(infos, 2)
        ended = np.logical_or(terminated, truncated)
        for i in range(2):
            actions_of[i][-1].append(int(actions[i]))
            rows_of[i][-1].append(rb.pos + i)
        rb.add(obs, np.zeros((2, 0)), next_obs, np.zeros((2, 0)), actions, rewards, terminated, position,
               caught, goal=goal, ended=ended)  # fmt: skip
        for i in np.flatnonzero(ended):
            actions_of[i].append([])
            rows_of[i].append([])
        obs = next_obs
    relabel = goals.GoalRelabeller(load_goal_set(3).goals, np.zeros((150, 0)), 7, torch.device("cpu"))
    idx = np.array([rows[0] for i in range(2) for rows in rows_of[i][:-1]] + [rows_of[0][0][5]])
    batch = rb.sample(len(idx), rng, torch.device("cpu"), future=4)  # its keys; the rows below are ours
    assert batch["goals"].shape == (len(idx), 4, 2)
    future = rb.future_goals(idx, 6, np.random.default_rng(1))
    replay = gym.make("fe/MsPacmanGoal-v2", **env_kwargs)
    checked = 0
    for i in range(2):
        for actions, rows in zip(actions_of[i][:-1], rows_of[i][:-1], strict=True):
            for t, row in enumerate(rows):
                assert rb.later[row] == len(rows) - 1 - t
            k = np.flatnonzero(idx == rows[0])[0]
            reached = [rb.position[r].tolist() for r in rows]
            for goal in future[k]:
                assert goal.tolist() in reached  # a position of this episode, on or after its first step
                rewards, terminated = relabel.at_goals(
                    torch.as_tensor(rb.position[rows]), torch.as_tensor(rb.caught[rows]),
                    torch.as_tensor(np.repeat(goal[None, None], len(rows), 0)),
                )  # fmt: skip
                replay.reset(seed=0, options={"goal": (float(goal[0]), float(goal[1]))})
                for t, action in enumerate(actions):
                    _, reward, term, _, info = replay.step(action)
                    assert rewards[t, 0].item() == pytest.approx(reward, abs=1e-6)
                    assert terminated[t, 0].item() == float(info["is_success"] or info["caught"])
                    checked += 1
    assert checked > 100


def test_the_boltzmann_target_can_be_weighted_by_the_target_network():
    dqn = load_dqn()
    torch.manual_seed(0)
    args = dqn.Args(hidden_size=8, n_layers=1, late_size=8, target_weights="target", relabel_goals=0)
    space = gym.spaces.Box(0, 255, (128,), np.uint8)
    online, target = dqn.Agent(space, 0, 5, args), dqn.Agent(space, 0, 5, args)
    data = {
        "obs": torch.randint(0, 256, (6, 128), dtype=torch.uint8), "next_obs": torch.randint(0, 256, (6, 128),
        dtype=torch.uint8), "ctx": torch.zeros(6, 0), "next_ctx": torch.zeros(6, 0),
        "actions": torch.randint(0, 5, (6,)), "rewards": torch.randn(6), "terminated": torch.zeros(6),
    }  # fmt: skip
    losses = {}
    for weights in ("target", "online"):
        run_args = dataclasses.replace(args, target_weights=weights)
        losses[weights], chosen = dqn.td_loss(online, target, data, None, run_args, np.random.default_rng(0))
    with torch.no_grad():
        next_q = target(data["next_obs"], data["next_ctx"])
        expected = data["rewards"] + 0.9 * (torch.softmax(next_q / 0.1, -1) * next_q).sum(-1)
    torch.testing.assert_close(losses["target"], torch.nn.functional.mse_loss(chosen, expected[:, None]))
    assert losses["target"] != losses["online"]


def test_the_v2_study_runs_the_papers_choices_and_v1_commands_still_match_the_finished_runs():
    from pathlib import Path

    from benchmarks._agent_runs import shell_line
    from benchmarks.pacman import SCALES, VARIANTS, jobs_spec, scale_variants, variant_command

    finished = Path(__file__).resolve().parents[2] / "benchmarks/results/finished/pacman"
    commands = {
        (name, seed): shell_line([*cmd, "--seed", str(seed)]) for name, seed, cmd in jobs_spec("cpu", None)
    }
    recorded = sorted(finished.glob("*.cmd"))
    assert recorded
    for path in recorded:  # v1's study is recognised as finished: its command lines did not change
        name, seed = path.stem.rsplit("__", 1)
        assert commands[name, int(seed)] == path.read_text().strip()
    v2 = variant_command(VARIANTS["oracle"], SCALES["v2"])
    line = " ".join(v2)
    assert "fe/MsPacmanGoal-v2" in v2 and "fe/MsPacmanGoal-v1" not in v2
    assert "--buffer-size 1000000" in line and "--learning-starts 0" in line and "--loss huber" in line
    assert {"her_ours", "oracle_mse", "fe_mse"} <= set(scale_variants("v2"))
    assert "--relabel future" in " ".join(variant_command(VARIANTS["her_ours"], SCALES["v2"]))


def test_the_benchmark_tables_the_papers_mode_where_the_summaries_have_it():
    from benchmarks._agent_runs import collect_variant
    from benchmarks.pacman import METRICS, SAMPLED, SPLITS, sampled_table

    def metrics(success):
        return {"success_rate": success, "final_distance": 9.0, "return": -1.0}

    both = {
        "train": metrics(0.5),
        "test": metrics(0.25),
        "train_boltzmann": metrics(0.75),
        "test_boltzmann": metrics(0.625),
    }
    run = {
        "eval": both,
        "eval_history": [{"global_step": 10, **both}],
        "wall_time_s": 1.0,
        "sps": 1.0,
        "global_step": 10,
    }
    variant = collect_variant({1: run}, SPLITS + SAMPLED, list(METRICS), "oracle", [])
    table = sampled_table({"oracle": variant})
    assert "`train_boltzmann` success" in table and "0.75" in table and "0.62" in table
    old = collect_variant(
        {1: {**run, "eval": {k: both[k] for k in SPLITS}}}, SPLITS, list(METRICS), "old", []
    )
    assert "No run of this study has the Boltzmann evaluation" in sampled_table({"old": old})
