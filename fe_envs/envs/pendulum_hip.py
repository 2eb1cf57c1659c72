"""fe/PendulumHiP: Gymnasium's Pendulum-v1 whose mass, length, gravity and damping change every episode."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import cv2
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

MAX_SPEED = 8.0
MAX_TORQUE = 2.0
DT = 0.05
FRAME_SIZE = 256
RENDER_MODES = ("rgb_array", "human")
RESET_OPTIONS = ("hidden_params",)


@dataclass(frozen=True)
class HiddenParameter:
    """One hidden parameter: its name, Pendulum-v1's value, its unit, the training range it is drawn from
    (``low``, ``high``), and the range ``set_hidden_params`` accepts (``valid``: wide, physical, and such
    that ``info["task"]``, float32, reads the value back instead of 0 or inf)."""

    name: str
    default: float
    unit: str
    low: float
    high: float
    valid: tuple[float, float]
    description: str
    ood: tuple[float, float] = (0.0, 0.0)  # fe/PendulumHiP-OOD-v0 draws from here, outside (low, high)


HIDDEN_PARAMETERS: tuple[HiddenParameter, ...] = (
    HiddenParameter("mass", 1.0, "kg", 0.5, 2.0, (1e-3, 1e3), "point mass at the rod's end", (0.3, 3.0)),
    HiddenParameter("length", 1.0, "m", 0.5, 1.5, (1e-2, 1e2), "rod length", (0.35, 2.0)),
    HiddenParameter(
        "gravity", 10.0, "m/s²", 5.0, 15.0, (1e-2, 1e3), "gravitational acceleration", (3.0, 20.0)
    ),
    HiddenParameter(
        "damping", 0.0, "N·m·s/rad", 0.0, 0.3, (0.0, 1e2), "viscous friction at the pivot", (0.0, 0.5)
    ),
)
NAMES: tuple[str, ...] = tuple(p.name for p in HIDDEN_PARAMETERS)
DEFAULTS = np.array([p.default for p in HIDDEN_PARAMETERS])
LOW = np.array([p.low for p in HIDDEN_PARAMETERS])
HIGH = np.array([p.high for p in HIDDEN_PARAMETERS])
OOD_LOW = np.array([p.ood[0] for p in HIDDEN_PARAMETERS])
OOD_HIGH = np.array([p.ood[1] for p in HIDDEN_PARAMETERS])
RANGES = ("train", "ood")


def _parameter_table() -> str:
    rows = [
        f"| `{p.name}` | {p.default:g} | {p.unit} | {p.low:g}–{p.high:g} | {_ood_bands(p)} |"
        f" {p.valid[0]:g}–{p.valid[1]:g} | {p.description} |"
        for p in HIDDEN_PARAMETERS
    ]
    header = (
        "| name | default | unit | range | OOD range | accepted | effect |\n|---|---|---|---|---|---|---|\n"
    )
    return header + "\n".join(rows)


def _ood_bands(p: HiddenParameter) -> str:
    bands = [f"{lo:g}–{hi:g}" for lo, hi in ((p.ood[0], p.low), (p.high, p.ood[1])) if hi > lo]
    return " and ".join(bands)


def sample_ood(rng: np.random.Generator) -> np.ndarray:
    """One draw of every parameter uniform over its OOD bands, [ood_low, low) and (high, ood_high].

    One uniform number per parameter, as the training draw uses, mapped through the bands' joint length.
    """
    below, above = LOW - OOD_LOW, OOD_HIGH - HIGH
    t = rng.uniform(size=len(LOW)) * (below + above)
    return np.where(t < below, OOD_LOW + t, HIGH + (t - below))


def angular_acceleration(
    theta: np.ndarray, theta_dot: np.ndarray, u: np.ndarray, p: np.ndarray
) -> np.ndarray:
    """Pendulum-v1's θ̈ = 3g/(2l)·sin θ + 3u/(ml²), minus the damping torque's 3b·θ̇/(ml²).

    ``p`` holds (mass, length, gravity, damping); every other argument broadcasts.
    """
    mass, length, gravity, damping = p
    inertia = mass * length**2
    return 3.0 * gravity / (2.0 * length) * np.sin(theta) + 3.0 / inertia * (u - damping * theta_dot)


class PendulumHiPEnv(gym.Env, EzPickle):
    """Pendulum swing-up with hidden parameters: mass, length, gravity and damping change every episode.

    ## Description
    Gymnasium's Pendulum-v1, reimplemented in numpy with its dynamics, rewards and starting state, whose
    physical constants are drawn anew at every reset. The agent is not told them; it gets example
    transitions of this episode's dynamics in ``info``. Small and fast (about 20 µs a step): meant for
    tutorials and quick tests of the whole pipeline (data, encoder, wrapper, agent).

    ## Action Space
    ``Box(-2, 2, (1,), float32)``: the torque at the pivot. Values outside [-2, 2] are clipped, as in
    Pendulum-v1; an action that is not one finite number raises ``ValueError``. ``step`` before
    ``reset`` raises ``RuntimeError``, and so does ``step`` on a copy made with ``pickle`` or
    ``copy.deepcopy`` (only the constructor arguments are copied).

    ## Observation Space
    ``Box([-1, -1, -8], [1, 1, 8], (3,), float32)``: ``(cos θ, sin θ, θ̇)``, θ = 0 upright.

    ## Rewards
    As Pendulum-v1: ``-(θ² + 0.1 θ̇² + 0.001 u²)`` with θ normalised to [-π, π) and u the clipped torque.

    ## Starting State
    As Pendulum-v1: θ uniform in [-π, π], θ̇ uniform in [-1, 1], drawn from ``self.np_random``. The hidden
    parameters and example data come from two further streams spawned from the same seed, so with every
    parameter at its default the environment reproduces Pendulum-v1 for the same seed and actions (the same
    start states; observations equal to float32 rounding, since Pendulum-v1 computes the torque term in
    float32).

    ## Episode End
    Never terminates; truncated after 200 steps by the registered time limit.

    ## Perturbing Function
    The transition function, integrated as Pendulum-v1 does (semi-implicit Euler, dt = 0.05 s, θ̇ clipped
    to ±8): θ̈ = 3g/(2l)·sin θ + 3(u − b·θ̇)/(ml²). Each parameter is uniform over its range (with
    ``ranges="ood"``: over its OOD range, outside the training one); an exact task may set any value in
    the accepted range, and one outside it raises ``ValueError``:

    {table}

    ``info`` carries, as every fe_envs environment does:

    - on reset, ``info["function_data"] = {{"x": float32 (N, 4), "y": float32 (N, 3)}}``: N example
      transitions, x = (observation, action), y = next observation − observation, from states with θ
      uniform in [-π, π], θ̇ uniform in [-8, 8] and torques uniform in [-2, 2]. Omitted when
      ``n_example_points=0``.
    - on every step, ``info["function_sample"] = {{"x": float32 (4,), "y": float32 (3,)}}``, the transition
      the agent just made (the torque clipped, as applied).
    - on reset and step, ``info["task"]``, float32 (4,): the parameters in force, in the order of
      ``hidden_param_names``.
    - with ``task_change_every`` or ``task_change_rate``, on the step whose transition is the first under
      a new task, ``info["task_change"] = {{"step": int, "task": float32 (4,)}}``: the step's number in
      the episode (1 for the first step after reset) and the new task (the key is absent on every other
      step). That step's ``function_sample`` and ``task`` are the new task's; example data of the new
      task are not given (the reset's ``function_data`` describe the task of the steps before the first
      change; ``example_transitions`` gives data of the task in force).

    Within an episode the task is fixed unless ``task_change_every`` (a schedule: the task changes before
    steps N + 1, 2N + 1, ...) or ``task_change_rate`` (before each step after the first with that
    probability) is given. A new task is drawn as a reset's is, from ``ranges``, but from a third stream
    spawned from the reset's seed: the episodes' first tasks, start states and example data are those of
    the same seed without the option, and the changes are reproducible from ``reset(seed=...)``. The
    state (θ, θ̇) carries over a change.

    ``reset(options={{"hidden_params": ...}})`` sets an exact task: 4 values, or a name → value mapping
    (unnamed parameters at their defaults). As with fe/HalfCheetahHiP, tooling changes tasks without a
    reset through ``set_hidden_params`` (same values), draws them with ``sample_hidden_params(rng)``, and
    simulates transitions of the current task with ``simulate_transitions(x)``.

    ## Arguments
    | parameter | type | default | description |
    |---|---|---|---|
    | `ranges` | `str` | `"train"` | `"train"` draws each parameter from its range, `"ood"` from its OOD range |
    | `n_example_points` | `int` | `200` | N example transitions in reset info, at most 1 000 000 (0 turns them off) |
    | `task_change_every` | `int \\| None` | `None` | change the task within an episode every N steps, 1 to 10⁹ (None: never) |
    | `task_change_rate` | `float` | `0.0` | change the task before each step after the first with this probability, in [0, 1] (0: never; exclusive with `task_change_every`) |
    | `render_mode` | `str \\| None` | `None` | `"rgb_array"`: `render()` returns a 256 x 256 picture (rod length to scale, torque as an arc); `"human"`: the same in a pygame window at 20 frames per second |

    ## Registered Configurations
    - ``fe/PendulumHiP-v0``: the ranges above, 200 steps.
    - ``fe/PendulumHiP-OOD-v0``: ``ranges="ood"``, 200 steps: every parameter outside its training range.

    ## Version History
    - v0: initial release. Later, without changing any rollout of valid inputs: `n_example_points`
      above 1 000 000 and hidden parameters outside their accepted range are refused; the `ranges`
      argument and fe/PendulumHiP-OOD-v0 added (the default draws are unchanged); the
      ``task_change_every`` and ``task_change_rate`` options (tasks that change within an episode, off
      by default) and ``info["task_change"]`` added.
    """

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": int(round(1 / DT))}

    def __init__(
        self,
        n_example_points: int = 200,
        render_mode: str | None = None,
        ranges: str = "train",
        task_change_every: int | None = None,
        task_change_rate: float = 0.0,
    ) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"expected render_mode in {(None, *RENDER_MODES)}, received {render_mode!r}")
        if ranges not in RANGES:
            raise ValueError(f"expected ranges in {RANGES}, received {ranges!r}")
        self.task_changes = TaskChanges(task_change_every, task_change_rate)
        EzPickle.__init__(
            self,
            n_example_points=n_example_points,
            render_mode=render_mode,
            ranges=ranges,
            task_change_every=task_change_every,
            task_change_rate=task_change_rate,
        )
        self.ranges = ranges
        self.n_example_points = check_n_example_points(n_example_points)
        self.render_mode = render_mode
        high = np.array([1.0, 1.0, MAX_SPEED], dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.action_space = spaces.Box(-MAX_TORQUE, MAX_TORQUE, shape=(1,), dtype=np.float32)
        self.hidden_param_names: tuple[str, ...] = NAMES
        # The space info["task"] lies in (every fe_envs env declares one; the oracle wrapper reads it).
        low, high = (LOW, HIGH) if ranges == "train" else (OOD_LOW, OOD_HIGH)
        self.task_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        self.hidden_params = DEFAULTS.copy()
        self._state: np.ndarray | None = None  # (θ, θ̇)
        self._last_torque = 0.0
        self._task_rng: np.random.Generator | None = None
        self._data_rng: np.random.Generator | None = None
        self._change_rng: np.random.Generator | None = None
        self._steps = 0
        self._next_change = NO_TASK_CHANGE
        self._window = HumanWindow("fe/PendulumHiP-v0", self.metadata["render_fps"])

    @property
    def task(self) -> np.ndarray:
        """The current hidden parameters, float32 (4,) (a copy)."""
        return self.hidden_params.astype(np.float32)

    def sample_hidden_params(self, rng: np.random.Generator) -> np.ndarray:
        """One draw of the hidden parameters, float64 (4,), each uniform over its range (``ranges``)."""
        return rng.uniform(LOW, HIGH) if self.ranges == "train" else sample_ood(rng)

    def set_hidden_params(self, value: Any) -> None:
        """Sets the dynamics: 4 values in the order of ``hidden_param_names``, or a name → value mapping.

        Raises:
            ValueError: on unknown names, a wrong shape, or a value that is not finite, or not > 0 (mass,
                length, gravity) or >= 0 (damping), or outside its accepted range (``HIDDEN_PARAMETERS``).
        """
        self.hidden_params = parse_hidden_params(value)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draws new dynamics (or sets ``options["hidden_params"]``) and starts as Pendulum-v1.

        Raises:
            ValueError: on unknown options or invalid hidden parameters.
        """
        options = check_reset_options(options, RESET_OPTIONS)
        exact = parse_hidden_params(options["hidden_params"]) if "hidden_params" in options else None
        super().reset(seed=seed)
        if seed is not None or self._task_rng is None:
            # A third stream for the task changes, so that the first two draw what they draw without them.
            self._task_rng, self._data_rng, self._change_rng = spawn_generators(seed, 3)
        # The task stream advances on every reset, exact or not, so later tasks do not depend on it.
        sampled = self.sample_hidden_params(self._task_rng)
        self.hidden_params = sampled if exact is None else exact
        self._state = self.np_random.uniform(low=[-np.pi, -1.0], high=[np.pi, 1.0])
        self._last_torque = 0.0
        self._steps = 0
        self._next_change = self.task_changes.next_change(1, self._change_rng)
        info: dict[str, Any] = {"task": self.task}
        if self.n_example_points > 0:
            info["function_data"] = self.example_transitions(self.n_example_points, self._data_rng)
        if self.render_mode == "human":
            self.render()
        return self._observation(), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One Pendulum-v1 step under this episode's dynamics, with the transition in ``info``.

        Raises:
            ValueError: if ``action`` is not one finite number.
            RuntimeError: if the environment has not been reset (a pickled or deep-copied one included).
        """
        if self._state is None:
            raise RuntimeError(STEP_BEFORE_RESET)
        torque = np.asarray(action, dtype=np.float64).reshape(-1)
        if torque.shape != (1,) or not np.isfinite(torque[0]):
            raise ValueError(f"expected an action of one finite number, received {action!r}")
        u = float(np.clip(torque[0], -MAX_TORQUE, MAX_TORQUE))
        self._steps += 1
        change = self._change_task() if self._steps == self._next_change else None
        previous = self._observation()
        theta, theta_dot = self._state
        cost = _normalise_angle(theta) ** 2 + 0.1 * theta_dot**2 + 0.001 * u**2
        self._state = _integrate(theta, theta_dot, u, self.hidden_params)
        self._last_torque = u
        obs = self._observation()
        info = {
            "task": self.task,
            "function_sample": {
                "x": np.append(previous, np.float32(u)).astype(np.float32),
                "y": obs - previous,
            },
        }
        if change is not None:
            info["task_change"] = change
        if self.render_mode == "human":
            self.render()
        return obs, -float(cost), False, False, info

    def _change_task(self) -> dict[str, Any]:
        """Draws the next task from ``ranges`` (the change stream), schedules the change after it."""
        self.hidden_params = self.sample_hidden_params(self._change_rng)
        self._next_change = self.task_changes.next_change(self._steps, self._change_rng)
        return {"step": self._steps, "task": self.task}

    def example_transitions(self, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """N transitions of the current dynamics: x = (obs, action) float32 (N, 4), y = Δobs (N, 3)."""
        theta = rng.uniform(-np.pi, np.pi, n)
        theta_dot = rng.uniform(-MAX_SPEED, MAX_SPEED, n)
        u = rng.uniform(-MAX_TORQUE, MAX_TORQUE, n)
        x = np.stack([np.cos(theta), np.sin(theta), theta_dot, u], axis=1).astype(np.float32)
        return {"x": x, "y": self.simulate_transitions(x).astype(np.float32)}

    def simulate_transitions(self, x: np.ndarray) -> np.ndarray:
        """Δobs of one step under the current dynamics from each x = (obs, action), (N, 4) → (N, 3).

        θ is read as atan2(sin θ, cos θ), so rows need not lie exactly on the unit circle; torques are
        clipped to [-2, 2] as ``step`` clips them.

        Raises:
            ValueError: unless ``x`` is finite and of shape (N, 4).
        """
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 4 or not np.isfinite(x).all():
            raise ValueError(f"expected finite (obs, action) rows of shape (N, 4), received shape {x.shape}")
        theta = np.arctan2(x[:, 1], x[:, 0])
        u = np.clip(x[:, 3], -MAX_TORQUE, MAX_TORQUE)
        new_theta, new_theta_dot = _integrate(theta, x[:, 2], u, self.hidden_params)
        # Through float32, as observations are: y is exactly next observation - observation.
        obs = np.stack([np.cos(theta), np.sin(theta), x[:, 2]], axis=1).astype(np.float32)
        new_obs = np.stack([np.cos(new_theta), np.sin(new_theta), new_theta_dot], axis=1).astype(np.float32)
        return (new_obs - obs).astype(np.float64)

    def render(self) -> np.ndarray | None:
        """The picture for ``"rgb_array"`` (uint8 (256, 256, 3)); shows it for ``"human"``.

        Returns ``None`` for ``"human"`` and when no ``render_mode`` was given.
        """
        if self.render_mode is None:
            gym.logger.warn(
                'render() needs a render_mode, e.g. gym.make("fe/PendulumHiP-v0", render_mode="rgb_array")'
            )
            return None
        theta = 0.0 if self._state is None else float(self._state[0])
        frame = draw_frame(theta, float(self.hidden_params[1]), self._last_torque)
        if self.render_mode == "rgb_array":
            return frame
        self._window.show(frame)
        return None

    def close(self) -> None:
        """Closes the ``"human"`` window, if one is open."""
        self._window.close()

    def _observation(self) -> np.ndarray:
        assert self._state is not None
        theta, theta_dot = self._state
        return np.array([np.cos(theta), np.sin(theta), theta_dot], dtype=np.float32)


def parse_hidden_params(value: Any) -> np.ndarray:
    """Hidden parameters, float64 (4,), from 4 values or a name → value mapping (others at defaults).

    Raises:
        ValueError: see ``PendulumHiPEnv.set_hidden_params``.
    """
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - set(NAMES), key=str)
        if unknown:
            raise ValueError(f"unknown hidden parameter(s) {unknown}; known: {list(NAMES)}")
        params = DEFAULTS.copy()
        for name, v in value.items():
            params[NAMES.index(name)] = float(v)
    else:
        params = np.asarray(value, dtype=np.float64)
        if params.shape != (len(NAMES),):
            raise ValueError(
                f"expected hidden_params of {len(NAMES)} values in the order {list(NAMES)} or a name -> "
                f"value mapping, received an array of shape {params.shape}"
            )
    positive = params[:3] > 0
    if not np.isfinite(params).all() or not positive.all() or params[3] < 0:
        raise ValueError(
            f"expected finite hidden_params with mass, length, gravity > 0 and damping >= 0, received "
            f"{dict(zip(NAMES, params.tolist(), strict=True))}"
        )
    for p, v in zip(HIDDEN_PARAMETERS, params.tolist(), strict=True):
        if not p.valid[0] <= v <= p.valid[1]:
            raise ValueError(
                f"expected hidden parameter {p.name!r} in [{p.valid[0]:g}, {p.valid[1]:g}] {p.unit} (the"
                f" accepted range), received {v!r}"
            )
    return params


def _normalise_angle(theta: float) -> float:
    return ((theta + np.pi) % (2 * np.pi)) - np.pi


def _integrate(theta: Any, theta_dot: Any, u: Any, p: np.ndarray) -> np.ndarray:
    """Pendulum-v1's update: θ̇ first (clipped to ±8), then θ with the new θ̇."""
    new_theta_dot = np.clip(
        theta_dot + angular_acceleration(theta, theta_dot, u, p) * DT, -MAX_SPEED, MAX_SPEED
    )
    return np.array([theta + new_theta_dot * DT, new_theta_dot])


def draw_frame(theta: float, length: float, torque: float) -> np.ndarray:
    """An RGB picture of the pendulum, uint8 (FRAME_SIZE, FRAME_SIZE, 3), the rod to scale (1.5 m max)."""
    frame = np.full((FRAME_SIZE, FRAME_SIZE, 3), 255, np.uint8)
    centre = FRAME_SIZE // 2
    scale = 0.9 * centre / HIGH[1]
    # θ = 0 points up; image rows grow downwards.
    tip = (
        int(round(centre + scale * length * np.sin(theta))),
        int(round(centre - scale * length * np.cos(theta))),
    )
    cv2.line(frame, (centre, centre), tip, (204, 77, 77), thickness=8, lineType=cv2.LINE_AA)
    cv2.circle(frame, tip, 6, (150, 50, 50), thickness=-1, lineType=cv2.LINE_AA)
    if abs(torque) > 1e-3:
        sweep = int(round(120 * abs(torque) / MAX_TORQUE))
        start = -90 if torque > 0 else -90 - sweep
        cv2.ellipse(frame, (centre, centre), (24, 24), 0, start, start + sweep, (60, 60, 60), 2, cv2.LINE_AA)
    cv2.circle(frame, (centre, centre), 4, (0, 0, 0), thickness=-1)
    return frame


PendulumHiPEnv.__doc__ = PendulumHiPEnv.__doc__.format(table=_parameter_table())
