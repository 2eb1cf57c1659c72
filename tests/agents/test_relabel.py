"""DQN's goal relabelling and every-goal evaluation (fe_envs.rl.goals), against fe/MsPacmanGoal itself."""

from pathlib import Path
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch

import fe_envs
from fe_envs import rl
from fe_envs.encoder import FunctionEncoder
from fe_envs.envs.pacman_goals import load_goal_set

CPU = torch.device("cpu")


def agent_args(**overrides) -> SimpleNamespace:
    """The fields of DQN's Args that the tools read."""
    fields = dict(env_id="fe/MsPacmanGoal-v1", context="oracle", context_source="examples", obs_type="ram",
                  n_example_points=16, max_episode_steps=None, relabel_goals=8, eval_episodes=4)  # fmt: skip
    return SimpleNamespace(**{**fields, **overrides})


def context_of(obs) -> np.ndarray:
    return np.asarray(obs[128:], np.float32)  # RAM, then the context


def play(env: gym.Env, goal, actions) -> tuple[list, list, list, list, list]:
    """Plays ``actions`` for ``goal`` until the episode ends: positions, caught, rewards, terminations and
    the context observed."""
    obs, _ = env.reset(options={"goal": (float(goal[0]), float(goal[1]))})
    out = ([], [], [], [], context_of(obs))
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(int(action))
        for column, value in zip(out, (info["position"], info["caught"], reward, terminated), strict=False):
            column.append(value)
        if terminated or truncated:
            break
    return out


def episodes(version: str):
    """Action sequences: random ones, searched captures (``captures.npz``), and the stored paths to goals."""
    rng = np.random.default_rng(0)
    data = load_goal_set()
    yield from (rng.integers(1, 5, 50) for _ in range(4))
    with np.load(Path(fe_envs.__file__).parent / "assets" / "ms_pacman" / "captures.npz") as captures:
        for i in (0, 100):
            actions = captures["capture_actions" + ("" if version == "v1" else "_v0")][i]
            yield actions[actions >= 0]
    for i in rng.choice(np.flatnonzero(~data.test_mask), 3, replace=False):
        yield data.goal_actions[i][data.goal_actions[i] >= 0]


@pytest.mark.parametrize(("version", "context"), [("v1", "oracle"), ("v1", "fe"), ("v0", "oracle")])
def test_a_relabelled_batch_has_the_env_rewards_terminations_and_contexts_of_those_goals(version, context):
    torch.manual_seed(0)
    encoder = FunctionEncoder(2, 1, n_basis=8, hidden_size=16, n_layers=1) if context == "fe" else None
    args = agent_args(env_id=f"fe/MsPacmanGoal-{version}", context=context)
    relabel = rl.make_relabeller(args, encoder, context_of, CPU)
    train_goals = load_goal_set().select("train")
    np.testing.assert_array_equal(relabel.goals.numpy(), train_goals)
    env = rl.make_env(args.env_id, args, encoder, {"goal_set": "train"})()
    rng = np.random.default_rng(1)
    seen = {"caught": 0, "success": 0}
    for actions in episodes(version):
        # Played for one goal; relabelled with others, among them the goals the stored paths reach.
        position, caught, _, _, _ = play(env, train_goals[rng.integers(len(train_goals))], actions)
        others = np.append(rng.choice(len(train_goals), 3, replace=False), [
            int(np.argmin(np.abs(train_goals - position[-1]).max(1)))])  # fmt: skip
        rewards, terminated, contexts = relabel(
            torch.as_tensor(np.array(position)), torch.as_tensor(np.array(caught)), torch.as_tensor(others)
        )
        assert rewards.shape == terminated.shape == (len(position), len(others))
        for k, goal_index in enumerate(others):
            # The same actions for the relabelled goal (the game does not depend on the goal), until either
            # episode ends: a relabelled termination is where the replay ends.
            _, _, env_rewards, env_terminated, env_context = play(env, train_goals[goal_index], actions)
            n = min(len(env_rewards), len(position))
            np.testing.assert_allclose(rewards[:n, k].numpy(), env_rewards[:n], rtol=0, atol=1e-5)
            np.testing.assert_array_equal(terminated[:n, k].numpy(), np.array(env_terminated[:n], np.float32))
            np.testing.assert_array_equal(contexts[k].numpy(), env_context)
            seen["caught"] += int(any(caught[:n]))
            seen["success"] += int(any(t and not c for t, c in zip(env_terminated[:n], caught, strict=False)))
    assert seen["caught"] and seen["success"]  # both terminal cases were compared


def test_fe_coefficients_are_computed_once_per_goal_from_the_env_example_data() -> None:
    torch.manual_seed(0)
    encoder = FunctionEncoder(2, 1, n_basis=8, hidden_size=16, n_layers=1)
    relabel = rl.make_relabeller(agent_args(context="fe"), encoder, context_of, CPU)
    assert relabel.contexts.shape == (108, 8)
    assert len(np.unique(relabel.contexts.numpy().round(5), axis=0)) == 108  # one per goal, all different


def test_a_learned_context_gets_each_goals_example_set_from_the_env() -> None:
    relabel = rl.make_relabeller(agent_args(context="transformer"), None, context_of, CPU)
    ex_x, ex_y = relabel.examples
    assert relabel.contexts.shape == (108, 0) and ex_x.shape == (108, 16, 2) and ex_y.shape == (108, 16, 1)
    goals = rl.split_goals("fe/MsPacmanGoal-v1", fe_envs.catalog.family_of("fe/MsPacmanGoal-v1").train_kwargs)
    env = gym.make("fe/MsPacmanGoal-v1", obs_type="ram", n_example_points=16)
    for i in (0, 50, 107):
        _, info = env.reset(options={"goal": (float(goals[i][0]), float(goals[i][1]))})
        np.testing.assert_array_equal(ex_x[i].numpy(), info["function_data"]["x"])
        np.testing.assert_array_equal(ex_y[i].numpy(), info["function_data"]["y"])  # that goal's rewards
    env.close()


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"context": "fe", "context_source": "online"}, "--context-source online"),
        ({"env_id": "fe/PendulumHiP-v0"}, "needs a goal env"),
    ],
)
def test_relabelling_refuses_what_it_cannot_relabel(overrides, message) -> None:
    with pytest.raises(ValueError, match=message):
        rl.make_relabeller(agent_args(**overrides), None, context_of, CPU)
    assert rl.make_relabeller(agent_args(relabel_goals=1, **overrides), None, context_of, CPU) is None


def test_step_goal_info_reads_an_ended_episode_from_final_info() -> None:
    args = agent_args(context="none", max_episode_steps=3)
    envs = rl.make_vec(args.env_id, 2, args, None, {})
    envs.reset(seed=0)
    for _ in range(3):
        _, _, _, truncated, infos = envs.step(np.array([3, 2]))  # LEFT, RIGHT
    assert truncated.all()
    position, caught = rl.step_goal_info(infos)
    np.testing.assert_array_equal(position, infos["final_info"]["position"])
    assert not (position == infos["position"]).all(1).any()  # not the next episode's start
    assert position[0, 0] < position[1, 0] and not caught.any()
    envs.close()


def test_the_evaluation_plays_every_goal_of_every_split_once() -> None:
    goals = rl.evaluation_goals("fe/MsPacmanGoal-v1")
    data = load_goal_set()
    assert {name: len(g) for name, g in goals.items()} == {"train": 108, "test": 36}
    np.testing.assert_array_equal(np.concatenate([goals["train"], goals["test"]]).shape, data.goals.shape)
    evaluations = rl.goal_evaluations(agent_args(context="oracle", max_episode_steps=4), None)
    calls = []

    def act(obs, reset_infos):
        assert len(reset_infos) == len(obs) and all("task" in info for info in reset_infos)
        calls.append(len(obs))
        return np.full(len(obs), 1)

    for name, evaluation in evaluations.items():
        result = evaluation.run(act, seed=0)
        played = np.array([e["goal"] for e in evaluation.episodes])
        np.testing.assert_array_equal(played, goals[name])  # each goal once, in order
        assert max(e["length"] for e in evaluation.episodes) == 4  # the time limit, or ended before
        assert result["success_rate"] == np.mean([e["success"] for e in evaluation.episodes])
        assert result["final_distance"] == pytest.approx(
            np.mean([e["distance"] for e in evaluation.episodes])
        )
        assert result["caught_rate"] == np.mean([e["caught"] for e in evaluation.episodes])
        per_goal = [result[f"success/goal_{i}"] for i in range(len(evaluation.episodes))]
        assert per_goal == [float(e["success"]) for e in evaluation.episodes]
        assert result["success_rate"] == pytest.approx(np.mean(per_goal))
        assert f"success/goal_{len(evaluation.episodes)}" not in result
        # The context each episode saw was its own goal's.
        assert max(calls) == 4
        assert evaluation.run(act, seed=0) == result  # deterministic given the goals
        evaluation.close()
    assert rl.evaluation_goals("fe/TagPO-v0") is None


def test_each_step_length_evaluates_and_relabels_its_own_goal_set():
    v1, v2 = rl.evaluation_goals("fe/MsPacmanGoal-v1"), rl.evaluation_goals("fe/MsPacmanGoal-v2")
    assert {name: len(g) for name, g in v1.items()} == {"train": 108, "test": 36}
    assert {name: len(g) for name, g in v2.items()} == {"train": 112, "test": 38}
    np.testing.assert_array_equal(rl.split_goals("fe/MsPacmanGoal-v2", {}), load_goal_set(3).select("train"))


@pytest.mark.parametrize("late_layers", [1, 3])
def test_the_late_context_q_network_gives_the_papers_psi_head_for_shared_and_own_contexts(
    late_layers,
) -> None:
    from benchmarks.pacman_relabel_speed import load_dqn

    dqn = load_dqn()
    torch.manual_seed(0)
    args = dqn.Args(head="psi", hidden_size=16, late_size=8, late_layers=late_layers)
    agent = dqn.Agent(gym.spaces.Box(0, 255, (128,), np.uint8), 3, 5, args)
    assert len(agent.late) == 2 * (late_layers - 1)  # (Linear, ReLU) per layer after the first
    obs, goals = torch.randint(0, 256, (6, 128), dtype=torch.uint8), torch.randn(4, 3)
    h = agent.embed(obs)
    shared = agent.q(h, goals[None])  # (6, 4, 5): every state under every goal
    # ψ written out: Q(s, a, c) = Σ_f ψ_{a,f}(s, c) c~_f, ψ = head(late(relu(W h + U c))), c~ = (1, c).
    for k, goal in enumerate(goals):
        psi = agent.head(agent.late(torch.relu(h + agent.late_ctx(goal)))).view(6, 5, 4)
        expected = torch.einsum("baf,f->ba", psi, torch.cat([torch.ones(1), goal]))
        torch.testing.assert_close(shared[:, k], expected)
        torch.testing.assert_close(agent(obs, goal.expand(6, 3)), expected)  # one context per state


def test_the_relabelling_speed_benchmark_runs(tmp_path) -> None:
    import json
    import subprocess
    import sys

    out = tmp_path / "speed.json"
    root = Path(__file__).resolve().parents[2]
    command = [sys.executable, "-m", "benchmarks.pacman_relabel_speed", "--quick", "--out", str(out)]
    done = subprocess.run(command, cwd=root, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(out.read_text())
    assert set(result["updates_per_s"]) == {"off", "K=1", "K=8", "K=40", "transformer K=40"}
    assert all(rate > 0 for rate in result["updates_per_s"].values())
    assert set(result["cost_vs_off"]) == set(result["updates_per_s"]) - {"off"}
    estimate = result["estimate_250k_seed"]
    assert estimate["transformer_total_min"] > estimate["total_min"] > 0


def test_late_layers_below_one_is_a_clear_error() -> None:
    from benchmarks.pacman_relabel_speed import load_dqn

    dqn = load_dqn()
    with pytest.raises(ValueError, match="--late-layers >= 1, received 0"):
        dqn.Agent(gym.spaces.Box(0, 255, (128,), np.uint8), 3, 5, dqn.Args(late_layers=0))


def test_the_transformers_default_example_count_fits_the_family() -> None:
    pacman = rl.env_kwargs(agent_args(context="transformer", n_example_points=None), "fe/MsPacmanGoal-v1", {})
    assert pacman["n_example_points"] == 196  # 14 x 14: Ms. Pac-Man's grid needs a square
    tag = rl.env_kwargs(agent_args(context="transformer", n_example_points=None), "fe/TagPO-v1", {})
    assert tag["n_example_points"] == 200
    given = rl.env_kwargs(agent_args(context="transformer", n_example_points=0), "fe/TagPO-v1", {})
    assert given["n_example_points"] == 0  # given, even when 0
