"""fe-envs: zero-shot reinforcement learning with function encoders.

Importing this package registers the ``fe/`` environment ids listed in ``fe_envs.catalog`` with Gymnasium.
It imports neither MuJoCo, ALE nor torch: each environment module, and the function encoder, is imported
when first used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from gymnasium.envs.registration import register, registry

from fe_envs.catalog import FAMILIES

__version__ = "0.1.0"
__all__ = ["FunctionEncoder", "__version__"]

if TYPE_CHECKING:
    from fe_envs.encoder import FunctionEncoder


def _register_catalog() -> None:
    for family in FAMILIES:
        for registration in family.registrations:
            # Re-importing (e.g. importlib.reload in a notebook) must not warn about re-registration.
            if registration.id in registry:
                continue
            vector_entry_point = registration.vector_entry_point or family.vector_entry_point
            extra = {"vector_entry_point": vector_entry_point} if vector_entry_point else {}
            register(
                id=registration.id,
                entry_point=family.entry_point,
                max_episode_steps=registration.max_episode_steps,
                kwargs=dict(registration.kwargs),
                # Gymnasium 1.4's passive checker marks the first reset checked before checking it: when
                # that reset raises (a refused option), the first step after a later good reset fails
                # with "cannot unpack non-iterable NoneType". The suite runs check_env on every id
                # instead; gym.make(..., disable_env_checker=False) still turns the checker on.
                disable_env_checker=True,
                **extra,
            )


_register_catalog()


def __getattr__(name: str) -> Any:
    # Lazy so that `import fe_envs` stays cheap (no torch until the encoder is used).
    if name == "FunctionEncoder":
        from fe_envs.encoder import FunctionEncoder

        return FunctionEncoder
    raise AttributeError(f"module 'fe_envs' has no attribute {name!r}")
