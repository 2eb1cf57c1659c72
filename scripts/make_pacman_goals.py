"""Derive a goal set of fe/MsPacmanGoal (v1; v2 with --sub-steps 3) by exploring the maze from its start.

A breadth-first search over emulator snapshots: from every newly reached position, each of the
four moves (UP, RIGHT, LEFT, DOWN) is tried for one agent step (``--sub-steps`` sub-steps of 4
frames, exactly as the environment's step plays them); a step on which
Ms. Pac-Man is caught is dropped, and a position reached for the first time keeps its snapshot.
The search ends when no step reaches a new position. Every explored position thus comes with a
concrete action sequence from the start state, saved as evidence and replayed by the tests.

Goals are a coarse-grid subsample of the explored set: the maze is cut into ``--cell``-pixel
squares, and each square gives the explored position nearest its centre, among positions that are
reachable within ``--max-steps`` agent steps, lie between the outer vertical corridors (leaving out
the side tunnels) and are farther than the success radius from the start. A seeded permutation
holds out ``--test-fraction`` of them.

Usage (seconds on one core)::

    nice python scripts/make_pacman_goals.py                 # v1, v0: fe_envs/assets/ms_pacman/goals.npz
    nice python scripts/make_pacman_goals.py --sub-steps 3   # v2: fe_envs/assets/ms_pacman/goals_v2.npz
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from fe_envs.envs.pacman_emulator import FRAME_SKIP, INTRO_FRAMES, PacmanEmulator
from fe_envs.envs.pacman_goals import GOAL_FILES

ASSETS = Path(__file__).resolve().parents[1] / "fe_envs" / "assets" / "ms_pacman"
MOVES = (1, 2, 3, 4)  # UP, RIGHT, LEFT, DOWN; NOOP only continues the current move
SUCCESS_RADIUS = 6
#: x of the outermost vertical corridors; beyond them lie only the wrap-around tunnels.
CORRIDOR_X = (18, 158)


def explore(emulator: PacmanEmulator, sub_steps: int = 1, max_depth: int = 500) -> tuple[np.ndarray, ...]:
    """Breadth-first search of positions reachable from the start state.

    Args:
        emulator: the emulator to search with (its state is changed).
        sub_steps: 4-frame sub-steps per agent step.
        max_depth: a safety bound on the number of BFS levels.

    Returns:
        ``(xy, depth, parent, action)``: positions (M, 2); the agent step on which each was first
        reached (M,); the position it was reached from (-1 for the start) and the action taken.
    """
    emulator.reset()
    xy = [emulator.position()]
    depth, parent, action = [0], [-1], [-1]
    index = {xy[0]: 0}
    frontier = [(emulator.clone(), 0)]
    for level in range(1, max_depth + 1):
        if not frontier:
            break
        next_frontier = []
        for state, node in frontier:
            for move in MOVES:
                emulator.restore(state)
                if emulator.agent_step(move, sub_steps):
                    continue
                position = emulator.position()
                if position in index:
                    continue
                index[position] = len(xy)
                xy.append(position)
                depth.append(level)
                parent.append(node)
                action.append(move)
                next_frontier.append((emulator.clone(), index[position]))
        frontier = next_frontier
    return (
        np.array(xy, dtype=np.int16),
        np.array(depth, dtype=np.int16),
        np.array(parent, dtype=np.int32),
        np.array(action, dtype=np.int8),
    )


def action_path(node: int, parent: np.ndarray, action: np.ndarray) -> list[int]:
    """The actions that lead from the start state to explored position ``node``."""
    path = []
    while parent[node] >= 0:
        path.append(int(action[node]))
        node = int(parent[node])
    return path[::-1]


def choose_goals(xy: np.ndarray, depth: np.ndarray, cell: int, max_steps: int) -> np.ndarray:
    """Indices of the explored positions nearest the centres of a ``cell``-pixel grid."""
    start = xy[0].astype(float)
    keep = (
        (depth <= max_steps)
        & (xy[:, 0] >= CORRIDOR_X[0])
        & (xy[:, 0] <= CORRIDOR_X[1])
        & (np.abs(xy - start).max(axis=1) > SUCCESS_RADIUS)
    )
    chosen: dict[tuple[int, int], tuple[float, int]] = {}
    for i in np.flatnonzero(keep):
        key = (int(xy[i, 0]) // cell, int(xy[i, 1]) // cell)
        centre = (np.array(key) + 0.5) * cell
        # Ties go to the position found first (fewer steps), so the choice is deterministic.
        score = float(np.abs(xy[i] - centre).sum())
        if key not in chosen or score < chosen[key][0]:
            chosen[key] = (score, int(i))
    return np.array(sorted(i for _, i in chosen.values()), dtype=np.int64)


def main() -> None:
    """Parse arguments, explore, choose and split the goals, and write the ``.npz`` file."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--sub-steps",
        type=int,
        choices=sorted(GOAL_FILES),
        default=1,
        help="4-frame sub-steps per agent step",
    )
    parser.add_argument(
        "--out", type=Path, help="output .npz path (default: the shipped file of --sub-steps)"
    )
    parser.add_argument("--cell", type=int, default=10, help="grid cell size in pixels")
    parser.add_argument("--max-steps", type=int, default=50, help="goals reachable within this")
    parser.add_argument("--test-fraction", type=float, default=0.25, help="share of held-out goals")
    parser.add_argument("--seed", type=int, default=0, help="seed of the train/test permutation")
    args = parser.parse_args()
    out = args.out or ASSETS / GOAL_FILES[args.sub_steps]

    t0 = time.perf_counter()
    xy, depth, parent, action = explore(PacmanEmulator(), args.sub_steps)
    goal_index = choose_goals(xy, depth, args.cell, args.max_steps)
    paths = np.full((len(goal_index), args.max_steps), -1, dtype=np.int8)
    for row, node in enumerate(goal_index):
        path = action_path(int(node), parent, action)
        paths[row, : len(path)] = path
    order = np.random.default_rng(args.seed).permutation(len(goal_index))
    test_mask = np.zeros(len(goal_index), dtype=bool)
    test_mask[order[: round(args.test_fraction * len(goal_index))]] = True
    wall = time.perf_counter() - t0

    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        out,
        explored_xy=xy,
        explored_steps=depth,
        start_xy=xy[0],
        goals_xy=xy[goal_index],
        goal_steps=depth[goal_index],
        goal_actions=paths,
        test_mask=test_mask,
        cell=np.int16(args.cell),
        max_steps=np.int16(args.max_steps),
        split_seed=np.int64(args.seed),
        intro_frames=np.int16(INTRO_FRAMES),
        frame_skip=np.int16(FRAME_SKIP),
        sub_steps=np.int16(args.sub_steps),
    )
    print(
        f"explored {len(xy)} positions (deepest {depth.max()} steps); "
        f"{len(goal_index)} goals: {int((~test_mask).sum())} train, {int(test_mask.sum())} test; "
        f"x in [{xy[goal_index, 0].min()}, {xy[goal_index, 0].max()}], "
        f"y in [{xy[goal_index, 1].min()}, {xy[goal_index, 1].max()}]; "
        f"{wall:.1f} s; wrote {out}"
    )


if __name__ == "__main__":
    main()
