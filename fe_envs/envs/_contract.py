"""The argument checks and seeding every fe/ environment shares, so that all three word them alike."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from numbers import Integral, Real
from typing import Any

import numpy as np

STEP_BEFORE_RESET = (
    "call reset() before step(): the environment has no episode yet (a copy made with pickle or "
    "copy.deepcopy starts without one, since only the constructor arguments are copied)"
)
"""The ``RuntimeError`` message of ``step`` on an environment that has not been reset."""


MAX_EXAMPLE_POINTS = 1_000_000
"""The most example points one reset may draw: 100x the largest default (10 000, Tag's and Ms. Pac-Man's),
a square for Pac-Man's grid (1000 x 1000), 16 MB of Tag's data. Without a limit a typo (``10**9``: 15 GiB)
would allocate before anything else fails."""

MAX_THREADS = 256
"""The most threads an env may simulate example transitions with (each holds its own MjData)."""

MAX_FRAME_SKIP = 1000
"""The most physics steps one env step may take (10 s of simulated time at MuJoCo's 0.01 s)."""


def check_size(name: str, value: Any, low: int, high: int, why: str = "") -> int:
    """Returns ``value`` as an ``int`` if it is a whole number in ``[low, high]`` (Python or numpy integer).

    Booleans and floats are refused, even ``2.0``: a float here is almost always a mistake. ``why``
    explains the upper limit in its message.

    Raises:
        ValueError: If ``value`` is not an integer in ``[low, high]``; the message names ``name``.
    """
    if isinstance(value, bool) or not isinstance(value, Integral) or value < low:
        raise ValueError(f"expected {name} to be an int >= {low}, received {value!r}")
    if value > high:
        raise ValueError(
            f"expected {name} to be an int <= {high}{f' ({why})' if why else ''}, received {value!r}"
        )
    return int(value)


def check_n_example_points(value: Any) -> int:
    """Returns ``value`` as an ``int`` if it is a whole number in ``[0, MAX_EXAMPLE_POINTS]``.

    Raises:
        ValueError: If ``value`` is not an integer in that range.
    """
    return check_size(
        "n_example_points", value, 0, MAX_EXAMPLE_POINTS, "the limit on example points per reset"
    )


def check_n_threads(value: Any) -> int | None:
    """Returns ``value`` if it is None (the env's own choice) or an int in ``[1, MAX_THREADS]``.

    Raises:
        ValueError: If ``value`` is neither (0 and negative counts are refused, not read as the default).
    """
    if value is None:
        return None
    return check_size("n_threads", value, 1, MAX_THREADS, "threads simulating example transitions")


def check_reset_options(options: Mapping[str, Any] | None, accepted: Iterable[str]) -> dict[str, Any]:
    """Returns ``options`` as a new dict (``{}`` for ``None``) after refusing unknown keys by name.

    Raises:
        ValueError: If ``options`` is not a mapping or has a key outside ``accepted``.
    """
    accepted = list(accepted)
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"expected reset options to be a dict or None, received {options!r}")
    unknown = sorted(set(options) - set(accepted), key=str)
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; accepted: {accepted}")
    return dict(options)


def check_keywords(owner: str, given: Iterable[str], accepted: Iterable[str]) -> None:
    """Refuses keyword arguments outside ``accepted`` by name, listing the accepted ones.

    Raises:
        TypeError: If a name in ``given`` is not in ``accepted`` (the error Python itself raises for an
            unexpected keyword, with the list added).
    """
    accepted = list(accepted)
    unknown = sorted(set(given) - set(accepted))
    if unknown:
        raise TypeError(f"{owner} got unknown keyword argument(s) {unknown}; accepted: {accepted}")


def spawn_generators(seed: int | None, n: int) -> tuple[np.random.Generator, ...]:
    """``n`` independent generators spawned from ``seed`` (fresh OS entropy for ``None``).

    Streams spawned this way neither shift ``self.np_random``'s draws nor depend on them, so, for
    example, the sequence of tasks does not change with the number of example points.
    """
    return tuple(np.random.default_rng(child) for child in np.random.SeedSequence(seed).spawn(n))


MAX_STEPS_BETWEEN_TASK_CHANGES = 1_000_000_000
"""The longest schedule ``task_change_every`` accepts (far beyond any registered episode)."""

NO_TASK_CHANGE = -1
"""``TaskChanges.next_change``'s answer when the task never changes (no step has this number)."""


class TaskChanges:
    """When the hidden task changes within an episode: every ``every`` steps, or at a seeded random rate.

    Steps are numbered from 1 after each reset. The first step always runs under the reset's task (the
    one its ``function_data`` describes); with ``every = N`` the task changes before steps N + 1,
    2N + 1, ...; with ``rate = p`` before each later step with probability p, independently, so the
    steps between changes are geometric with mean 1/p (drawn once per change, not once per step).

    Args:
        every: steps between changes, 1 to ``MAX_STEPS_BETWEEN_TASK_CHANGES``, or None.
        rate: the probability of a change before each step after the first, in [0, 1] (0: none).

    Raises:
        ValueError: on a schedule that is not a whole number in range, a rate that is not a number in
            [0, 1], or both given (they are two ways of saying when; one is used).
    """

    def __init__(self, every: int | None = None, rate: float = 0.0) -> None:
        if every is not None:
            every = check_size(
                "task_change_every", every, 1, MAX_STEPS_BETWEEN_TASK_CHANGES, "steps between task changes"
            )
        # bool is an int: True would otherwise read as a change before every step.
        if isinstance(rate, bool) or not isinstance(rate, Real) or not 0.0 <= rate <= 1.0:
            raise ValueError(
                f"expected task_change_rate to be a number in [0, 1] (the probability of a task change "
                f"before each step; 0 for none), received {rate!r}"
            )
        if every is not None and rate > 0:
            raise ValueError(
                f"task_change_every and task_change_rate are exclusive (a schedule or a random rate), "
                f"received task_change_every={every!r} and task_change_rate={rate!r}"
            )
        self.every = every
        self.rate = float(rate)

    @property
    def enabled(self) -> bool:
        """Whether the task changes within an episode at all."""
        return self.every is not None or self.rate > 0

    def next_change(self, step: int, rng: np.random.Generator) -> int:
        """The step before which the task next changes, after a change (or reset: 1) at ``step``.

        Draws from ``rng`` only for a random rate, and only when enabled.
        """
        if self.every is not None:
            return step + self.every
        if self.rate > 0:
            return step + int(rng.geometric(self.rate))
        return NO_TASK_CHANGE
