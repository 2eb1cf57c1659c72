"""The shipped runner league: small MLP policies evaluated in numpy.

A runner sees only its own 2-D position and answers with a deterministic action in ``[0, 1]^5``.
The weights live in ``fe_envs/assets/tag/runners.npz`` (league v0, of ``fe/TagPO-v0``) and
``runners_v1.npz`` and ``runners_v2.npz`` (leagues v1 and v2, of ``fe/TagPO-v1`` and ``-v2``), made by ``scripts/train_league.py``; see
``fe_envs/assets/tag/README.md``. No torch is needed here, so forked vector-env workers are safe.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from importlib import resources
from pathlib import Path

import numpy as np

LAYER_KEYS = ("w1", "b1", "w2", "b2", "w3", "b3")
"""Array names of one MLP ``2 -> H -> H -> 5`` (tanh, tanh, sigmoid), in forward order."""
ACTIONS = 5
_BLOCK = 128  # rows per product: 128 * 32 * 32 stays under OpenBLAS's multi-threading threshold


def mlp_actions(weights: Mapping[str, np.ndarray], x: np.ndarray) -> np.ndarray:
    """Evaluates one or many runner MLPs on positions.

    Shared by the environments and the training script, so both compute exactly the same policy.
    Leading dimensions broadcast: weights of shape ``(..., 2, H)`` with ``x`` of shape
    ``(..., d, 2)`` evaluate a batch of policies, each on its own ``d`` positions.

    Args:
        weights: ``w1 (..., 2, H)``, ``b1 (..., 1, H)``, ``w2 (..., H, H)``, ``b2 (..., 1, H)``,
            ``w3 (..., H, 5)``, ``b3 (..., 1, 5)``.
        x: Positions, shape ``(..., d, 2)``.

    Returns:
        Actions in ``(0, 1)``, shape ``(..., d, 5)``, in the dtype of the weights.
    """
    h = np.tanh(x @ weights["w1"] + weights["b1"])
    h = np.tanh(h @ weights["w2"] + weights["b2"])
    # The logistic function written with tanh: it cannot overflow for large logits.
    return 0.5 + 0.5 * np.tanh(0.5 * (h @ weights["w3"] + weights["b3"]))


class RunnerLeague:
    """A frozen set of runner policies with a train / (validation /) test split.

    Args:
        weights: The stacked MLP arrays (leading axis = runner index), see `mlp_actions`.
        train_ids: League indices of the training runners.
        test_ids: League indices of the held-out runners.
        validation_ids: League indices of the validation runners (league v2), on which choices are made
            without the held-out runners; empty for leagues without them.

    Raises:
        ValueError: If arrays are missing or inconsistent, or the three sets do not partition the league.
    """

    def __init__(
        self,
        weights: Mapping[str, np.ndarray],
        train_ids: np.ndarray,
        test_ids: np.ndarray,
        validation_ids: np.ndarray = (),
    ) -> None:
        missing = [key for key in LAYER_KEYS if key not in weights]
        if missing:
            raise ValueError(f"expected league arrays {LAYER_KEYS}, missing {missing}")
        sizes = {weights[key].shape[0] for key in LAYER_KEYS}
        if len(sizes) != 1:
            raise ValueError(f"expected one league size across arrays, received sizes {sizes}")
        self.size: int = sizes.pop()
        self.weights = {key: _read_only(weights[key].astype(np.float32)) for key in LAYER_KEYS}
        self.train_ids: tuple[int, ...] = tuple(int(i) for i in train_ids)
        self.test_ids: tuple[int, ...] = tuple(int(i) for i in test_ids)
        self.validation_ids: tuple[int, ...] = tuple(int(i) for i in validation_ids)
        split = sorted(self.train_ids + self.validation_ids + self.test_ids)
        if split != list(range(self.size)):
            raise ValueError(
                f"expected train_ids, validation_ids and test_ids to partition range({self.size}), "
                f"received train {self.train_ids}, validation {self.validation_ids} and test {self.test_ids}"
            )
        self._single = [{key: self.weights[key][i] for key in LAYER_KEYS} for i in range(self.size)]

    @classmethod
    def from_file(cls, path: str | Path) -> RunnerLeague:
        """Loads a league written by ``scripts/train_league.py``."""
        with np.load(path) as data:
            arrays = {key: data[key] for key in data.files}
        return cls(arrays, arrays["train_ids"], arrays["test_ids"], arrays.get("validation_ids", ()))

    def actions(self, runner: int, x: np.ndarray) -> np.ndarray:
        """Actions of runner ``runner`` at positions ``x`` ``(d, 2)``: float32, shape ``(d, 5)``."""
        x = np.asarray(x, dtype=np.float32)
        d = x.shape[0]
        if d <= _BLOCK:
            return mlp_actions(self._single[runner], x)
        # Evaluated as a stack of small blocks: OpenBLAS then keeps each product on one thread.
        # One large product goes multi-threaded, which on a busy machine (vector envs, other
        # jobs) made a 10,000-point evaluation ~50x slower in our measurements.
        blocks = np.zeros((-(-d // _BLOCK), _BLOCK, 2), dtype=np.float32)
        blocks.reshape(-1, 2)[:d] = x
        return mlp_actions(self._single[runner], blocks).reshape(-1, ACTIONS)[:d]


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


LEAGUE_FILES: dict[str, str] = {"v0": "runners.npz", "v1": "runners_v1.npz", "v2": "runners_v2.npz"}
"""League version -> its file in ``fe_envs/assets/tag``."""


def league_path(version: str = "v0") -> Path:
    """Path of the shipped league file of ``version`` (a key of `LEAGUE_FILES`).

    Raises:
        ValueError: If ``version`` is not a shipped league.
    """
    if version not in LEAGUE_FILES:
        raise ValueError(f"expected a league version in {tuple(LEAGUE_FILES)}, received {version!r}")
    return Path(str(resources.files("fe_envs") / "assets" / "tag" / LEAGUE_FILES[version]))


@functools.cache
def load_league(version: str = "v0") -> RunnerLeague:
    """The shipped league ``version``, loaded once per process (its arrays are read-only)."""
    return RunnerLeague.from_file(league_path(version))


def default_league_path() -> Path:
    """Path of the league v0 file (``fe/TagPO-v0``'s)."""
    return league_path("v0")


def default_league() -> RunnerLeague:
    """League v0, the one ``fe/TagPO-v0`` plays (see `load_league` for the others)."""
    return load_league("v0")
