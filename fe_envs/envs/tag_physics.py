"""Particle physics of the partially observable tag game, vectorised over leading array dimensions.

This is a small numpy reimplementation of the integrator of mpe2 1.1's ``_mpe_utils.core.World``
for two agents that do not collide, plus the hard walls of the paper's tag variant. It is written
out rather than reused because the league training script steps thousands of games at once; a
single game costs about the same either way. ``tests/envs/test_tag.py`` checks it against mpe2's
``World.step`` value for value.

Every array carries leading batch dimensions ``...``; the last axis is the 2-D plane (positions,
velocities, forces) or the 5 action components.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

DT = 0.1
"""Simulation time step (s), as mpe2's ``World.dt``."""
DAMPING = 0.25
"""Fraction of the velocity lost per step, as mpe2's ``World.damping``."""
WALL = 0.9
"""Half-width of the square arena: positions are clamped to ``[-WALL, WALL]`` on each axis."""
REWARD_SCALE = 0.1
"""The runner earns ``+REWARD_SCALE * distance`` per step and the tagger the negative."""
ACTION_DIM = 5
"""Actions are ``(no-op, +x, -x, +y, -y)`` intensities in ``[0, 1]``."""


@dataclass(frozen=True)
class Body:
    """Physical constants of one agent.

    Attributes:
        accel: Force (= acceleration, unit mass) per unit of net action.
        max_speed: Speeds above this are scaled back to it after each step.
        size: Radius, for the record only: the agents pass through each other.
    """

    accel: float
    max_speed: float
    size: float


TAGGER = Body(accel=3.0, max_speed=1.0, size=0.075)
RUNNER = Body(accel=3.5, max_speed=1.1, size=0.05)


def validate_action(action: Any, who: str = "action") -> np.ndarray:
    """Returns ``action`` as a float64 array of shape ``(5,)`` clipped to ``[0, 1]``, or raises.

    As Gymnasium's Box-action environments do, values outside the space are clipped (an action of
    ``1.5`` acts as ``1``); the raw mpe2 environments accept anything, so a wrong shape or a NaN or
    infinite value is reported here.

    Args:
        action: Anything ``np.asarray`` turns into 5 finite numbers.
        who: Name used in the error message (e.g. ``"action for 'runner'"``).

    Raises:
        ValueError: If the shape is not ``(5,)`` or a value is NaN or infinite.
    """
    try:
        array = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"expected {who} to be 5 numbers, received {action!r}") from error
    if array.shape != (ACTION_DIM,):
        raise ValueError(
            f"Action dimension mismatch: expected {who} of shape ({ACTION_DIM},), received shape {array.shape}"
        )
    if not ((array >= 0.0) & (array <= 1.0)).all():  # also true for NaN: the in-range case stays cheap
        if not np.isfinite(array).all():
            raise ValueError(f"expected {who} with finite values, received {array.tolist()}")
        array = np.clip(array, 0.0, 1.0)
    return array


def action_force(action: np.ndarray, accel: np.ndarray | float) -> np.ndarray:
    """Force from actions: ``u_x = a[1] - a[2]``, ``u_y = a[3] - a[4]``, times ``accel``.

    This is the paper's (original OpenAI MPE) sign convention. mpe2 1.1 uses ``a[2] - a[1]`` and
    ``a[4] - a[3]`` instead, so one action vector moves an mpe2 agent the mirrored way.

    Args:
        action: Actions, shape ``(..., 5)``.
        accel: Acceleration per unit action, broadcastable to shape ``(...,)``.

    Returns:
        Forces, shape ``(..., 2)``.
    """
    push = np.stack([action[..., 1] - action[..., 2], action[..., 3] - action[..., 4]], axis=-1)
    return push * np.asarray(accel, dtype=np.float64)[..., None]


def integrate(
    pos: np.ndarray, vel: np.ndarray, force: np.ndarray, max_speed: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """Advances positions and velocities by one step of ``DT``; returns new arrays.

    The order of operations is mpe2's (position moves with the old velocity, then the velocity is
    damped, pushed by the force and capped), followed by the walls: a coordinate beyond
    ``±WALL`` is clamped and that velocity component set to zero.

    Args:
        pos: Positions, shape ``(..., 2)``.
        vel: Velocities, shape ``(..., 2)``.
        force: Forces (unit mass), shape ``(..., 2)``.
        max_speed: Speed caps, broadcastable to shape ``(...,)``.

    Returns:
        ``(pos, vel)`` after the step, same shapes as the inputs.
    """
    pos = pos + vel * DT
    vel = vel * (1 - DAMPING)
    vel = vel + force * DT
    # Same formula and operation order as mpe2, so that the results agree to the last bit.
    speed = np.sqrt(np.square(vel[..., 0]) + np.square(vel[..., 1]))
    cap = np.broadcast_to(np.asarray(max_speed, dtype=np.float64), speed.shape)
    too_fast = speed > cap
    safe_speed = np.where(too_fast, speed, 1.0)[..., None]
    vel = np.where(too_fast[..., None], vel / safe_speed * cap[..., None], vel)
    outside = np.abs(pos) > WALL
    pos = np.clip(pos, -WALL, WALL)
    vel = np.where(outside, 0.0, vel)
    return pos, vel


def distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distance between positions of shape ``(..., 2)``; shape ``(...,)``."""
    return np.sqrt(np.sum(np.square(a - b), axis=-1))


class TagGame:
    """State of one tagger and one runner (rows 0 and 1), both starting at rest at the centre."""

    ACCEL = np.array([TAGGER.accel, RUNNER.accel])
    MAX_SPEED = np.array([TAGGER.max_speed, RUNNER.max_speed])

    def __init__(self) -> None:
        self.pos = np.zeros((2, 2))
        self.vel = np.zeros((2, 2))

    def reset(self) -> None:
        """Puts both agents at rest at ``(0, 0)``."""
        self.pos = np.zeros((2, 2))
        self.vel = np.zeros((2, 2))

    def step(self, tagger_action: np.ndarray, runner_action: np.ndarray) -> float:
        """Advances the game by one step; returns the tagger-runner distance afterwards."""
        force = action_force(np.stack([tagger_action, runner_action]), self.ACCEL)
        self.pos, self.vel = integrate(self.pos, self.vel, force, self.MAX_SPEED)
        return float(distance(self.pos[0], self.pos[1]))

    def state(self) -> np.ndarray:
        """``(tagger pos, tagger vel, runner pos, runner vel)`` as float32, shape ``(8,)``."""
        return np.concatenate([self.pos[0], self.vel[0], self.pos[1], self.vel[1]]).astype(np.float32)
