"""The argument checks and seeding every fe/ environment shares, so that all three word them alike."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from numbers import Integral
from typing import Any

import numpy as np

STEP_BEFORE_RESET = (
    "call reset() before step(): the environment has no episode yet (a copy made with pickle or "
    "copy.deepcopy starts without one, since only the constructor arguments are copied)"
)
"""The ``RuntimeError`` message of ``step`` on an environment that has not been reset."""


def check_n_example_points(value: Any) -> int:
    """Returns ``value`` as an ``int`` if it is a whole number >= 0 (Python or numpy integer).

    Booleans and floats are refused, even ``2.0``: a float here is almost always a mistake.

    Raises:
        ValueError: If ``value`` is not an integer >= 0.
    """
    if isinstance(value, bool) or not isinstance(value, Integral) or value < 0:
        raise ValueError(f"expected n_example_points to be an int >= 0, received {value!r}")
    return int(value)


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
