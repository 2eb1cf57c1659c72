"""Pictures of the tag game: the arena, both players and the runner's recent path."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from fe_envs.envs.tag_physics import RUNNER, TAGGER, WALL

FRAME_SIZE = 256
"""Rendered frames are ``FRAME_SIZE`` x ``FRAME_SIZE`` RGB pixels, showing ``[-1, 1]^2``."""
PATH_LENGTH = 20
"""How many of the runner's latest positions the path shows."""
RENDER_FPS = 10
"""One game step is 0.1 s."""
BACKGROUND, ARENA, WALL_RGB = (40, 40, 40), (235, 235, 235), (90, 90, 90)
TAGGER_RGB, RUNNER_RGB, PATH_RGB = (217, 72, 60), (60, 140, 217), (150, 190, 230)


def _pixel(xy: Sequence[float]) -> tuple[int, int]:
    # World y points up, image rows down.
    half = FRAME_SIZE / 2
    return int(round(half + xy[0] * half)), int(round(half - xy[1] * half))


def draw_frame(tagger: np.ndarray, runner: np.ndarray, runner_path: Sequence[np.ndarray]) -> np.ndarray:
    """An RGB picture of the game, uint8 ``(FRAME_SIZE, FRAME_SIZE, 3)``.

    Args:
        tagger: The tagger's position, shape ``(2,)``.
        runner: The runner's position, shape ``(2,)``.
        runner_path: The runner's earlier positions, oldest first (drawn as a line to ``runner``).
    """
    frame = np.empty((FRAME_SIZE, FRAME_SIZE, 3), np.uint8)
    frame[:] = BACKGROUND
    cv2.rectangle(frame, _pixel((-WALL, WALL)), _pixel((WALL, -WALL)), ARENA, thickness=-1)
    cv2.rectangle(frame, _pixel((-WALL, WALL)), _pixel((WALL, -WALL)), WALL_RGB, thickness=2)
    points = np.array([_pixel(p) for p in [*runner_path, runner]], np.int32)
    if len(points) > 1:
        cv2.polylines(frame, [points], isClosed=False, color=PATH_RGB, thickness=2, lineType=cv2.LINE_AA)
    scale = FRAME_SIZE / 2
    for body, position, colour in ((RUNNER, runner, RUNNER_RGB), (TAGGER, tagger, TAGGER_RGB)):
        radius = max(2, int(round(body.size * scale)))
        cv2.circle(frame, _pixel(position), radius, colour, thickness=-1, lineType=cv2.LINE_AA)
    return frame
