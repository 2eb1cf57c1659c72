"""fe/HalfCheetahHiP: Half-Cheetah whose dynamics (14 hidden parameters) change every episode."""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Mapping
from functools import lru_cache
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv
from gymnasium.utils import EzPickle

from fe_envs.envs import cheetah_params as params
from fe_envs.envs._contract import (
    MAX_FRAME_SKIP,
    NO_TASK_CHANGE,
    STEP_BEFORE_RESET,
    TaskChanges,
    check_keywords,
    check_n_example_points,
    check_n_threads,
    check_reset_options,
    check_size,
    spawn_generators,
)
from fe_envs.envs.cheetah_model import (
    CheetahModelBuilder,
    TransitionSimulator,
    mujoco_warnings_to_python,
    step_routing_warnings,
)

STATE_POOL = os.path.join(os.path.dirname(__file__), "..", "assets", "half_cheetah", "state_pool.npz")
RESET_OPTIONS = ("hidden_params",)
ARGUMENTS = (
    "ranges",
    "n_example_points",
    "n_threads",
    "frame_skip",
    "forward_reward_weight",
    "ctrl_cost_weight",
    "reset_noise_scale",
    "task_change_every",
    "task_change_rate",
)
# MujocoEnv's rendering arguments, passed through as HalfCheetah-v5 passes them.
RENDER_ARGUMENTS = (
    "render_mode",
    "width",
    "height",
    "camera_id",
    "camera_name",
    "default_camera_config",
    "max_geom",
    "visual_options",
)
# An int, not the enum: indexing an array with the enum costs a microsecond on every step.
BAD_QACC = int(mujoco.mjtWarning.mjWARN_BADQACC)
# Everything mj_step reads from MjData (time, qpos, qvel, act, ctrl, applied forces, warm start, ...).
WHOLE_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


class _DataViews:
    """Views into one MjData that ``step`` reads every time (each ``data.qpos`` access builds a new
    array: about 0.4 µs, five of them a step). They stay valid while that MjData lives; the model is
    rebuilt around the same MjData when lengths change."""

    def __init__(self, data: mujoco.MjData) -> None:
        self.data = data
        self.qpos = data.qpos
        self.qpos_tail = data.qpos[1:]
        self.qvel = data.qvel
        self.ctrl = data.ctrl
        self.warnings = data.warning.number  # per-warning counters, mjtWarning order


@lru_cache(maxsize=1)
def load_state_pool(path: str = STATE_POOL) -> tuple[np.ndarray, np.ndarray]:
    """The shipped pool of visited states: qpos (S, 9) with rootx = 0, and qvel (S, 9)."""
    with np.load(path) as pool:
        qpos, qvel = pool["qpos"].astype(np.float64), pool["qvel"].astype(np.float64)
    qpos.setflags(write=False)
    qvel.setflags(write=False)
    return qpos, qvel


def _parameter_table() -> str:
    rows = [
        f"| `{p.name}` | {p.default:g} | {p.unit} | {p.train[0]}–{p.train[1]} | "
        f"{p.ood[0]}–{p.ood[1]} outside the training range | {'[' if p.min_inclusive else '('}"
        f"{p.min_ratio:g}, {p.max_ratio:g}] | {p.description} |"
        for p in params.HIDDEN_PARAMETERS
    ]
    header = (
        "| name | default | unit | train ratio | OOD ratio | accepted ratio | effect |\n"
        "|---|---|---|---|---|---|---|"
    )
    return header + "\n" + "\n".join(rows)


class HalfCheetahHiPEnv(HalfCheetahEnv):
    """Half-Cheetah with hidden parameters: friction, segment lengths and gears change every episode.

    ## Description
    Gymnasium's MuJoCo Half-Cheetah (v5 observations, actions and rewards) whose transition function is
    perturbed: at every reset 14 hidden parameters are drawn as ratios of their stock values. The agent
    is not told them; it gets example transitions of this episode's dynamics in ``info`` (the paper's
    hidden-parameter system-identification setting, "Zero-Shot Reinforcement Learning via Function
    Encoders", Ingebrand, Zhang and Topcu, ICML 2024).

    ## Action Space
    ``Box(-1, 1, (6,), float32)``: torques of the back thigh, shin, foot and front thigh, shin, foot,
    each multiplied by its (perturbed) gear. As in Gymnasium's MuJoCo environments, values outside
    [-1, 1] are clipped by MuJoCo's control range (the control cost, as v5's, is of the action as
    given), an action not of shape (6,) raises ``ValueError("Action dimension mismatch ...")``, and so
    does one holding NaN or infinity. ``step`` before ``reset`` raises ``RuntimeError``; so does
    ``step`` on a copy made with ``pickle`` or ``copy.deepcopy`` (only the constructor arguments are
    copied, so a copy starts without an episode).

    ## Observation Space
    ``Box(-max, max, (17,), float64)`` (max the largest float64): as HalfCheetah-v5, qpos without the x position (8) and qvel (9).

    ## Rewards
    As HalfCheetah-v5: forward velocity (weight ``forward_reward_weight``) minus
    ``ctrl_cost_weight`` · |action|².

    ## Starting State
    As HalfCheetah-v5: uniform noise on qpos and Gaussian noise on qvel of scale ``reset_noise_scale``,
    drawn from ``self.np_random``. Hidden parameters and example data come from two further streams
    spawned from the same seed, so with every ratio at 1 the environment reproduces HalfCheetah-v5
    exactly for the same seed and actions.

    ## Episode End
    Never terminates; truncated after 1000 steps by the registered time limit. Extreme ratios (gears
    10x their default, say) can make the simulation diverge: MuJoCo then warns about a non-finite or
    huge acceleration (QACC) and resets the state to qpos0. The environment routes that warning to
    Python's ``warnings`` (never to MUJOCO_LOG.TXT in the working directory), warns itself with the
    hidden parameters, and ends the episode: that step returns ``truncated=True``, reward 0,
    ``info["unstable"] = True`` (the key is absent on every other step) and the reset state as
    observation; its ``function_sample`` is not a transition of the dynamics.

    ## Perturbing Function
    The transition function. Each parameter is a ratio of its default, uniform over its range (with the
    ``-OOD`` variant, over a band outside the training range). Exact tasks and ``ranges`` overrides may
    use any ratio in the accepted range; one outside it raises ``ValueError`` naming the parameter. The model is rebuilt with MjSpec when
    lengths change (a capsule's half-length, its offset and its child joint scale together; the torso
    spans -0.5r..0.5r with the head at 0.5r + 0.1 and the thighs at its ends) and total mass is kept at
    14 kg; friction and gears are edited in place.

    {table}

    ``info`` carries, as every fe_envs environment does:

    - on reset, ``info["function_data"] = {{"x": float32 (N, 23), "y": float32 (N, 17)}}``: N example
      transitions of this episode's dynamics, x = (observation, action), y = next observation −
      observation. States come from a shipped pool of visited states (``fe_envs/assets/half_cheetah``),
      actions are uniform in [-1, 1]; each pair is simulated one step, in a batch, with ``mujoco.rollout``.
      Omitted when ``n_example_points=0``.
    - on every step, ``info["function_sample"] = {{"x": float32 (23,), "y": float32 (17,)}}``, the
      transition the agent just made (the action clipped to the control range, as MuJoCo applies it).
    - on reset and step, ``info["task"]``, float32 (14,), the true ratios in force, in the order of
      ``hidden_param_names``.
    - with ``task_change_every`` or ``task_change_rate``, on the step whose transition is the first under
      a new task, ``info["task_change"] = {{"step": int, "task": float32 (14,)}}``: the step's number in
      the episode (1 for the first step after reset) and the new ratios (the key is absent on every
      other step). That step's ``function_sample`` and ``task`` are the new task's; example data of the
      new task are not given (the reset's ``function_data`` describe the task of the steps before the
      first change; ``example_transitions`` gives data of the task in force).

    Within an episode the task is fixed unless ``task_change_every`` (a schedule: the task changes
    before steps N + 1, 2N + 1, ...) or ``task_change_rate`` (before each step after the first with that
    probability) is given. A new task is drawn as a reset's is, from ``ranges``, but from a third stream
    spawned from the reset's seed: the episodes' first tasks, start states and example data are those of
    the same seed without the option, and the changes are reproducible from ``reset(seed=...)``. The
    simulator state (positions, velocities, the solver's warm start) carries over a change; new
    lengths rebuild the model (about 0.5 ms), and a longer limb may start that step in the floor.

    ``reset(options={{"hidden_params": ...}})`` sets an exact task: 14 ratios, or a name → ratio mapping
    (unnamed parameters at 1). Tooling changes tasks without a reset through ``set_hidden_params`` (same
    values), draws them with ``sample_hidden_params(rng)`` from ``ranges``, and simulates transitions of
    the current task with ``simulate_transitions(x)``.

    ## Arguments
    | parameter | type | default | description |
    |---|---|---|---|
    | `ranges` | `str \\| Mapping` | `"train"` | `"train"`, `"ood"`, or name → (low, high) / fixed ratio overrides (key `"base"` picks the preset they start from) |
    | `n_example_points` | `int` | `100` | N example transitions in reset info, at most 1 000 000 (0 turns them off; see benchmarks/wrapper_overhead.py for MSE against N) |
    | `n_threads` | `int \\| None` | `None` | threads simulating examples, 1 to 256 (None: up to 2, the CPU count) |
    | `frame_skip` | `int` | `5` | physics steps per environment step, 1 to 1000 |
    | `forward_reward_weight` | `float` | `1.0` | as HalfCheetah-v5 |
    | `ctrl_cost_weight` | `float` | `0.1` | as HalfCheetah-v5 |
    | `reset_noise_scale` | `float` | `0.1` | as HalfCheetah-v5 |
    | `task_change_every` | `int \\| None` | `None` | change the task within an episode every N steps, 1 to 10⁹ (None: never) |
    | `task_change_rate` | `float` | `0.0` | change the task before each step after the first with this probability, in [0, 1] (0: never; exclusive with `task_change_every`) |
    | `render_mode` | `str \\| None` | `None` | as HalfCheetah-v5: `"human"`, `"rgb_array"`, `"depth_array"`, `"rgbd_tuple"` (headless, set `MUJOCO_GL=egl` before importing MuJoCo) |
    | `width`, `height`, `camera_id`, `camera_name`, `default_camera_config`, `max_geom`, `visual_options` | | as MujocoEnv | rendering options, passed to MujocoEnv |

    Any other keyword raises ``TypeError`` naming it and listing the accepted ones. ``render_fps`` in
    ``metadata`` is ``1 / (0.01 frame_skip)`` (20 by default), as v5 sets it.

    ## Registered Configurations
    - ``fe/HalfCheetahHiP-v0``: training ranges, 1000 steps.
    - ``fe/HalfCheetahHiP-OOD-v0``: ``ranges="ood"``, every ratio outside its training range.

    ## Version History
    - v0: initial release. Later, without changing any rollout of valid inputs: wrongly shaped
      actions raise "Action dimension mismatch"; a diverging simulation truncates the episode with
      ``info["unstable"]`` instead of continuing silently from qpos0; ``step`` before ``reset`` (or on
      a pickled copy) raises; unknown keywords are refused by name; ``n_example_points`` refuses
      ``bool``; sizes out of range are refused: ``n_example_points`` above 1 000 000, ``n_threads``
      outside [1, 256] (0 and negatives were read as the default) and ``frame_skip`` outside [1, 1000];
      so are ratios above a parameter's accepted range (10 for lengths, 100 for friction, 10 000 for gears);
      ``set_hidden_params`` keeps the simulator state, as documented (MuJoCo's ``mj_setConst`` had put
      qpos back to its initial value); the ``task_change_every`` and ``task_change_rate`` options
      (tasks that change within an episode, off by default) and ``info["task_change"]`` added.
    """

    def __init__(
        self,
        ranges: str | Mapping[str, Any] = "train",
        n_example_points: int = 100,
        n_threads: int | None = None,
        frame_skip: int = 5,
        forward_reward_weight: float = 1.0,
        ctrl_cost_weight: float = 0.1,
        reset_noise_scale: float = 0.1,
        task_change_every: int | None = None,
        task_change_rate: float = 0.0,
        **kwargs: Any,
    ) -> None:
        # Otherwise a misspelt keyword surfaces as a MujocoEnv.__init__() error. (xml_file and
        # exclude_current_positions_from_observation are not accepted: the model is built here and the
        # observation is v5's 17 numbers.)
        check_keywords("HalfCheetahHiPEnv", kwargs, ARGUMENTS + RENDER_ARGUMENTS)
        self._ranges = params.make_ranges(ranges)
        self.n_example_points = check_n_example_points(n_example_points)
        n_threads = check_n_threads(n_threads)
        frame_skip = check_size("frame_skip", frame_skip, 1, MAX_FRAME_SKIP, "physics steps per env step")
        self.task_changes = TaskChanges(task_change_every, task_change_rate)
        self._builder = CheetahModelBuilder(visual=kwargs.get("render_mode") is not None)
        HalfCheetahEnv.__init__(
            self,
            frame_skip=frame_skip,
            forward_reward_weight=forward_reward_weight,
            ctrl_cost_weight=ctrl_cost_weight,
            reset_noise_scale=reset_noise_scale,
            **kwargs,
        )
        EzPickle.__init__(
            self,
            ranges=ranges,
            n_example_points=n_example_points,
            n_threads=n_threads,
            frame_skip=frame_skip,
            forward_reward_weight=forward_reward_weight,
            ctrl_cost_weight=ctrl_cost_weight,
            reset_noise_scale=reset_noise_scale,
            task_change_every=task_change_every,
            task_change_rate=task_change_rate,
            **kwargs,
        )
        # Bounded by the largest float rather than inf: every finite observation lies inside, and
        # check_env (which warns about infinite bounds) stays silent.
        big = np.finfo(np.float64).max
        self.observation_space = gym.spaces.Box(-big, big, (17,), np.float64)
        self.hidden_param_names: tuple[str, ...] = params.NAMES
        # The space info["task"] lies in (every fe_envs env declares one; the oracle wrapper reads it).
        self.task_space = gym.spaces.Box(0.0, np.finfo(np.float32).max, (len(params.NAMES),), np.float32)
        self._simulator = TransitionSimulator(frame_skip, n_threads or min(2, os.cpu_count() or 1))
        self._task_rng: np.random.Generator | None = None
        self._data_rng: np.random.Generator | None = None
        self._change_rng: np.random.Generator | None = None
        self._steps = 0
        self._next_change = NO_TASK_CHANGE
        self._obs = np.zeros(17)
        self._dt = self.dt
        self._has_episode = False
        self._bad_qacc_count = 0
        self._views = _DataViews(self.data)

    # MujocoEnv.__init__ calls this to make the first model: the stock model, without its deprecated
    # settotalmass (compiling it warns and writes MUJOCO_LOG.TXT into the working directory).
    def _initialize_simulation(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        self.hidden_params = np.ones(len(params.NAMES))
        self._task = self.hidden_params.astype(np.float32)
        model = self._builder.build(self.hidden_params)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        return model, mujoco.MjData(model)

    @property
    def task(self) -> np.ndarray:
        """The current hidden-parameter ratios, float32 (14,) (a copy)."""
        return self._task.copy()

    @property
    def ranges(self) -> params.RatioRanges:
        """The bands ``reset`` draws the ratios from (built from the ``ranges`` argument)."""
        return self._ranges

    @property
    def n_threads(self) -> int:
        """Threads simulating example transitions (the ``n_threads`` argument, resolved at construction)."""
        return self._simulator.n_threads

    def sample_hidden_params(self, rng: np.random.Generator) -> np.ndarray:
        """One draw of the 14 ratios from ``ranges``, float64, using ``rng`` (the env's streams untouched)."""
        return self._ranges.sample(rng)

    def set_hidden_params(self, ratios: Any) -> None:
        """Sets the dynamics now, as ``reset(options={"hidden_params": ...})`` does, without a reset.

        The simulator state is kept; lengths rebuild the model (MjSpec), friction and gears are edited in
        place. Tooling (benchmarks, system identification) uses this to change tasks between batches of
        ``simulate_transitions`` without the cost or the random draws of a reset.

        Args:
            ratios: 14 ratios in the order of ``hidden_param_names``, or a name → ratio mapping (unnamed
                parameters at 1).

        Raises:
            ValueError: on unknown names, a wrong shape, or a ratio outside its physical range.
        """
        self._set_dynamics(params.parse_hidden_params(ratios), keep_state=True)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draws new dynamics (or sets ``options["hidden_params"]``) and resets as HalfCheetah-v5.

        Raises:
            ValueError: on unknown options or invalid hidden parameters.
        """
        options = check_reset_options(options, RESET_OPTIONS)
        # Parse before touching any state, so a bad option leaves the environment as it was.
        exact = params.parse_hidden_params(options["hidden_params"]) if "hidden_params" in options else None
        gym.Env.reset(self, seed=seed)  # seeds self.np_random, used only for v5's start-state noise
        if seed is not None or self._task_rng is None:
            # A third stream for the task changes, so that the first two draw what they draw without them.
            self._task_rng, self._data_rng, self._change_rng = spawn_generators(seed, 3)
        # The task stream advances on every reset, exact or not, so later tasks do not depend on it.
        sampled = self._ranges.sample(self._task_rng)
        self._set_dynamics(sampled if exact is None else exact, keep_state=False)
        mujoco.mj_resetData(self.model, self.data)  # also zeroes MuJoCo's warning counters
        self._bad_qacc_count = 0
        self._steps = 0
        self._next_change = self.task_changes.next_change(1, self._change_rng)
        self._obs = self.reset_model()
        self._has_episode = True
        info: dict[str, Any] = {"x_position": self.data.qpos[0], "task": self.task}
        if self.n_example_points > 0:
            info["function_data"] = self.example_transitions(self.n_example_points, self._data_rng)
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One HalfCheetah-v5 step under this episode's dynamics, with the transition in ``info``.

        Raises:
            ValueError: if ``action`` is not of shape (6,) ("Action dimension mismatch", Gymnasium's
                MuJoCo wording) or holds NaN or infinity.
            RuntimeError: if the environment has not been reset (a pickled or deep-copied
                environment included).
        """
        if not self._has_episode:
            raise RuntimeError(STEP_BEFORE_RESET)
        # What agents pass (float32 or float64 arrays) is read as it is; anything else is converted once.
        if type(action) is np.ndarray and action.dtype.char in "fd":
            checked = action
        else:
            checked = np.asarray(action, dtype=np.float64)
        if checked.shape != (6,):
            raise ValueError(f"Action dimension mismatch. Expected (6,), found {checked.shape}")
        # Checked on a Python list: for 6 numbers that is several times cheaper than numpy reductions,
        # and this runs on every step. A sum is NaN or inf exactly when some entry is.
        values = checked.tolist()
        if not math.isfinite(sum(values)):
            raise ValueError(f"action must be 6 finite numbers, got {action!r}")
        self._steps += 1
        change = self._change_task() if self._steps == self._next_change else None
        if self.data is not self._views.data:
            self._views = _DataViews(self.data)
        views = self._views
        previous = self._obs
        # HalfCheetah-v5's step, written out: the same observation, reward and info, without the
        # mj_rnePostConstraint call MujocoEnv makes for envs whose observations use contact forces
        # (this one's do not; the state it leaves is identical).
        x_before = views.qpos[0]
        views.ctrl[:] = checked
        step_routing_warnings(self.model, views.data, self.frame_skip)
        # MuJoCo answers a non-finite or huge acceleration by resetting the state to qpos0 and carrying
        # on; the counter is how that is seen (its message went to Python's warnings above).
        unstable = views.warnings[BAD_QACC] != self._bad_qacc_count
        x_position = views.qpos[0]
        x_velocity = (x_position - x_before) / self._dt
        obs = np.concatenate((views.qpos_tail, views.qvel))
        forward_reward = self._forward_reward_weight * x_velocity
        # The action as given: v5 computes the control cost in the action's own dtype.
        # (np.add.reduce(np.square(a)) is what v5's np.sum(np.square(a)) computes, bit for bit, at a
        # fraction of the cost.)
        ctrl_cost = self._ctrl_cost_weight * np.add.reduce(np.square(action))
        if self.render_mode == "human":
            self.render()
        self._obs = obs
        x = np.empty(23, dtype=np.float32)
        x[:17] = previous
        x[17:] = checked
        # MuJoCo clamps controls to the control range; record the control it applied.
        if not (-1.0 <= min(values) and max(values) <= 1.0):
            np.clip(x[17:], -1.0, 1.0, out=x[17:])
        info = {
            "x_position": x_position,
            "x_velocity": x_velocity,
            "reward_forward": forward_reward,
            "reward_ctrl": -ctrl_cost,
            "function_sample": {"x": x, "y": (obs - previous).astype(np.float32)},
            "task": self._task.copy(),
        }
        if change is not None:
            info["task_change"] = change
        if unstable:
            return obs, self._unstable(info), False, True, info
        return obs, float(forward_reward - ctrl_cost), False, False, info

    def _change_task(self) -> dict[str, Any]:
        """Draws the next task from ``ranges`` (the change stream), schedules the change after it."""
        self._set_dynamics(self.sample_hidden_params(self._change_rng), keep_state=True)
        self._next_change = self.task_changes.next_change(self._steps, self._change_rng)
        return {"step": self._steps, "task": self.task}

    def _unstable(self, info: dict[str, Any]) -> float:
        """Marks a diverged step (see Episode End) and returns its reward, 0."""
        self._bad_qacc_count = int(self._views.warnings[BAD_QACC])
        info["unstable"] = True
        warnings.warn(
            f"fe/HalfCheetahHiP: the simulation diverged (non-finite or huge acceleration) under "
            f"hidden_params {dict(zip(self.hidden_param_names, self._task.tolist(), strict=True))}; "
            "MuJoCo reset the state to qpos0 and the episode is truncated (info['unstable'] = True)",
            RuntimeWarning,
            stacklevel=3,
        )
        return 0.0

    def example_transitions(self, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """N transitions of the current dynamics: x = (obs, action) float32 (N, 23), y = Δobs (N, 17).

        States are drawn from the shipped state pool and actions uniformly from [-1, 1], using ``rng``.
        """
        pool_qpos, pool_qvel = load_state_pool()
        index = rng.integers(len(pool_qpos), size=n)
        obs = np.concatenate([pool_qpos[index, 1:], pool_qvel[index]], axis=1)
        actions = rng.uniform(-1.0, 1.0, size=(n, self.action_space.shape[0]))
        x = np.concatenate([obs, actions], axis=1)
        return {"x": x.astype(np.float32), "y": self.simulate_transitions(x).astype(np.float32)}

    def simulate_transitions(self, x: np.ndarray) -> np.ndarray:
        """Δobs of one step under the current dynamics from each x = (obs, action), (N, 23) → (N, 17).

        Each step starts from a freshly reset simulator state at x position 0 (the dynamics do not depend
        on x), all in one batched ``mujoco.rollout`` call.
        """
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 23 or not np.isfinite(x).all():
            raise ValueError(f"x must be finite (obs, action) rows of shape (N, 23), got shape {x.shape}")
        n = x.shape[0]
        qpos = np.concatenate([np.zeros((n, 1)), x[:, :8]], axis=1)
        qvel, actions = x[:, 8:17], x[:, 17:]
        next_qpos, next_qvel = self._simulator.next_states(self.model, qpos, qvel, actions)
        return np.concatenate([next_qpos[:, 1:], next_qvel], axis=1) - x[:, :17]

    def _set_dynamics(self, ratios: np.ndarray, *, keep_state: bool) -> None:
        """Sets the model to ``ratios``; with ``keep_state`` the simulation carries on from its state.

        (mj_setConst, which every change calls, computes at qpos0 in ``self.data`` and leaves it there.)
        """
        state = None
        if keep_state:
            state = np.empty(mujoco.mj_stateSize(self.model, WHOLE_STATE))
            mujoco.mj_getState(self.model, self.data, state, WHOLE_STATE)
        lengths_changed = not np.array_equal(ratios[params.LENGTHS], self.hidden_params[params.LENGTHS])
        if lengths_changed:
            model = self._builder.build(ratios, self.data)
            model.vis.global_.offwidth = self.model.vis.global_.offwidth
            model.vis.global_.offheight = self.model.vis.global_.offheight
            # The new model has the structure of the old one, so MjData is reused (allocating one
            # costs as much as the compile); the renderer holds the model and must be told.
            self.model = model
            self._refresh_renderer()
        else:
            self._builder.set_in_place(self.model, ratios, self.data)
        if state is not None:
            mujoco.mj_setState(self.model, self.data, state, WHOLE_STATE)
            with mujoco_warnings_to_python():  # positions and contacts in the new model, for render()
                mujoco.mj_forward(self.model, self.data)
        self.hidden_params = np.array(ratios, dtype=np.float64)
        self._task = self.hidden_params.astype(np.float32)

    def _refresh_renderer(self) -> None:
        renderer = getattr(self, "mujoco_renderer", None)
        if renderer is None:
            return
        if renderer._viewers:
            renderer.close()
            renderer._viewers = {}
            renderer.viewer = None
        renderer.model = self.model


HalfCheetahHiPEnv.__doc__ = HalfCheetahHiPEnv.__doc__.format(table=_parameter_table())
