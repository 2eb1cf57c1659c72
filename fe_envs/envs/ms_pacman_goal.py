"""Goal-reward Ms. Pac-Man (``fe/MsPacmanGoal-v2``, v1, v0): reach a goal position in the maze."""

from __future__ import annotations

import math
from numbers import Real
from typing import Any, Literal

import cv2
import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from fe_envs.envs._contract import (
    STEP_BEFORE_RESET,
    check_n_example_points,
    check_reset_options,
    check_size,
    spawn_generators,
)
from fe_envs.envs._render import HumanWindow
from fe_envs.envs.pacman_emulator import (
    ACTION_NAMES,
    SCREEN_SHAPE,
    SPRITE_OFFSET,
    PacmanEmulator,
)
from fe_envs.envs.pacman_goals import (
    POSITION_SCALE,
    SUCCESS_RADIUS,
    goal_file,
    goal_reward,
    load_goal_set,
)

__all__ = ["MsPacmanGoalEnv"]

FRAME_SIZE = 84
FRAME_STACK = 4
CROP_ROWS = 170  # the maze; below it are the score and the lives
DEATH_PENALTY = -1.0
#: v1: a capture also costs the capture point's dense reward this many more times (see Rewards).
CAPTURE_STEPS = 20
#: v2: the paper's agent step, three 4-frame sub-steps (12 frames).
PAPER_SUB_STEPS = 3
#: The default capture_steps of each step length: the agent steps the death animation lasts (75-81
#: frames from the capture to the lost life): 19-21 steps of 4 frames (v1 charges 20), 6-7 of 12.
CAPTURE_STEPS_BY_SUB_STEPS = {1: CAPTURE_STEPS, PAPER_SUB_STEPS: 7}
MAX_CAPTURE_STEPS = 10_000
GOAL_BONUS = 1.0
GOAL_RGB = (255, 0, 255)  # a colour the game never draws
RESET_OPTIONS = ("goal",)


class MsPacmanGoalEnv(gym.Env[np.ndarray, np.int64], EzPickle):
    """## Description

    Ms. Pac-Man as a multi-task goal-reaching problem, after the goal-reward experiment of
    Ingebrand et al., "Zero-Shot Reinforcement Learning via Function Encoders" (ICML 2024). Each
    episode draws a goal position in the maze; the reward is the negative L1 distance from
    Ms. Pac-Man to it. The agent is not told the goal: it has to infer it from example rewards
    (`info["function_data"]`), which a function encoder turns into a task representation. Ghosts
    move as in the game and end the episode when they catch her. The game runs in ale-py's Arcade
    Learning Environment, one instance per environment.

    ## Action Space

    `Discrete(5)`: 0 NOOP (keep going), 1 UP, 2 RIGHT, 3 LEFT, 4 DOWN. Each action is held for one
    agent step of `sub_steps` sub-steps of 4 emulator frames: 12 frames in v2 (the paper's code, whose
    frame stack repeats its 4-frame step three times), 4 in v1 and v0. Anything outside the space
    raises `ValueError`. `step` before `reset` raises `RuntimeError`, and so does `step` on a copy
    made with `pickle` or `copy.deepcopy` (only the constructor arguments are copied, so a copy
    starts without an episode).

    ## Observation Space

    - `obs_type="pixels"` (default): `Box(0, 255, (4, 84, 84), uint8)`, the paper's preprocessing:
      one frame per 4-frame sub-step, the grayscale screen max-pooled over its last two frames,
      cropped to rows 0:170 (the maze), resized with `cv2.INTER_AREA`; the last 4 such frames
      stacked, oldest first. Each sub-step pushes its frame, as the paper's frame stack does, so a
      12-frame step (v2) pushes three and keeps the newest frame of the step before. At reset the
      first frame fills all 4 slots.
    - `obs_type="ram"`: `Box(0, 255, (128,), uint8)`, the console RAM after the step, for
      CPU-scale runs. Ms. Pac-Man's position is `(ram[10], ram[16])`.

    ## Rewards

    Positions are in pixels: x = `ram[10]` (rightwards), y = `ram[16]` (downwards). One unit is one
    screen pixel; the sprite's centre is drawn at about (x - 8.5, y + 5.5), one frame late. The
    reward, the success test and the position are read once per agent step, after its last sub-step
    (the paper's goal wrapper sits outside its frame stack); the game's own score, which that stack
    sums over the sub-steps before the goal wrapper replaces it, plays no part. With p the position
    after the step and g the goal, both divided by 170,

        r = -|p - g|_1 + 1[success] - 1[caught] (1 + capture_steps |p - g|_1),

    where success means a Chebyshev distance of at most 6 px to the goal without being caught.
    Being caught wins when both happen on the same step. A capture costs the dense reward of the
    capture point `capture_steps` more times: as if she stood there through the frozen steps the
    game takes before it takes the life (the paper's code played them out: the life goes 75-81
    frames after the capture, 6-7 more steps of 12 frames, each paying the frozen point's dense
    reward, the last also -1). The default is that length: 7 at 12-frame steps (v2), 20 at 4-frame
    steps (v1). It is charged undiscounted on the capture step, so for any discount it weighs at
    least as much as those steps would; with `capture_steps=0` (v0), being caught early was worth
    more than a long way to a far goal. `scripts/make_pacman_captures.py` searches the game for the
    best capture of every goal, and the tests replay it against the best path found to the goal:
    with gamma = 0.9 the path's return is the higher for every shipped goal, at v1 and at v2. The
    dense term is the function of the Perturbing Function section (the reward holds exactly the
    float32 value of `info["function_sample"]["y"]` plus the terminal terms); the +1 and -1 are not
    part of it.

    ## Starting State

    Every episode starts from the same emulator state: 264 no-op frames after the game's reset, the
    last frame of the intro tune, during which the joystick is ignored, so the first step's action
    is the first that moves her. Ms. Pac-Man is at (88, 98), the ghosts at their starting places.
    Only the goal differs between episodes.

    ## Episode End

    - Termination on success (Chebyshev distance <= 6 px from the goal), unless `end_on_success=False`
      (the paper's training episodes: they end only on a capture or the time limit, and every step
      within 6 px of the goal pays the +1).
    - Termination when Ms. Pac-Man is caught: on the frame the death animation starts (RAM byte 39
      enters 73..83), 75-81 frames (about 20 steps of 4 frames, 6-7 of 12) before the game takes the
      life, or on a lost life, whichever comes first. The step ends at that frame (its remaining
      sub-steps are not played).
    - Truncation after 50 agent steps by the registered `TimeLimit` (600 frames in v2, 200 in v1).
      Every shipped goal has a stored path of at most 50 steps.

    ## Perturbing Function

    The goal g = (x, y) in pixels, and with it the reward function r(p) = -|p - g|_1 / 170. Goals
    are drawn uniformly with `self.np_random` from a shipped set of reachable maze positions, one set
    per step length, each split into training and held-out goals by the same rule:

    | step | goals | train / held-out | x | y | explicit goals: x, y |
    |---|---|---|---|---|---|
    | 4 frames (v1, v0) | 144 | 108 / 36 | [18, 158] | [2, 158] | [12, 171], [2, 158] |
    | 12 frames (v2) | 150 | 112 / 38 | [18, 158] | [2, 158] | [12, 171], [2, 158] |

    `reset(options={"goal": (x, y)})` sets any goal inside the explored maze's bounding box (the
    last column), reachable or not: an unreachable goal simply never succeeds.
    `scripts/make_pacman_goals.py` derived the sets; `fe_envs/assets/ms_pacman/README.md` says how.

    `info` on reset and on every step:

    - `"task"`: float32 (2,), the goal scaled by 1/170; `"goal"`: float32 (2,), the goal in
      pixels; `"position"`: float32 (2,), Ms. Pac-Man's position in pixels.
    - `"distance"`: float, the Chebyshev distance to the goal in pixels; `"is_success"`: bool,
      distance <= 6 (on a step, and not caught); `"caught"`: bool, whether she was caught.
    - `"function_sample"`: `{"x": float32 (2,), "y": float32 (1,)}`, her scaled position and the
      dense reward there.

    On reset only, unless `n_example_points=0`, `"function_data"`: `{"x": float32 (N, 2),
    "y": float32 (N, 1)}`, scaled positions and the dense reward at each. By default the paper's
    100 x 100 grid over the bounding box of all goals (x varying fastest); with
    `function_data="random"`, N uniform positions in that box from a generator spawned from the
    reset seed, apart from the goal draws (the goal sequence does not depend on N).

    ## Arguments

    | Parameter | Type | Default | Description |
    |---|---|---|---|
    | `obs_type` | `"pixels"`, `"ram"` | `"pixels"` | stacked 84 x 84 frames or the RAM |
    | `goal_set` | `"train"`, `"test"`, `"all"` | `"train"` | which shipped goals are drawn |
    | `function_data` | `"grid"`, `"random"` | `"grid"` | layout of the example positions |
    | `n_example_points` | `int` | `10_000` | N (a square for `"grid"`), at most 1 000 000; 0 = no data |
    | `repeat_action_probability` | `float` | `0.0` | sticky actions (ALE v5 rule), [0, 1) |
    | `render_mode` | `"rgb_array"`, `"human"`, `None` | `None` | `render()` gives the RGB screen with the goal drawn; `"human"` shows it in a pygame window |
    | `sub_steps` | `int` | `1` | 4-frame sub-steps per agent step: 1 (v1, v0) or 3 (v2, the paper's 12 frames), the step lengths a goal set ships for |
    | `end_on_success` | `bool` | `True` | whether reaching the goal ends the episode; `False` is the paper's training episode (reward unchanged) |
    | `capture_steps` | `int`, `None` | `None` | how many more times a capture costs the capture point's dense reward, 0 to 10 000; `None`: the death animation's length in agent steps (20 at `sub_steps=1`, 7 at 3; v0: 0) |

    Sticky actions are off by default, as in the paper's code (a no-frameskip v4 base); 0.25 gives
    v5 behaviour, with the per-frame draws from a generator spawned from the reset seed.
    With `render_mode="rgb_array"`, `render()` returns the (210, 160, 3) screen with the goal drawn
    on it in magenta: the square of sprite centres that count as success (6 px either way of the
    goal) and a dot at the goal, in sprite coordinates (the goal plus (-8.5, 5.5), rounded).
    `"human"` shows that picture, 3x enlarged, in a pygame window at 15 frames per second.

    ## Registered Configurations

    - `fe/MsPacmanGoal-v2`: `sub_steps=3` (the paper's 12-frame step), `max_episode_steps=50`.
      `import fe_envs` then `gym.make("fe/MsPacmanGoal-v2")`, or `gym.make("fe_envs:fe/MsPacmanGoal-v2")`.
    - `fe/MsPacmanGoal-v1`: the defaults (4-frame steps), `max_episode_steps=50`; kept so that earlier
      results can be reproduced.
    - `fe/MsPacmanGoal-v0`: `capture_steps=0`, kept so that earlier results can be reproduced.

    ## Version History

    - v2: the paper's time scale. An agent step is three 4-frame sub-steps (12 frames; `sub_steps=3`),
      each pushing its pooled frame onto the stack, with the position, success and reward read once
      per agent step: 50 steps are 600 frames instead of 200. A goal set derived for that step
      (`goals_v2.npz`), and a capture cost of the animation's 7 steps of 12 frames
      (`capture_steps=7`). v1 and v0 are kept unchanged beside it. Later, for every version and
      without changing any rollout of the defaults: `end_on_success` (default True, the behaviour until
      then; False for the paper's training episodes).
    - v1: a capture costs `1 + 20 |p - g|_1` instead of 1 (`capture_steps=20`), so that being
      caught is never better than trying; v0 is kept unchanged beside it. Later, without changing
      any rollout: the `sub_steps` argument (default 1), and `capture_steps=None` as the default,
      which means 20 at one sub-step.
    - v0: initial version. Later, without changing any rollout of valid inputs: the goal drawn on
      the rendered screen, `render_mode="human"`, `step` before `reset` (or on a pickled copy)
      raises, `n_example_points` accepts numpy integers; `n_example_points` above 1 000 000 and
      `capture_steps` above 10 000 are refused.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 15}

    def __init__(
        self,
        obs_type: Literal["pixels", "ram"] = "pixels",
        goal_set: Literal["train", "test", "all"] = "train",
        function_data: Literal["grid", "random"] = "grid",
        n_example_points: int = 10_000,
        repeat_action_probability: float = 0.0,
        render_mode: Literal["rgb_array"] | None = None,
        capture_steps: int | None = None,
        sub_steps: int = 1,
        end_on_success: bool = True,
    ) -> None:
        """Creates the environment; see the class docstring for the arguments.

        Raises:
            ValueError: if an argument is outside the values listed in the Arguments table.
        """
        _check_choice("obs_type", obs_type, ("pixels", "ram"))
        _check_choice("goal_set", goal_set, ("train", "test", "all"))
        _check_choice("function_data", function_data, ("grid", "random"))
        _check_choice("render_mode", render_mode, (None, *self.metadata["render_modes"]))
        n_example_points = check_n_example_points(n_example_points)
        if not isinstance(end_on_success, bool):
            raise TypeError(f"end_on_success must be True or False; received {end_on_success!r}")
        goal_file(sub_steps)  # refuses a step length without a shipped goal set
        sub_steps = int(sub_steps)
        if capture_steps is not None:
            # Far beyond any useful weight; a huge one (10**400) would overflow the float reward.
            capture_steps = check_size("capture_steps", capture_steps, 0, MAX_CAPTURE_STEPS)
        if function_data == "grid" and math.isqrt(n_example_points) ** 2 != n_example_points:
            raise ValueError(
                f"function_data='grid' needs a square n_example_points (100 x 100 = 10000), "
                f"got {n_example_points}"
            )
        EzPickle.__init__(
            self,
            obs_type=obs_type,
            goal_set=goal_set,
            function_data=function_data,
            n_example_points=n_example_points,
            repeat_action_probability=repeat_action_probability,
            render_mode=render_mode,
            capture_steps=capture_steps,
            sub_steps=sub_steps,
            end_on_success=end_on_success,
        )
        self.sub_steps = sub_steps
        self.end_on_success = end_on_success
        self.capture_steps = CAPTURE_STEPS_BY_SUB_STEPS[sub_steps] if capture_steps is None else capture_steps
        self.obs_type = obs_type
        self.goal_set = goal_set
        self.function_data = function_data
        self.n_example_points = n_example_points
        self.render_mode = render_mode
        self._emulator = PacmanEmulator(repeat_action_probability)

        self._goal_data = load_goal_set(sub_steps)
        self._goals = self._goal_data.select(goal_set)
        self._box_low = self._goal_data.goal_low * POSITION_SCALE
        self._box_high = self._goal_data.goal_high * POSITION_SCALE
        self._grid = self._make_grid() if function_data == "grid" else None

        self.action_space = spaces.Discrete(len(ACTION_NAMES))
        # The space info["task"] lies in (every fe_envs env declares one; the oracle wrapper reads it):
        # any goal that reset(options={"goal": ...}) accepts, scaled.
        self.task_space = spaces.Box(
            self._box_low.astype(np.float32), self._box_high.astype(np.float32), dtype=np.float32
        )
        if obs_type == "pixels":
            shape = (FRAME_STACK, FRAME_SIZE, FRAME_SIZE)
            self.observation_space = spaces.Box(0, 255, shape, np.uint8)
            self._screens = (np.zeros(SCREEN_SHAPE, np.uint8), np.zeros(SCREEN_SHAPE, np.uint8))
            self._stack = np.zeros(shape, np.uint8)
        else:
            self.observation_space = spaces.Box(0, 255, (128,), np.uint8)
            self._ram = np.zeros(128, np.uint8)

        self._data_rng: np.random.Generator | None = None
        self._sticky_rng: np.random.Generator | None = None
        self._goal_xy = (0.0, 0.0)
        self._goal_f32 = np.zeros(2, np.float32)
        self._task = np.zeros(2, np.float32)
        self._task_xy = (0.0, 0.0)
        self._has_episode = False
        # Opens on the first "human" frame.
        self._window = HumanWindow("fe/MsPacmanGoal-v0", self.metadata["render_fps"], scale=3)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts an episode from the fixed start state with a new goal.

        Args:
            seed: seeds the goal draws (``self.np_random``) and, through spawned generators,
                the random example positions and the sticky actions.
            options: ``{"goal": (x, y)}`` sets the goal in pixels instead of drawing one.

        Returns:
            The first observation and the info described in the class docstring.

        Raises:
            ValueError: on an unknown option or an invalid goal.
        """
        options = check_reset_options(options, RESET_OPTIONS)
        goal = self._check_goal(options["goal"]) if "goal" in options else None
        super().reset(seed=seed)
        if seed is not None or self._data_rng is None:
            # Spawned from the seed: they neither shift the goal draws nor depend on them.
            self._data_rng, self._sticky_rng = spawn_generators(seed, 2)
        if goal is None:
            goal = self._goals[self.np_random.integers(len(self._goals))]
        self._goal_xy = (float(goal[0]), float(goal[1]))
        self._goal_f32 = goal.astype(np.float32)
        self._task = (goal * POSITION_SCALE).astype(np.float32)
        self._task_xy = (float(self._task[0]), float(self._task[1]))

        self._emulator.reset()
        if self.obs_type == "pixels":
            self._emulator.grayscale(self._screens[0])
            self._stack[:] = self._preprocess(self._screens[0])
        self._has_episode = True
        info = self._info(caught=False)
        if self.n_example_points:
            info["function_data"] = self._example_data()
        if self.render_mode == "human":
            self.render()
        return self._observation(), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Plays one agent step (``sub_steps`` sub-steps of 4 frames).

        Args:
            action: an integer in [0, 5): NOOP, UP, RIGHT, LEFT, DOWN.

        Returns:
            ``(observation, reward, terminated, truncated, info)``; ``truncated`` is always
            False here (the registered ``TimeLimit`` truncates).

        Raises:
            ValueError: if ``action`` is not in the action space.
            RuntimeError: if the environment has not been reset (a pickled or deep-copied
                environment included).
        """
        if not self._has_episode:
            raise RuntimeError(STEP_BEFORE_RESET)
        # The common case (a plain int) skips the slower general check.
        if not (type(action) is int and 0 <= action < len(ACTION_NAMES)) and (
            isinstance(action, bool) or not self.action_space.contains(action)
        ):
            raise ValueError(
                f"action must be an integer in [0, 5) ({', '.join(ACTION_NAMES)}), got {action!r}"
            )
        if self.obs_type == "pixels":
            caught = self._pixel_step(int(action))
        else:
            caught = self._emulator.agent_step(int(action), self.sub_steps, self._sticky_rng)
        info = self._info(caught)
        success = info["is_success"]
        reward = float(info["function_sample"]["y"][0])
        if success:
            reward += GOAL_BONUS
        if caught:
            # The dense term is -|p - g|_1; each of the capture's extra steps costs it again.
            reward += DEATH_PENALTY + self.capture_steps * float(info["function_sample"]["y"][0])
        if self.render_mode == "human":
            self.render()
        terminated = caught or (success and self.end_on_success)
        return self._observation(), reward, bool(terminated), False, info

    def relabelled_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        """The step reward for other goals, vectorised, as goal-relabelling (e.g. HER) needs it.

        Not named ``compute_reward``: checkers take an env with that method for a goal env with Dict
        observations; ``GoalObservationWrapper`` is that view, and its ``compute_reward`` calls this.

        Args:
            achieved_goal: scaled positions after the steps, (..., 2) (``info["function_sample"]["x"]``).
            desired_goal: scaled goals, (..., 2) (``info["task"]``).
            info: the steps' info dicts (one, or an array of them), for ``"caught"``.

        Raises:
            ValueError: if an info lacks ``"caught"`` (SB3's HER buffer drops infos unless asked).

        Returns:
            The rewards ``step`` would have given, float64 of the leading shape.
        """
        achieved, desired = np.asarray(achieved_goal, np.float64), np.asarray(desired_goal, np.float64)
        infos = [info] if isinstance(info, dict) else list(np.ravel(info))
        if not all(isinstance(i, dict) and "caught" in i for i in infos):
            raise ValueError(
                "relabelled_reward needs each step's info['caught'] for the capture term; with "
                "Stable-Baselines3's HerReplayBuffer pass replay_buffer_kwargs={'copy_info_dict': True}"
            )
        caught = np.array([bool(i["caught"]) for i in infos]).reshape(achieved.shape[:-1])
        offsets = np.abs(achieved - desired)
        dense = -offsets.sum(-1)
        # Chebyshev in pixels, from float32 scaled positions: 1e-3 px of slack for their rounding.
        success = (offsets.max(-1) / POSITION_SCALE <= SUCCESS_RADIUS + 1e-3) & ~caught
        return dense + GOAL_BONUS * success + caught * (DEATH_PENALTY + self.capture_steps * dense)

    def render(self) -> np.ndarray | None:
        """The (210, 160, 3) RGB screen with the goal drawn, for ``render_mode="rgb_array"``.

        Shows it in a window for ``"human"``; returns None then and when no render mode was given.
        """
        if self.render_mode is None:
            gym.logger.warn(
                'render() needs a render_mode, e.g. gym.make("fe/MsPacmanGoal-v0", render_mode="rgb_array")'
            )
            return None
        frame = self._emulator.rgb()
        if self._has_episode:
            self._draw_goal(frame)
        if self.render_mode == "rgb_array":
            return frame
        self._window.show(frame)
        return None

    def close(self) -> None:
        """Closes the ``"human"`` window, if one is open."""
        self._window.close()

    def _draw_goal(self, frame: np.ndarray) -> None:
        column = round(self._goal_xy[0] + SPRITE_OFFSET[0])
        row = round(self._goal_xy[1] + SPRITE_OFFSET[1])
        r = int(SUCCESS_RADIUS)
        cv2.rectangle(frame, (column - r, row - r), (column + r, row + r), GOAL_RGB, thickness=1)
        cv2.circle(frame, (column, row), 1, GOAL_RGB, thickness=-1)

    def _observation(self) -> np.ndarray:
        if self.obs_type == "pixels":
            return self._stack.copy()
        self._emulator.ram(self._ram)
        return self._ram.copy()

    def _info(self, caught: bool) -> dict[str, Any]:
        # Scalar Python arithmetic: this runs on every step, and numpy calls on 2-vectors cost more.
        px, py = self._emulator.position()
        gx, gy = self._goal_xy
        distance = float(max(abs(px - gx), abs(py - gy)))
        x, y = px * POSITION_SCALE, py * POSITION_SCALE
        return {
            "is_success": distance <= SUCCESS_RADIUS and not caught,
            "caught": caught,
            "distance": distance,
            "function_sample": {
                "x": np.array((x, y), dtype=np.float32),
                "y": np.array((goal_reward(x, y, *self._task_xy),), dtype=np.float32),
            },
            "task": self._task.copy(),
            "goal": self._goal_f32.copy(),
            "position": np.array((px, py), dtype=np.float32),
        }

    def _example_data(self) -> dict[str, np.ndarray]:
        if self._grid is not None:
            x = self._grid.copy()
        else:
            x = self._data_rng.uniform(self._box_low, self._box_high, size=(self.n_example_points, 2))
            x = x.astype(np.float32)
        tx, ty = self._task
        return {"x": x, "y": goal_reward(x[:, 0], x[:, 1], tx, ty)[:, None]}

    def _make_grid(self) -> np.ndarray:
        side = math.isqrt(self.n_example_points)
        xs = np.linspace(self._box_low[0], self._box_high[0], side)
        ys = np.linspace(self._box_low[1], self._box_high[1], side)
        gx, gy = np.meshgrid(xs, ys)
        return np.stack([gx.ravel(), gy.ravel()], axis=-1).astype(np.float32)

    def _pixel_step(self, action: int) -> bool:
        # Each sub-step pushes its pooled frame, as the paper's frame stack does; a capture ends the step.
        screens = self._screens
        for _ in range(self.sub_steps):
            caught = self._emulator.step(action, self._sticky_rng, screens)
            np.maximum(screens[0], screens[1], out=screens[0])
            self._stack[:-1] = self._stack[1:]
            self._stack[-1] = self._preprocess(screens[0])
            if caught:
                return True
        return False

    def _preprocess(self, screen: np.ndarray) -> np.ndarray:
        return cv2.resize(screen[:CROP_ROWS], (FRAME_SIZE, FRAME_SIZE), interpolation=cv2.INTER_AREA)

    def _check_goal(self, goal: Any) -> np.ndarray:
        low, high = self._goal_data.maze_low, self._goal_data.maze_high
        if (
            isinstance(goal, (str, bytes))
            or not hasattr(goal, "__len__")
            or len(goal) != 2
            or not all(isinstance(v, Real) and not isinstance(v, bool) for v in goal)
        ):
            raise ValueError(f"options['goal'] must be a pair of numbers (x, y), got {goal!r}")
        xy = np.array([float(v) for v in goal])
        if not np.all(np.isfinite(xy)):
            raise ValueError(f"options['goal'] must be finite, got {goal!r}")
        if np.any(xy < low) or np.any(xy > high):
            raise ValueError(
                f"options['goal'] must lie in the maze, x in [{low[0]:g}, {high[0]:g}] and "
                f"y in [{low[1]:g}, {high[1]:g}] pixels, got {goal!r}"
            )
        return xy


def _check_choice(name: str, value: Any, choices: tuple[Any, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")
