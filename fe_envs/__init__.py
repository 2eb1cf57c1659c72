"""fe-envs: zero-shot reinforcement learning with function encoders.

Importing this package registers the ``fe/`` environment ids with Gymnasium. It imports neither MuJoCo,
ALE nor torch: each environment module, and the function encoder, is imported when first used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"
__all__ = ["FunctionEncoder", "__version__"]

if TYPE_CHECKING:
    from fe_envs.encoder import FunctionEncoder


def _register(env_id: str, entry_point: str, **kwargs: Any) -> None:
    # Re-importing (e.g. importlib.reload in a notebook) must not warn about re-registration.
    if env_id not in registry:
        register(id=env_id, entry_point=entry_point, **kwargs)


_register(
    "fe/HalfCheetahHiP-v0",
    "fe_envs.envs.half_cheetah_hip:HalfCheetahHiPEnv",
    max_episode_steps=1000,
)
_register(
    "fe/HalfCheetahHiP-OOD-v0",
    "fe_envs.envs.half_cheetah_hip:HalfCheetahHiPEnv",
    max_episode_steps=1000,
    kwargs={"ranges": "ood"},
)
_register(
    "fe/TagPO-v0",
    "fe_envs.envs.tag:TagPOEnv",
    max_episode_steps=50,
)
_register(
    "fe/MsPacmanGoal-v0",
    "fe_envs.envs.ms_pacman_goal:MsPacmanGoalEnv",
    max_episode_steps=50,
)


def __getattr__(name: str) -> Any:
    # Lazy so that `import fe_envs` stays cheap (no torch until the encoder is used).
    if name == "FunctionEncoder":
        from fe_envs.encoder import FunctionEncoder

        return FunctionEncoder
    raise AttributeError(f"module 'fe_envs' has no attribute {name!r}")
