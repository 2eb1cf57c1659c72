"""The hidden parameters of fe/HalfCheetahHiP: one table that the sampler, the docs and the tests read."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class HiddenParameter:
    """One hidden parameter, sampled as a ratio of its default value.

    Attributes:
        name: key in ``reset(options={"hidden_params": {...}})`` and in ``hidden_param_names``.
        default: the stock model's value (ratio 1).
        unit: unit of ``default``.
        train: (low, high) ratio range of fe/HalfCheetahHiP-v0.
        ood: (low, high) ratio range of fe/HalfCheetahHiP-OOD-v0; ratios inside ``train`` are excluded.
        min_ratio: smallest physically valid ratio (lengths must stay positive).
        min_inclusive: whether ``min_ratio`` itself is valid.
        description: what the parameter changes in the model.
        max_ratio: largest accepted ratio (a body far outside any gait, or a typo such as 1e300 that
            would reach MuJoCo and overflow ``info["task"]``, float32, to inf).
    """

    name: str
    default: float
    unit: str
    train: tuple[float, float]
    ood: tuple[float, float]
    min_ratio: float
    min_inclusive: bool
    description: str
    max_ratio: float


def _length(segment: str, half_length: float, what: str) -> HiddenParameter:
    return HiddenParameter(
        f"{segment}_length",
        half_length,
        "m (capsule half-length)",
        (0.5, 1.5),
        (0.3, 1.7),
        0.0,
        False,
        f"length of the {what}: capsule half-length, its offset and the child joint's position",
        max_ratio=10.0,
    )


def _gear(segment: str, gear: float) -> HiddenParameter:
    return HiddenParameter(
        f"{segment}_gear",
        gear,
        "N·m per unit control",
        (0.0, 2.0),
        (0.0, 3.0),
        0.0,
        True,
        f"gear (torque scale) of the {segment} actuator",
        max_ratio=1e4,  # divergence is handled (info["unstable"]), and tests provoke it at 1e4
    )


HIDDEN_PARAMETERS: tuple[HiddenParameter, ...] = (
    HiddenParameter(
        "friction",
        0.4,
        "sliding friction coefficient",
        (0.5, 2.0),
        (0.25, 3.0),
        0.0,
        True,
        "sliding friction of every geom (floor included)",
        max_ratio=100.0,
    ),
    HiddenParameter(
        "torso_length",
        1.0,
        "m (full length)",
        (0.5, 1.5),
        (0.3, 1.7),
        0.0,
        False,
        "torso capsule from -0.5r to 0.5r m, head at 0.5r + 0.1 m, thighs attached at its ends",
        max_ratio=10.0,
    ),
    _length("bthigh", 0.145, "back thigh"),
    _length("bshin", 0.15, "back shin"),
    _length("bfoot", 0.094, "back foot"),
    _length("fthigh", 0.133, "front thigh"),
    _length("fshin", 0.106, "front shin"),
    _length("ffoot", 0.07, "front foot"),
    _gear("bthigh", 120.0),
    _gear("bshin", 90.0),
    _gear("bfoot", 60.0),
    _gear("fthigh", 120.0),
    _gear("fshin", 60.0),
    _gear("ffoot", 30.0),
)
NAMES: tuple[str, ...] = tuple(p.name for p in HIDDEN_PARAMETERS)
INDEX: dict[str, int] = {name: i for i, name in enumerate(NAMES)}
LENGTHS = slice(1, 8)
GEARS = slice(8, 14)


@dataclass(frozen=True)
class RatioRanges:
    """Per-parameter sampling bands: uniform on [outer) minus the open interval ``hole`` (if any)."""

    low: np.ndarray
    high: np.ndarray
    hole_low: np.ndarray
    hole_high: np.ndarray

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """One ratio vector: each parameter uniform on its band, excluding its hole."""
        widths_below = self.hole_low - self.low
        widths = (self.high - self.low) - (self.hole_high - self.hole_low)
        u = rng.uniform(size=len(NAMES)) * widths
        # Map u along the band with the hole cut out: below the hole, or shifted past it.
        return np.where(u < widths_below, self.low + u, self.hole_high + (u - widths_below))


def _check_ratio(param: HiddenParameter, value: float, where: str) -> None:
    too_small = value < param.min_ratio or (value == param.min_ratio and not param.min_inclusive)
    if not np.isfinite(value) or too_small:
        bound = ">=" if param.min_inclusive else ">"
        raise ValueError(
            f"{where}: the ratio of {param.name!r} must be finite and {bound} {param.min_ratio} "
            f"({param.description}); got {value!r}"
        )
    if value > param.max_ratio:
        raise ValueError(
            f"{where}: the ratio of {param.name!r} must be <= {param.max_ratio:g} (the accepted range is"
            f" {'[' if param.min_inclusive else '('}{param.min_ratio:g}, {param.max_ratio:g}]); got {value!r}"
        )


def make_ranges(ranges: str | Mapping[str, Any]) -> RatioRanges:
    """Builds sampling bands from ``"train"``, ``"ood"`` or a mapping of overrides.

    A mapping starts from the training ranges and overrides the parameters it names, each with a
    (low, high) ratio pair or a single ratio (fixing that parameter); the key ``"base"`` may name
    ``"train"`` or ``"ood"`` as the starting point.
    """
    if isinstance(ranges, str):
        ranges = {"base": ranges}
    if not isinstance(ranges, Mapping):
        raise TypeError(f"ranges must be 'train', 'ood' or a mapping, got {type(ranges).__name__}")
    overrides = dict(ranges)
    base = overrides.pop("base", "train")
    if base not in ("train", "ood"):
        raise ValueError(f"ranges base must be 'train' or 'ood', got {base!r}")
    unknown = sorted(set(overrides) - set(NAMES))
    if unknown:
        raise ValueError(f"unknown hidden parameter(s) {unknown} in ranges; known: {list(NAMES)}")
    low, high, hole_low, hole_high = (np.zeros(len(NAMES)) for _ in range(4))
    for i, param in enumerate(HIDDEN_PARAMETERS):
        lo, hi = param.ood if base == "ood" else param.train
        hole = param.train if base == "ood" else (lo, lo)
        if param.name in overrides:
            value = overrides[param.name]
            pair = (value, value) if np.isscalar(value) else tuple(value)
            if len(pair) != 2:
                raise ValueError(
                    f"ranges[{param.name!r}] must be a ratio or a (low, high) pair, got {value!r}"
                )
            lo, hi = float(pair[0]), float(pair[1])
            hole = (lo, lo)
            for bound in (lo, hi):
                _check_ratio(param, bound, f"ranges[{param.name!r}]")
            if lo > hi:
                raise ValueError(f"ranges[{param.name!r}] has low {lo} > high {hi}")
        # A hole is only cut out where it lies inside the band (gears' OOD band starts at 0).
        h_lo, h_hi = max(hole[0], lo), min(hole[1], hi)
        if h_lo >= h_hi:
            h_lo = h_hi = lo
        low[i], high[i], hole_low[i], hole_high[i] = lo, hi, h_lo, h_hi
    return RatioRanges(low, high, hole_low, hole_high)


def parse_hidden_params(value: Any) -> np.ndarray:
    """A ratio vector from an array of 14 ratios or a name → ratio mapping (others at 1)."""
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - set(NAMES))
        if unknown:
            raise ValueError(f"unknown hidden parameter(s) {unknown}; known: {list(NAMES)}")
        ratios = np.ones(len(NAMES))
        for name, ratio in value.items():
            if not np.isscalar(ratio):
                raise ValueError(f"hidden_params[{name!r}] must be a single ratio, got {ratio!r}")
            ratios[INDEX[name]] = float(ratio)
    else:
        ratios = np.asarray(value, dtype=np.float64)
        if ratios.shape != (len(NAMES),):
            raise ValueError(
                f"hidden_params must be {len(NAMES)} ratios in the order of hidden_param_names or a "
                f"name -> ratio mapping; got an array of shape {ratios.shape}"
            )
    for param, ratio in zip(HIDDEN_PARAMETERS, ratios, strict=True):
        _check_ratio(param, float(ratio), "hidden_params")
    return ratios
