"""Where a context vector goes in an observation: appended to a flat Box, or a key beside the observation."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

OBSERVATIONS = ("auto", "concat", "dict")
CONTEXT_KEY = "context"


def concatenated_box(base: spaces.Box, extra: spaces.Box) -> spaces.Box:
    """The Box of ``concatenate([obs, extra])``, in the wider of the base dtype and float32."""
    dtype = np.result_type(base.dtype, np.float32)
    return spaces.Box(
        np.concatenate([base.low, extra.low]).astype(dtype),
        np.concatenate([base.high, extra.high]).astype(dtype),
        dtype=dtype,
    )


def is_flat_box(space: spaces.Space) -> bool:
    """Whether ``space`` is a 1-D Box, the only kind a context can be concatenated to."""
    return isinstance(space, spaces.Box) and len(space.shape) == 1


class ContextLayout:
    """Combines observations of ``base`` with a context vector of ``context``, in one of three modes.

    - ``"concat"``: a 1-D Box observation with the context appended (the space's dtype is the wider of the
      base dtype and float32);
    - ``"dict"``: ``{"observation": obs, "context": c}``, or, when ``base`` is itself a Dict, its keys with
      ``"context"`` added (so Stable-Baselines3's ``MultiInputPolicy``, which takes no nested Dicts,
      reads it);
    - ``"auto"``: ``"concat"`` for a 1-D Box, ``"dict"`` for anything else (images, Dicts).

    Both context wrappers (the function encoder's and the oracle's) use it, so an agent reads the context
    of either under the same key.

    Args:
        base: the wrapped environment's observation space.
        context: a 1-D Box, the context's space.
        mode: ``"auto"``, ``"concat"`` or ``"dict"``.
        owner: the wrapper's name, for error messages.

    Raises:
        ValueError: on an unknown mode, ``"concat"`` of a space that is not a 1-D Box, or a Dict
            observation that already has a ``"context"`` key.
    """

    def __init__(self, base: spaces.Space, context: spaces.Box, mode: str, owner: str) -> None:
        if mode not in OBSERVATIONS:
            raise ValueError(f"{owner}: observation must be one of {OBSERVATIONS}, got {mode!r}")
        if mode == "auto":
            mode = "concat" if is_flat_box(base) else "dict"
        if mode == "concat" and not is_flat_box(base):
            raise ValueError(
                f"{owner}(observation='concat') needs a 1-D Box observation space, got {base}; "
                "use observation='dict' or 'auto' (or flatten the observations first)"
            )
        self.mode = mode
        self._merge = mode == "dict" and isinstance(base, spaces.Dict)
        if self._merge:
            if CONTEXT_KEY in base.spaces:
                raise ValueError(
                    f"{owner}: the observation space already has a {CONTEXT_KEY!r} key "
                    f"({sorted(base.spaces)}); it would be overwritten"
                )
            self.space: spaces.Space = spaces.Dict({**base.spaces, CONTEXT_KEY: context})
        elif mode == "dict":
            self.space = spaces.Dict({"observation": base, CONTEXT_KEY: context})
        else:
            self.space = concatenated_box(base, context)

    def combine(self, obs: Any, context: np.ndarray) -> Any:
        """The observation of ``obs`` with ``context`` (copied, so callers may reuse their array)."""
        if self._merge:
            return {**obs, CONTEXT_KEY: context.copy()}
        if self.mode == "dict":
            return {"observation": obs, CONTEXT_KEY: context.copy()}
        return np.concatenate([obs, context]).astype(self.space.dtype, copy=False)
