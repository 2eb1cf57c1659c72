"""Partially observable tag against a league of runners (the paper's multi-agent experiment).

Two views of one game: `TagParallelEnv`, the PettingZoo game in which both players learn, and
`TagPOEnv` (`fe/TagPO-v0`), the Gymnasium view of the ego tagger against a frozen runner drawn
from the shipped league at every reset.

Example:
    >>> import gymnasium as gym
    >>> import fe_envs
    >>> env = gym.make("fe/TagPO-v0", n_example_points=100)
    >>> obs, info = env.reset(seed=0)
    >>> obs, info["adversary_id"] in env.unwrapped.adversary_ids
    (array([0., 0.], dtype=float32), True)
    >>> info["function_data"]["x"].shape, info["function_data"]["y"].shape
    ((100, 2), (100, 5))
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> sorted(info["function_sample"]), info["task"].shape
    (['x', 'y'], (16,))
"""

from __future__ import annotations

from collections.abc import Mapping
from numbers import Integral
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from fe_envs.envs._tag_league import default_league
from fe_envs.envs._tag_parallel import TagParallelEnv, parallel_env
from fe_envs.envs._tag_physics import ACTION_DIM, REWARD_SCALE, WALL, TagGame, validate_action

__all__ = ["ADVERSARY_SETS", "TagParallelEnv", "TagPOEnv", "parallel_env"]

ADVERSARY_SETS = ("train", "test", "all")
"""Values of `adversary_set`: the league's training runners, its held-out runners, or both."""
_RESET_OPTIONS = ("adversary",)


class TagPOEnv(gym.Env[np.ndarray, np.ndarray], EzPickle):
    """The ego tagger against a frozen runner it cannot see.

    ## Description
    Partially observable 1-v-1 tag from "Zero-Shot Reinforcement Learning via Function Encoders"
    (Ingebrand et al., ICML 2024), on the physics of mpe2's `simple_tag` (one tagger, one runner,
    no obstacles). Neither player observes the other: each sees only its own position. The
    runner is a deterministic policy drawn from a league at every reset, so the ego can only do
    well if it identifies the runner from data, which `info["function_data"]` supplies: the
    runner's actions at many positions. Because the runner never sees the tagger either, a given
    runner traces the same path in every episode. The league is documented in
    `fe_envs/assets/tag/README.md`; the two-player game is `TagParallelEnv`.

    The physics is a numpy reimplementation of mpe2's `World` integrator (checked against it
    value for value in the tests): per step of 0.1 s the position moves by the old velocity, the
    velocity is damped by 0.25, pushed by the force (unit mass) and capped at the maximum speed.
    Hard walls then clamp each coordinate to `±0.9` and zero that velocity component. Tagger:
    acceleration 3.0, maximum speed 1.0, radius 0.075; runner: 3.5, 1.1, 0.05. The players pass
    through each other (no contact force, as in the paper's variant).

    ## Action Space
    `Box(0, 1, (5,), float32)`: intensities `(no-op, +x, -x, +y, -y)`. The force is
    `3.0 * (a[1] - a[2], a[3] - a[4])`, the paper's sign convention (mpe2 1.1 uses
    `a[2] - a[1]`, so its agents move the mirrored way). Actions of the wrong shape, with
    non-finite values or values outside `[0, 1]` raise `ValueError` (mpe2 accepts anything).

    ## Observation Space
    `Box(-0.9, 0.9, (2,), float32)`: the tagger's own position `(x, y)`.

    ## Rewards
    Dense, `-0.1 * |tagger - runner|` after each step, with no bonus for a tag. Returns over an
    episode lie in about `[-12.7, 0]`; the league README lists reference returns per runner.

    ## Starting State
    Both players at rest at `(0, 0)`. The runner is drawn uniformly from `adversary_set` with
    `self.np_random` (seeded by `reset(seed=...)`), unless `reset(options={"adversary": i})`
    names league index `i`, which must belong to `adversary_set` (`"all"` admits every
    runner): an index outside it raises `ValueError` rather than silently leaking held-out
    runners into training or mixing up set positions with league indices.

    ## Episode End
    Nothing terminates an episode. The registration truncates it after 50 steps
    (`max_episode_steps`); the league was trained on 50-step games from the centre and from
    random positions.

    ## Perturbing Function
    What varies is the runner's policy `pi: position (2,) -> action (5,)`, one of 16 league
    members: 11 for training (`adversary_set="train"`), 5 held out (`"test"`). `info`
    carries, as fresh float32 arrays:

    - on reset, `info["function_data"] = {"x": (N, 2), "y": (N, 5)}`: `N` positions uniform
      in `[-1, 1]^2` and the runner's actions there (one batched evaluation). The positions come
      from a generator spawned from the reset seed (fresh OS entropy if the env was never seeded),
      separate from the one that draws runners, so the sequence of runners does not depend on `N`. Absent when `n_example_points=0`.
    - on every step, `info["function_sample"] = {"x": (2,), "y": (5,)}`: the runner's position
      when it acted and its action.
    - on reset and step, `info["task"]`: one-hot of the runner's league index, shape `(16,)`,
      and `info["adversary_id"]`: that index as an `int`.

    ## Arguments
    | Parameter | Type | Default | Description |
    |---|---|---|---|
    | `adversary_set` | `str` | `"train"` | Runners to draw from: `"train"`, `"test"` or `"all"`. |
    | `n_example_points` | `int` | `10_000` | `N` of `info["function_data"]`; `0` turns it off. |

    ## Registered Configurations
    - `fe/TagPO-v0`: `TagPOEnv()` with `max_episode_steps=50`. Other sets through keyword
      arguments, e.g. `gym.make("fe/TagPO-v0", adversary_set="test")`.

    ## Version History
    - v0: Initial version: 16-runner league (11 train, 5 test) evolved by
      `scripts/train_league.py`.

    Args:
        adversary_set: Which runners `reset` draws from.
        n_example_points: Number of (position, action) examples in `info["function_data"]`.

    Raises:
        ValueError: If `adversary_set` is not one of `ADVERSARY_SETS` or `n_example_points` is
            not a non-negative integer.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, adversary_set: str = "train", n_example_points: int = 10_000) -> None:
        if adversary_set not in ADVERSARY_SETS:
            raise ValueError(f"expected adversary_set in {ADVERSARY_SETS}, received {adversary_set!r}")
        if (
            isinstance(n_example_points, bool)
            or not isinstance(n_example_points, Integral)
            or n_example_points < 0
        ):
            raise ValueError(f"expected n_example_points to be an int >= 0, received {n_example_points!r}")
        EzPickle.__init__(self, adversary_set=adversary_set, n_example_points=n_example_points)
        self.adversary_set = adversary_set
        self.n_example_points = int(n_example_points)
        self.league = default_league()
        self.adversary_ids: tuple[int, ...] = {
            "train": self.league.train_ids,
            "test": self.league.test_ids,
            "all": tuple(range(self.league.size)),
        }[adversary_set]
        self.observation_space = spaces.Box(-WALL, WALL, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Box(0.0, 1.0, shape=(ACTION_DIM,), dtype=np.float32)
        # The space info["task"] lies in (every fe_envs env declares one; the oracle wrapper reads it).
        self.task_space = spaces.Box(0.0, 1.0, shape=(self.league.size,), dtype=np.float32)
        self._game = TagGame()
        self._adversary: int | None = None
        self._example_rng: np.random.Generator | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts an episode against a runner from `adversary_set`.

        Args:
            seed: Seeds both the runner draws and the example positions.
            options: `{"adversary": i}` plays league runner `i` (`None` draws one).

        Returns:
            The tagger's position and the info described in the class docstring.

        Raises:
            ValueError: If `options` has unknown keys or names a runner outside `adversary_set`.
        """
        super().reset(seed=seed)
        if seed is not None:
            child = np.random.SeedSequence(seed).spawn(1)[0]
            self._example_rng = np.random.default_rng(child)
        elif self._example_rng is None:
            self._example_rng = np.random.default_rng()
        requested = self._requested_adversary(options)
        if requested is None:
            requested = self.adversary_ids[int(self.np_random.integers(len(self.adversary_ids)))]
        self._adversary = requested
        self._game.reset()
        info = self._task_info()
        if self.n_example_points:
            x = self._example_rng.uniform(-1.0, 1.0, (self.n_example_points, 2)).astype(np.float32)
            info["function_data"] = {"x": x, "y": self.league.actions(requested, x)}
        return self._observation(), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Moves the tagger by `action` and the runner by its policy.

        Args:
            action: 5 numbers in `[0, 1]`.

        Returns:
            `(observation, reward, terminated, truncated, info)`; see the class docstring.

        Raises:
            ValueError: If `action` is not 5 finite numbers in `[0, 1]`.
            RuntimeError: If called before `reset`.
        """
        if self._adversary is None:
            raise RuntimeError("call reset() before step()")
        tagger_action = validate_action(action)
        runner_pos = self._game.pos[1].astype(np.float32)
        runner_action = self.league.actions(self._adversary, runner_pos[None])[0]
        gap = self._game.step(tagger_action, runner_action.astype(np.float64))
        info = self._task_info()
        info["function_sample"] = {"x": runner_pos, "y": runner_action}
        return self._observation(), -REWARD_SCALE * gap, False, False, info

    def _requested_adversary(self, options: Mapping[str, Any] | None) -> int | None:
        if not options:
            return None
        unknown = sorted(set(options) - set(_RESET_OPTIONS))
        if unknown:
            raise ValueError(f"expected reset options among {_RESET_OPTIONS}, received {unknown}")
        index = options.get("adversary")
        if index is None:
            return None
        if isinstance(index, bool) or not isinstance(index, Integral):
            raise ValueError(f"expected options['adversary'] to be an int, received {index!r}")
        if int(index) not in self.adversary_ids:
            raise ValueError(
                f"expected options['adversary'] to be a league index in adversary_set="
                f"{self.adversary_set!r}, i.e. one of {list(self.adversary_ids)}, received "
                f"{index}; use adversary_set='all' to play any runner"
            )
        return int(index)

    def _task_info(self) -> dict[str, Any]:
        assert self._adversary is not None
        task = np.zeros(self.league.size, dtype=np.float32)
        task[self._adversary] = 1.0
        return {"task": task, "adversary_id": self._adversary}

    def _observation(self) -> np.ndarray:
        return self._game.pos[0].astype(np.float32)
