"""Search Ms. Pac-Man for the best capture of every goal and the best path to it, for the capture test.

Being caught must never pay better than trying to reach the goal. To test that on the real game, this
script searches it: a layered search over emulator snapshots, one layer per agent step (``--sub-steps``
sub-steps of 4 frames: 1 for v1, 3 for v2), in
which each layer keeps one snapshot per position (the first found) and tries UP, RIGHT, LEFT and DOWN
from each. Every step is recorded, the ones on which she is caught included, which gives a graph of
50 layers (at v1 about 30,000 nodes and 110,000 steps from the start state). Dynamic programming on it gives,
for each shipped goal and the fe/MsPacmanGoal reward of ``--capture-steps``, the action sequence with
the highest return (discount ``--gamma``) that ends in a capture, and the one with the highest return
that never gets caught (it reaches the goal, or runs out the 50 steps).

The graph is an approximation (another path to the same position may meet the ghosts elsewhere), so
both sequences are then replayed through the environment itself and their real returns recorded;
``tests/envs/test_ms_pacman_goal.py`` replays them again and compares. The capture sequences of v0's
reward (``--capture-steps 0``) are stored too, to show what v1 changed. Each best capture is also played
on through the death animation until the game takes the life, as the paper's code did (every step playing
all its frames and paying the dense reward, the last also -1), and that return is stored beside the
charged one.

Usage (minutes on one core)::

    nice python scripts/make_pacman_captures.py                 # v1: fe_envs/assets/ms_pacman/captures.npz
    nice python scripts/make_pacman_captures.py --sub-steps 3   # v2: fe_envs/assets/ms_pacman/captures_v2.npz
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from fe_envs.atomic import atomic_path
from fe_envs.envs.ms_pacman_goal import (
    CAPTURE_STEPS_BY_SUB_STEPS,
    DEATH_PENALTY,
    GOAL_BONUS,
    SUCCESS_RADIUS,
    MsPacmanGoalEnv,
)
from fe_envs.envs.pacman_emulator import ACTIONS, FRAME_SKIP, PacmanEmulator
from fe_envs.envs.pacman_goals import POSITION_SCALE, load_goal_set

ASSETS = Path(__file__).resolve().parents[1] / "fe_envs" / "assets" / "ms_pacman"
CAPTURE_FILES = {1: "captures.npz", 3: "captures_v2.npz"}
MOVES = (1, 2, 3, 4)  # UP, RIGHT, LEFT, DOWN
HORIZON = 50  # the registered time limit
NEG = -1e9


def search(
    sub_steps: int = 1, horizon: int = HORIZON
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """The layered graph, in agent steps of ``sub_steps`` sub-steps.

    Returns:
        ``(positions, steps, creators)``: ``positions[l]`` (n_l, 2), the node positions after l steps;
        ``steps[l]`` (e_l, 6) int rows (parent node in layer l, move, child node in layer l + 1 or -1
        when caught, caught, x, y) of every step tried from layer l; ``creators[l]`` (n_l, 2), the
        (parent, move) whose snapshot a node of layer l keeps, so that following creators back to the
        start gives a real action sequence to the node.
    """
    emulator = PacmanEmulator()
    emulator.reset()
    layer = [(emulator.position(), emulator.clone())]
    positions, steps, creators = [np.array([layer[0][0]], float)], [], [np.array([[-1, -1]])]
    for _ in range(horizon):
        index: dict[tuple[int, int], int] = {}
        following, rows, created = [], [], []
        for parent, (_, state) in enumerate(layer):
            for move in MOVES:
                emulator.restore(state)
                caught = emulator.agent_step(move, sub_steps)
                xy = emulator.position()
                if caught:
                    rows.append((parent, move, -1, 1, *xy))
                    continue
                if xy not in index:
                    index[xy] = len(following)
                    following.append((xy, emulator.clone()))
                    created.append((parent, move))
                rows.append((parent, move, index[xy], 0, *xy))
        steps.append(np.array(rows, dtype=np.int64))
        creators.append(np.array(created, dtype=np.int64).reshape(-1, 2))
        layer = following
        positions.append(np.array([xy for xy, _ in layer], float).reshape(-1, 2))
    return positions, steps, creators


def real_captures(
    positions: list[np.ndarray], steps: list[np.ndarray], creators: list[np.ndarray]
) -> list[tuple[list[int], np.ndarray]]:
    """Every capture in the graph as a real game: (actions, positions after each step)."""
    captures = []
    for layer, rows in enumerate(steps):
        for parent, move, _, caught, x, y in rows:
            if not caught:
                continue
            actions, xy, node = [int(move)], [(x, y)], int(parent)
            for back in range(layer, 0, -1):
                xy.append(tuple(positions[back][node]))
                node, previous = creators[back][node]
                actions.append(int(previous))
            captures.append((actions[::-1], np.array(xy[::-1], float)))
    return captures


def capture_returns(
    captures: list[tuple[list[int], np.ndarray]], goals: np.ndarray, capture_steps: int, gamma: float
) -> np.ndarray:
    """(C, G) returns of each capture for each goal; NEG where the path reaches the goal first."""
    table = np.full((len(captures), len(goals)), NEG)
    for c, (_, xy) in enumerate(captures):
        offsets = np.abs(xy[:, None, :] - goals[None])  # (T, G, 2)
        dense = -offsets.sum(-1) * POSITION_SCALE
        reached_first = (offsets[:-1].max(-1) <= SUCCESS_RADIUS).any(0)
        rewards = dense.copy()
        rewards[-1] += -1.0 + capture_steps * dense[-1]
        total = (gamma ** np.arange(len(xy)))[:, None] * rewards
        table[c] = np.where(reached_first, NEG, total.sum(0))
    return table


def best_trying(
    positions: list[np.ndarray], steps: list[np.ndarray], goals: np.ndarray, gamma: float
) -> np.ndarray:
    """For every goal, the never-caught action sequence of highest return in the graph, (G, horizon)."""
    n_goals, horizon = len(goals), len(steps)
    value = np.zeros((len(positions[-1]), n_goals))  # after the time limit
    choices = []
    for layer in range(horizon - 1, -1, -1):
        rows = steps[layer]
        offsets = np.abs(rows[:, None, 4:6].astype(float) - goals[None])
        dense = -offsets.sum(-1) * POSITION_SCALE
        success = offsets.max(-1) <= SUCCESS_RADIUS
        step_value = np.where(success, dense + GOAL_BONUS, dense + gamma * value[np.maximum(rows[:, 2], 0)])
        step_value[rows[:, 3].astype(bool)] = NEG
        layer_value = np.full((len(positions[layer]), n_goals), NEG)
        choice = np.full((len(positions[layer]), n_goals), -1)
        for e, parent in enumerate(rows[:, 0]):
            better = step_value[e] > layer_value[parent]
            layer_value[parent, better], choice[parent, better] = step_value[e, better], e
        value = layer_value
        choices.append(choice)
    choices = choices[::-1]
    actions = np.full((n_goals, horizon), -1, np.int8)
    for goal in range(n_goals):
        node = 0
        for layer in range(horizon):
            e = choices[layer][node, goal]
            if e < 0:
                break
            _, move, child, _, x, y = steps[layer][e]
            actions[goal, layer] = move
            if np.abs(np.array((x, y), float) - goals[goal]).max() <= SUCCESS_RADIUS:
                break
            node = child
    return actions


def dodge(
    goal: np.ndarray, prefix: list[int], sub_steps: int, horizon: int = HORIZON, back: int = 10
) -> list[list[int]]:
    """Never-caught ways to the goal that follow ``prefix`` (a capture's actions) and then turn off.

    For each cut k of the last ``back`` steps before the capture, a breadth-first search over real
    snapshots from the state after ``prefix[:k]`` for the goal (first arrival per position).
    """
    emulator = PacmanEmulator()
    found = []
    for k in range(max(len(prefix) - back, 0), len(prefix)):
        emulator.reset()
        if any(emulator.agent_step(move, sub_steps) for move in prefix[:k]):
            continue
        frontier, seen = [(emulator.clone(), list(prefix[:k]))], {emulator.position()}
        while frontier and len(frontier[0][1]) < horizon:
            following = []
            for state, actions in frontier:
                for move in MOVES:
                    emulator.restore(state)
                    if emulator.agent_step(move, sub_steps):
                        continue
                    xy = emulator.position()
                    if np.abs(np.array(xy, float) - goal).max() <= SUCCESS_RADIUS:
                        found.append([*actions, move])
                        following = []
                        break
                    if xy not in seen:
                        seen.add(xy)
                        following.append((emulator.clone(), [*actions, move]))
                else:
                    continue
                break
            frontier = following
    return found


def replay(env: gym.Env, goal: np.ndarray, actions: np.ndarray, gamma: float) -> tuple[float, bool, bool]:
    """The discounted return of ``actions`` (padded with -1) in ``env`` for ``goal``, and how it ended.

    Returns:
        ``(return, caught, success)``; the episode stops at termination or at the first padding.
    """
    env.reset(options={"goal": tuple(float(v) for v in goal)})
    total, discount = 0.0, 1.0
    for action in actions:
        if action < 0:
            break
        _, reward, terminated, truncated, info = env.step(int(action))
        total += discount * reward
        discount *= gamma
        if terminated or truncated:
            return total, terminated and not info["is_success"], bool(info["is_success"])
    return total, False, False


def played_out(goal: np.ndarray, actions: np.ndarray, sub_steps: int, gamma: float) -> tuple[float, int]:
    """The return of a capture (``actions`` padded with -1, the last one caught) as the paper's code paid
    it, with the death animation played out, and the agent steps it added after the capture's step.

    As there, every step plays all its frames (the capture's step too) and pays the dense reward of her
    position after it (frozen through the animation); the step on which the game takes the life also
    pays -1 and ends the episode. The time limit is not applied.
    """
    emulator = PacmanEmulator()
    emulator.reset()
    moves = [int(m) for m in actions[actions >= 0]]
    goal_scaled = goal * POSITION_SCALE
    total, discount, step, caught_at = 0.0, 1.0, 0, None
    while True:
        # After the capture the joystick does nothing; NOOP stands for whatever the agent pressed.
        action = ACTIONS[moves[step] if step < len(moves) else 0]
        for _ in range(FRAME_SKIP * sub_steps):
            emulator.ale.act(action)
            if emulator.ale.lives() < emulator.start_lives:
                break
        if caught_at is None and emulator.caught():
            caught_at = step
        lost = emulator.ale.lives() < emulator.start_lives
        reward = -np.abs(np.array(emulator.position()) * POSITION_SCALE - goal_scaled).sum()
        total += discount * (reward + DEATH_PENALTY * lost)
        discount *= gamma
        if lost:
            break
        step += 1
        if step > len(moves) + 100:
            raise RuntimeError("no life lost within 100 steps of the capture")
    if caught_at != len(moves) - 1:
        raise ValueError(f"expected the capture on step {len(moves) - 1}, found it on {caught_at}")
    return total, step - caught_at


def main() -> None:
    """Parse arguments, search, pick the sequences, replay them and write the ``.npz`` file."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--sub-steps", type=int, choices=sorted(CAPTURE_FILES), default=1, help="4-frame sub-steps per step"
    )
    parser.add_argument(
        "--out", type=Path, help="output .npz path (default: the shipped file of --sub-steps)"
    )
    parser.add_argument("--gamma", type=float, default=0.9, help="discount of the returns compared")
    parser.add_argument(
        "--capture-steps", type=int, help="the reward's setting (default: the env's for --sub-steps)"
    )
    args = parser.parse_args()
    out = args.out or ASSETS / CAPTURE_FILES[args.sub_steps]
    if args.capture_steps is None:
        args.capture_steps = CAPTURE_STEPS_BY_SUB_STEPS[args.sub_steps]

    start = time.perf_counter()
    positions, steps, creators = search(args.sub_steps)
    searched = time.perf_counter() - start
    goal_set = load_goal_set(args.sub_steps)
    goals = goal_set.goals.astype(float)
    captures = real_captures(positions, steps, creators)
    graph_trying = best_trying(positions, steps, goals, args.gamma)
    arrays: dict[str, np.ndarray] = {}
    for tag, capture_steps in (("", args.capture_steps), ("_v0", 0)):
        env = gym.wrappers.TimeLimit(
            MsPacmanGoalEnv(
                obs_type="ram", n_example_points=0, capture_steps=capture_steps, sub_steps=args.sub_steps
            ),
            HORIZON,
        )
        best = capture_returns(captures, goals, capture_steps, args.gamma).argmax(0)
        capture_actions = np.full((len(goals), HORIZON), -1, np.int8)
        trying_actions = np.full((len(goals), HORIZON), -1, np.int8)
        capture, trying = [], []
        for g, goal in enumerate(goals):
            sequence = captures[best[g]][0]
            capture_actions[g, : len(sequence)] = sequence
            capture.append(replay(env, goal, capture_actions[g], args.gamma))
            # The graph's best path, unless the real game catches her on it: then the goal set's own
            # path, which the goal search found without a capture.
            candidates = [graph_trying[g], goal_set.goal_actions[g]]
            replays = [replay(env, goal, c, args.gamma) for c in candidates]
            if max(r[0] for r in replays if not r[1]) <= capture[-1][0]:
                # Where the capture's route is the better one, try it without the capture.
                for way in dodge(goal, sequence, args.sub_steps):
                    candidates.append(np.array(way + [-1] * (HORIZON - len(way)), np.int8))
                    replays.append(replay(env, goal, candidates[-1], args.gamma))
            pick = max((r[0], i) for i, r in enumerate(replays) if not r[1])[1]
            trying_actions[g] = candidates[pick]
            trying.append(replays[pick])
        capture, trying = np.array(capture), np.array(trying)
        if not tag:
            paper = [
                played_out(goal, capture_actions[g], args.sub_steps, args.gamma)
                for g, goal in enumerate(goals)
            ]
            arrays["capture_return_played_out"] = np.array([r for r, _ in paper])
            arrays["animation_steps"] = np.array([n for _, n in paper], np.int16)
            excess = capture[:, 0] - arrays["capture_return_played_out"]
            print(
                f"played out: {arrays['animation_steps'].min()}-{arrays['animation_steps'].max()} more "
                f"steps; charged - played-out return: min {excess.min():.3f}, max {excess.max():.3f}"
            )
        arrays |= {
            f"capture_actions{tag}": capture_actions,
            f"capture_return{tag}": capture[:, 0],
            f"trying_actions{tag}": trying_actions,
            f"trying_return{tag}": trying[:, 0],
        }
        margin = trying[:, 0] - capture[:, 0]
        print(
            f"capture_steps={capture_steps}: {len(captures)} captures, replayed as captures "
            f"{int(capture[:, 1].sum())}/{len(goals)}; trying - best capture: min {margin.min():.3f}, "
            f"goals where the capture pays more: {int((margin <= 0).sum())}"
        )
    with atomic_path(out, suffix=".npz") as tmp:
        np.savez_compressed(
            tmp,
            **arrays,
            goals_xy=goals.astype(np.int16),
            gamma=np.float64(args.gamma),
            capture_steps=np.int16(args.capture_steps),
            sub_steps=np.int16(args.sub_steps),
            graph_nodes=np.int64(sum(len(p) for p in positions)),
            graph_steps=np.int64(sum(len(s) for s in steps)),
        )
    print(f"search {searched:.1f} s, total {time.perf_counter() - start:.1f} s; wrote {out}")


if __name__ == "__main__":
    main()
