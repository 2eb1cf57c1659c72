"""The shipped Ms. Pac-Man goal sets (``fe_envs/assets/ms_pacman/goals*.npz``) and the goal reward.

One goal set per agent-step length: ``goals.npz`` for steps of one 4-frame sub-step (v0, v1) and
``goals_v2.npz`` for the paper's three (v2). ``scripts/make_pacman_goals.py`` writes them;
``fe_envs/assets/ms_pacman/README.md`` says how.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from importlib import resources
from numbers import Integral
from typing import Any

import numpy as np

#: Positions enter the reward and the function data divided by this (the paper's scale).
POSITION_SCALE = 1.0 / 170.0
#: Success when the Chebyshev distance to the goal is at most this many pixels.
SUCCESS_RADIUS = 6.0
#: The shipped goal set of each agent-step length, in 4-frame sub-steps.
GOAL_FILES = {1: "goals.npz", 3: "goals_v2.npz"}


@dataclass(frozen=True)
class GoalSet:
    """The explored maze and the goals chosen from it; arrays are read-only, positions in pixels.

    Attributes:
        start: (2,) Ms. Pac-Man's position in the start state.
        explored: (M, 2) every position the breadth-first search reached.
        explored_steps: (M,) agent steps after which the search first reached each position.
        goals: (G, 2) the goals, a coarse-grid subsample of ``explored``.
        goal_steps: (G,) steps the stored path to each goal takes.
        goal_actions: (G, max_steps) a path from the start state to each goal, padded with -1.
        test_mask: (G,) True for held-out goals.
    """

    start: np.ndarray
    explored: np.ndarray
    explored_steps: np.ndarray
    goals: np.ndarray
    goal_steps: np.ndarray
    goal_actions: np.ndarray
    test_mask: np.ndarray

    def select(self, goal_set: str) -> np.ndarray:
        """The goals of ``"train"``, ``"test"`` or ``"all"``, (G', 2) float64 pixels."""
        mask = {
            "train": ~self.test_mask,
            "test": self.test_mask,
            "all": np.ones_like(self.test_mask),
        }
        return self.goals[mask[goal_set]].astype(np.float64)

    @property
    def maze_low(self) -> np.ndarray:
        """Lower corner (x, y) of the explored positions' box, which bounds explicit goals."""
        return self.explored.min(axis=0).astype(np.float64)

    @property
    def maze_high(self) -> np.ndarray:
        """Upper corner (x, y) of the explored positions' bounding box."""
        return self.explored.max(axis=0).astype(np.float64)

    @property
    def goal_low(self) -> np.ndarray:
        """Lower corner (x, y) of all goals' bounding box, over which function data is spread."""
        return self.goals.min(axis=0).astype(np.float64)

    @property
    def goal_high(self) -> np.ndarray:
        """Upper corner (x, y) of all goals' bounding box."""
        return self.goals.max(axis=0).astype(np.float64)


def goal_file(sub_steps: int) -> str:
    """The asset name of the goal set for agent steps of ``sub_steps`` 4-frame sub-steps.

    Raises:
        ValueError: if no goal set ships for that step length.
    """
    # A bool or a float would pass the dict look-up (True == 1, 3.0 == 3).
    if isinstance(sub_steps, bool) or not isinstance(sub_steps, Integral) or sub_steps not in GOAL_FILES:
        raise ValueError(
            f"sub_steps must be one of {tuple(GOAL_FILES)} (the step lengths a goal set ships for; "
            f"scripts/make_pacman_goals.py --sub-steps N derives one), got {sub_steps!r}"
        )
    return GOAL_FILES[int(sub_steps)]


@functools.lru_cache(maxsize=len(GOAL_FILES))
def load_goal_set(sub_steps: int = 1) -> GoalSet:
    """Loads the shipped goal set of agent steps of ``sub_steps`` 4-frame sub-steps, once per process.

    Raises:
        ValueError: if no goal set ships for that step length.
    """
    path = resources.files("fe_envs") / "assets" / "ms_pacman" / goal_file(sub_steps)
    with resources.as_file(path) as file, np.load(file, allow_pickle=False) as data:
        arrays = {
            "start": data["start_xy"],
            "explored": data["explored_xy"],
            "explored_steps": data["explored_steps"],
            "goals": data["goals_xy"],
            "goal_steps": data["goal_steps"],
            "goal_actions": data["goal_actions"],
            "test_mask": data["test_mask"],
        }
    for array in arrays.values():
        array.setflags(write=False)
    return GoalSet(**arrays)


def goal_reward(x: Any, y: Any, task_x: Any, task_y: Any) -> Any:
    """The dense goal reward, the one definition behind step rewards and function data.

    r(x, y) = -(|x - task_x| + |y - task_y|), positions and goal in pixels scaled by
    :data:`POSITION_SCALE`. Elementwise, so it takes Python floats (one step, cheaply) or arrays
    (example data, vectorised) alike.

    Args:
        x: scaled x position(s).
        y: scaled y position(s), broadcastable with ``x``.
        task_x: the scaled goal's x.
        task_y: the scaled goal's y.

    Returns:
        The reward(s), of the type and shape the inputs broadcast to.
    """
    return -(abs(x - task_x) + abs(y - task_y))
