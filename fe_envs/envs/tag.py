"""Partially observable tag against a league of runners (the paper's multi-agent experiment).

Two views of one game: `TagParallelEnv`, the PettingZoo game in which both players learn, and
`TagPOEnv` (`fe/TagPO-v0`, `fe/TagPO-v1`), the Gymnasium view of the ego tagger against a frozen
runner drawn from a shipped league at every reset.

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

import functools
from collections import deque
from collections.abc import Mapping
from numbers import Integral
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from fe_envs.envs._contract import (
    NO_TASK_CHANGE,
    STEP_BEFORE_RESET,
    TaskChanges,
    check_n_example_points,
    check_reset_options,
    spawn_generators,
)
from fe_envs.envs._render import HumanWindow
from fe_envs.envs._tag_parallel import RENDER_MODES, TagParallelEnv, env, parallel_env
from fe_envs.envs._tag_render import PATH_LENGTH, RENDER_FPS, draw_frame
from fe_envs.envs.tag_league import LEAGUE_FILES, load_league
from fe_envs.envs.tag_physics import ACTION_DIM, REWARD_SCALE, WALL, TagGame, validate_action

__all__ = ["ADVERSARY_SETS", "LEAGUE_VERSIONS", "TagParallelEnv", "TagPOEnv", "env", "parallel_env"]

ADVERSARY_SETS = ("train", "validation", "test", "all")
"""Values of `adversary_set`: the league's training, validation (league v2) or held-out runners, or all."""
LEAGUE_VERSIONS = tuple(LEAGUE_FILES)
"""Values of `league_version`: `"v0"`, `"v1"` and `"v2"` (`fe/TagPO-v0`, `-v1`, `-v2`)."""
EXAMPLE_INPUTS = ("uniform", "fixed")
"""Values of `example_inputs`: fresh uniform positions at every reset, or the same positions every time."""
FIXED_INPUTS_SEED = 20_240_721
"""Seed of the positions of `example_inputs="fixed"` (the same in every env and process)."""
_ENV_IDS = {"v0": "fe/TagPO-v0", "v1": "fe/TagPO-v1", "v2": "fe/TagPO-v2"}
_RESET_OPTIONS = ("adversary",)


@functools.lru_cache(maxsize=4)
def fixed_example_inputs(n: int) -> np.ndarray:
    """The `n` positions of `example_inputs="fixed"`, float32 `(n, 2)` in `[-1, 1]^2`, read-only.

    The first `n` draws of one seeded stream: the positions for `n` are the first `n` of any larger set.
    """
    x = np.random.default_rng(FIXED_INPUTS_SEED).uniform(-1.0, 1.0, (n, 2)).astype(np.float32)
    x.flags.writeable = False
    return x


class TagPOEnv(gym.Env[np.ndarray, np.ndarray], EzPickle):
    """The ego tagger against a frozen runner it cannot see.

    ## Description
    Partially observable 1-v-1 tag from "Zero-Shot Reinforcement Learning via Function Encoders"
    (Ingebrand et al., ICML 2024), on the physics of mpe2's `simple_tag` (one tagger, one runner,
    no obstacles). Neither player observes the other: each sees only its own position. The
    runner is a deterministic policy drawn from a league at every reset, so the ego can only do
    well if it identifies the runner from data, which `info["function_data"]` supplies: the
    runner's actions at many positions. Because the runner never sees the tagger either, a given
    runner traces the same path in every episode. The leagues are documented in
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
    `a[2] - a[1]`, so its agents move the mirrored way). As in Gymnasium's Box-action
    environments, values outside `[0, 1]` are clipped; actions of the wrong shape ("Action
    dimension mismatch") or with NaN or infinite values raise `ValueError` (mpe2 accepts
    anything). `step` before `reset` raises `RuntimeError`, and so does `step` on a copy made with
    `pickle` or `copy.deepcopy` (only the constructor arguments are copied).

    ## Observation Space
    `Box(-0.9, 0.9, (2,), float32)`: the tagger's own position `(x, y)`.

    ## Rewards
    Dense, `-0.1 * |tagger - runner|` after each step, with no bonus for a tag. Returns over an
    episode lie in about `[-12.7, 0]`; the league README lists reference returns per runner
    (`league_stats_v1.json` for every runner of league v1).

    ## Starting State
    Both players at rest at `(0, 0)`. The runner is drawn uniformly from `adversary_set` with
    `self.np_random` (seeded by `reset(seed=...)`), unless `reset(options={"adversary": i})`
    names league index `i`, which must belong to `adversary_set` (`"all"` admits every
    runner): an index outside it raises `ValueError` rather than silently leaking held-out
    runners into training or mixing up set positions with league indices.

    ## Episode End
    Nothing terminates an episode. The registration truncates it after 50 steps
    (`max_episode_steps`); both leagues were trained on 50-step games from the centre and from
    random positions.

    ## Perturbing Function
    What varies is the runner's policy `pi: position (2,) -> action (5,)`, one member `L` of the
    league of `league_version`:

    | `league_version` | id | runners | training (`adversary_set="train"`) | held out (`"test"`) | league indices |
    |---|---|---|---|---|---|
    | `"v0"` | `fe/TagPO-v0` | 16 | 11 | 5 | held out: 1, 6, 8, 13, 15 |
    | `"v1"` | `fe/TagPO-v1` | 145 | 121 | 24 | training first, held out last: 121 to 144 |
    | `"v2"` | `fe/TagPO-v2` | 233 | 169 | 48 | training, then validation 169 to 184, held out 185 to 232 |

    v0's runners differ by region (a cell of a 4 x 4 grid) and pull towards it; v1's by a region
    anywhere in the arena, a pull and a preferred sense of turning, and no held-out runner of v1
    is close to a training runner or to a rotated or mirrored copy of one (the README's mirror
    rule). v2 holds six held-out orbits (archetypes) instead of three, and two validation orbits
    (16 runners, `adversary_set="validation"`) that obey the same rule: choices (an encoder setting, a
    learning rate) are made on them, and the held-out runners are evaluated once, after. `info`
    carries, as fresh float32 arrays:

    - on reset, `info["function_data"] = {"x": (N, 2), "y": (N, 5)}`: `N` positions uniform
      in `[-1, 1]^2` and the runner's actions there (one batched evaluation). The positions come
      from a generator spawned from the reset seed (fresh OS entropy if the env was never seeded),
      separate from the one that draws runners, so the sequence of runners does not depend on `N`.
      With `example_inputs="fixed"` the positions are the same at every reset (drawn once from
      `FIXED_INPUTS_SEED`; the first `N` of a larger set), so an encoder computes its basis there once
      (`FunctionEncoder.fixed_inputs`, which the wrappers use by themselves) and 10,000 examples cost
      milliseconds a reset. Absent when `n_example_points=0`.
    - on every step, `info["function_sample"] = {"x": (2,), "y": (5,)}`: the runner's position
      when it acted and its action.
    - on reset and step, `info["task"]`: one-hot of the runner's league index, shape `(L,)`
      (`(16,)` for v0, `(145,)` for v1, `(233,)` for v2), and `info["adversary_id"]`: that index as an `int`.
    - with `task_change_every` or `task_change_rate`, on the step whose runner is the first new
      one, `info["task_change"] = {"step": int, "task": float32 (L,)}`: the step's number in the
      episode (1 for the first step after reset) and the new runner's one-hot (the key is absent
      on every other step). That step's `function_sample`, `task` and `adversary_id` are the new
      runner's; the reset's `function_data` describe the runner of the steps before the first
      switch (`self.league.actions(i, x)` gives any runner's actions).

    Within an episode the runner is fixed unless `task_change_every` (a schedule: the runner is
    switched before steps N + 1, 2N + 1, ...) or `task_change_rate` (before each step after the
    first with that probability) is given. The new runner is drawn uniformly from the other
    runners of `adversary_set` (never the one it replaces), from a stream spawned from the
    reset's seed apart from those of the reset's runner and examples: the episodes' first
    runners and examples are those of the same seed without the option, and the switches replay
    from `reset(seed=...)`. Both players keep their positions and velocities over a switch.

    ## Arguments
    | Parameter | Type | Default | Description |
    |---|---|---|---|
    | `adversary_set` | `str` | `"train"` | Runners to draw from: `"train"`, `"validation"` (league v2 only), `"test"` or `"all"`. |
    | `n_example_points` | `int` | `10_000` | `N` of `info["function_data"]`, at most 1 000 000 (16 MB); `0` turns it off. |
    | `render_mode` | `str` or `None` | `None` | `"rgb_array"`: `render()` returns a 256 x 256 picture of the arena (walls grey, tagger red, runner blue with its last 20 positions as a line); `"human"`: the same picture in a pygame window, at 10 frames per second. |
    | `league_version` | `str` | `"v0"` | The league played: `"v0"`, `"v1"` or `"v2"` (see the table above). |
    | `example_inputs` | `str` | `"uniform"` | `"uniform"`: new example positions at every reset; `"fixed"`: the same positions at every reset. |
    | `task_change_every` | `int` or `None` | `None` | switch the runner within an episode every N steps, 1 to 10⁹ (None: never) |
    | `task_change_rate` | `float` | `0.0` | switch the runner before each step after the first with this probability, in [0, 1] (0: never; exclusive with `task_change_every`) |

    ## Registered Configurations
    - `fe/TagPO-v0`: `TagPOEnv()` with `max_episode_steps=50`. Other sets through keyword
      arguments, e.g. `gym.make("fe/TagPO-v0", adversary_set="test")`.
    - `fe/TagPO-v1`: `TagPOEnv(league_version="v1")` with `max_episode_steps=50`.
    - `fe/TagPO-v2`: `TagPOEnv(league_version="v2")` with `max_episode_steps=50`.

    ## Version History
    - v0: Initial version: 16-runner league (11 train, 5 test) evolved by
      `scripts/train_league.py`. Later, without changing any rollout of valid inputs: actions
      outside `[0, 1]` are clipped instead of rejected; `render_mode` `"rgb_array"` and `"human"`;
      `n_example_points` above 1 000 000 is refused.
      Since v1 exists, v0 keeps its league file, runners, split and shipped encoder (`tag_po.pt`):
      every v0 rollout is what it was; only `gym.make("fe/TagPO-v0")` now logs Gymnasium's
      deprecation warning that a newer version exists. The `task_change_every` and
      `task_change_rate` options (the runner switched within an episode, off by default) and
      `info["task_change"]` added.
    - v1: league v1 (145 runners: 121 training, 24 held out, chosen so that no held-out runner is
      a near-copy of a training runner or of its mirror image), large enough to test runners
      never trained against, with its own encoder (`tag_po_v1.pt`). Same game, physics, spaces
      and rewards as v0; `info["task"]` has shape `(145,)`. Later, without changing any rollout
      of valid inputs: the `task_change_every` and `task_change_rate` options (off by default);
      the `example_inputs` option (default `"uniform"`, as before). Since v2 exists,
      `gym.make("fe/TagPO-v1")` logs Gymnasium's deprecation warning that a newer version exists;
      every v1 rollout is what it was.
    - v2: league v2 (six held-out orbits, two validation orbits, `adversary_set="validation"`), with
      its own encoder (`tag_po_v2.pt`). Same game, physics, spaces and rewards as v1;
      `info["task"]` has shape `(233,)`.

    Args:
        adversary_set: Which runners `reset` draws from.
        n_example_points: Number of (position, action) examples in `info["function_data"]`.
        render_mode: `None`, `"rgb_array"` or `"human"`.
        league_version: Which shipped league the runners come from.
        task_change_every: Steps between switches of the runner within an episode (None: never).
        task_change_rate: Probability of a switch before each step after the first (0: never).
        example_inputs: Where the examples are: `"uniform"` or `"fixed"` positions.

    Raises:
        ValueError: If `adversary_set` is not one of `ADVERSARY_SETS` (or is `"validation"` for a
            league without validation runners), `league_version` not one of `LEAGUE_VERSIONS`,
            `example_inputs` not one of `EXAMPLE_INPUTS`, `n_example_points` is not a non-negative integer,
            `render_mode` is not in `metadata["render_modes"]`, `task_change_every` is not a
            whole number from 1 to 10⁹, `task_change_rate` not a number in [0, 1], or both are
            given.
    """

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}

    def __init__(
        self,
        adversary_set: str = "train",
        n_example_points: int = 10_000,
        render_mode: str | None = None,
        league_version: str = "v0",
        task_change_every: int | None = None,
        task_change_rate: float = 0.0,
        example_inputs: str = "uniform",
    ) -> None:
        if example_inputs not in EXAMPLE_INPUTS:
            raise ValueError(f"expected example_inputs in {EXAMPLE_INPUTS}, received {example_inputs!r}")
        if adversary_set not in ADVERSARY_SETS:
            raise ValueError(f"expected adversary_set in {ADVERSARY_SETS}, received {adversary_set!r}")
        if league_version not in LEAGUE_VERSIONS:
            raise ValueError(f"expected league_version in {LEAGUE_VERSIONS}, received {league_version!r}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"expected render_mode in {(None, *RENDER_MODES)}, received {render_mode!r}")
        self.task_changes = TaskChanges(task_change_every, task_change_rate)
        EzPickle.__init__(
            self,
            adversary_set=adversary_set,
            n_example_points=n_example_points,
            render_mode=render_mode,
            league_version=league_version,
            task_change_every=task_change_every,
            task_change_rate=task_change_rate,
            example_inputs=example_inputs,
        )
        self.example_inputs = example_inputs
        self.adversary_set = adversary_set
        self.league_version = league_version
        self.n_example_points = check_n_example_points(n_example_points)
        self.render_mode = render_mode
        self.league = load_league(league_version)
        self.adversary_ids: tuple[int, ...] = {
            "train": self.league.train_ids,
            "validation": self.league.validation_ids,
            "test": self.league.test_ids,
            "all": tuple(range(self.league.size)),
        }[adversary_set]
        if not self.adversary_ids:
            raise ValueError(
                f"league {league_version} has no {adversary_set} runners; validation runners are in league "
                "v2 (fe/TagPO-v2)"
            )
        self.observation_space = spaces.Box(-WALL, WALL, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Box(0.0, 1.0, shape=(ACTION_DIM,), dtype=np.float32)
        # The space info["task"] lies in (every fe_envs env declares one; the oracle wrapper reads it).
        self.task_space = spaces.Box(0.0, 1.0, shape=(self.league.size,), dtype=np.float32)
        self._game = TagGame()
        self._adversary: int | None = None
        self._example_rng: np.random.Generator | None = None
        self._change_rng: np.random.Generator | None = None
        self._steps = 0
        self._next_change = NO_TASK_CHANGE
        # The runner's latest positions, kept only when rendering.
        self._runner_path: deque[np.ndarray] = deque(maxlen=PATH_LENGTH)
        self._window = HumanWindow(_ENV_IDS[league_version], RENDER_FPS, scale=2)  # opens on the first frame

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts an episode against a runner from `adversary_set`.

        Args:
            seed: Seeds the runner draws, the example positions and the switches.
            options: `{"adversary": i}` plays league runner `i` (`None` draws one).

        Returns:
            The tagger's position and the info described in the class docstring.

        Raises:
            ValueError: If `options` has unknown keys or names a runner outside `adversary_set`.
        """
        requested = self._requested_adversary(options)
        super().reset(seed=seed)
        if seed is not None or self._example_rng is None:
            # Child 0 is the examples' stream with or without the second, the switches' (spawn keys).
            self._example_rng, self._change_rng = spawn_generators(seed, 2)
        if requested is None:
            requested = self.adversary_ids[int(self.np_random.integers(len(self.adversary_ids)))]
        self._adversary = requested
        self._game.reset()
        self._runner_path.clear()
        self._steps = 0
        self._next_change = self.task_changes.next_change(1, self._change_rng)
        info = self._task_info()
        if self.n_example_points:
            if self.example_inputs == "fixed":
                x = fixed_example_inputs(self.n_example_points).copy()
            else:
                x = self._example_rng.uniform(-1.0, 1.0, (self.n_example_points, 2)).astype(np.float32)
            info["function_data"] = {"x": x, "y": self.league.actions(requested, x)}
        if self.render_mode == "human":
            self.render()
        return self._observation(), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Moves the tagger by `action` and the runner by its policy.

        Args:
            action: 5 numbers, clipped to `[0, 1]`.

        Returns:
            `(observation, reward, terminated, truncated, info)`; see the class docstring.

        Raises:
            ValueError: If `action` is not 5 finite numbers.
            RuntimeError: If called before `reset` (a pickled or deep-copied environment included).
        """
        if self._adversary is None:
            raise RuntimeError(STEP_BEFORE_RESET)
        tagger_action = validate_action(action)
        self._steps += 1
        change = self._switch_runner() if self._steps == self._next_change else None
        runner_pos = self._game.pos[1].astype(np.float32)
        runner_action = self.league.actions(self._adversary, runner_pos[None])[0]
        if self.render_mode is not None:
            self._runner_path.append(self._game.pos[1].copy())
        gap = self._game.step(tagger_action, runner_action.astype(np.float64))
        info = self._task_info()
        info["function_sample"] = {"x": runner_pos, "y": runner_action}
        if change is not None:
            info["task_change"] = change
        if self.render_mode == "human":
            self.render()
        return self._observation(), -REWARD_SCALE * gap, False, False, info

    def render(self) -> np.ndarray | None:
        """The picture of the game for `"rgb_array"` (uint8 `(256, 256, 3)`); shows it for `"human"`.

        Returns `None` for `"human"` and when no `render_mode` was given.
        """
        if self.render_mode is None:
            gym.logger.warn(
                f'render() needs a render_mode, e.g. gym.make("{_ENV_IDS[self.league_version]}", '
                'render_mode="rgb_array")'
            )
            return None
        frame = draw_frame(self._game.pos[0], self._game.pos[1], self._runner_path)
        if self.render_mode == "rgb_array":
            return frame
        self._window.show(frame)
        return None

    def close(self) -> None:
        """Closes the `"human"` window, if one is open."""
        self._window.close()

    def _requested_adversary(self, options: Mapping[str, Any] | None) -> int | None:
        index = check_reset_options(options, _RESET_OPTIONS).get("adversary")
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

    def _switch_runner(self) -> dict[str, Any]:
        """Draws another runner of `adversary_set` (the switches' stream), schedules the next switch."""
        assert self._adversary is not None and self._change_rng is not None
        others = [i for i in self.adversary_ids if i != self._adversary] or [self._adversary]
        self._adversary = others[int(self._change_rng.integers(len(others)))]
        self._next_change = self.task_changes.next_change(self._steps, self._change_rng)
        return {"step": self._steps, "task": self._task_info()["task"]}

    def _task_info(self) -> dict[str, Any]:
        assert self._adversary is not None
        task = np.zeros(self.league.size, dtype=np.float32)
        task[self._adversary] = 1.0
        return {"task": task, "adversary_id": self._adversary}

    def _observation(self) -> np.ndarray:
        return self._game.pos[0].astype(np.float32)
