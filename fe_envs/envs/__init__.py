"""The environment families, one module each; the registry in ``fe_envs/__init__.py`` names their ids.

Public beside the environments: each family's parameter table or assets (``cheetah_params``,
``tag_league``, ``pacman_goals``), the simulators the asset builders share (``cheetah_model``,
``tag_physics``, ``pacman_emulator``), and the size limits every env checks its arguments against.
Modules with a leading underscore are this package's own.
"""

from fe_envs.envs._contract import (
    MAX_EXAMPLE_POINTS,
    MAX_FRAME_SKIP,
    MAX_STEPS_BETWEEN_TASK_CHANGES,
    MAX_THREADS,
)

__all__ = ["MAX_EXAMPLE_POINTS", "MAX_FRAME_SKIP", "MAX_STEPS_BETWEEN_TASK_CHANGES", "MAX_THREADS"]
