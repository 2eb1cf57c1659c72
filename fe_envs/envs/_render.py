"""The ``"human"`` render mode of the fe/ environments: RGB frames shown in a pygame window."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.error import DependencyNotInstalled


class HumanWindow:
    """A window that shows RGB frames at a fixed rate, opened on the first frame.

    pygame comes with mpe2 (a dependency of fe-envs) and is imported only when a frame is shown.
    Only pygame's display is initialised (not its mixer), so headless machines with
    ``SDL_VIDEODRIVER=dummy`` work.

    Args:
        title: The window's caption.
        fps: Frames per second the window is held to (``metadata["render_fps"]``).
        scale: Each frame pixel is shown as ``scale`` x ``scale`` screen pixels.
    """

    def __init__(self, title: str, fps: int, scale: int = 1) -> None:
        self.title = title
        self.fps = fps
        self.scale = scale
        self._screen: Any = None
        self._clock: Any = None

    def show(self, frame: np.ndarray) -> None:
        """Draws ``frame``, an (H, W, 3) uint8 array, and waits until the next frame is due."""
        try:
            import pygame
        except ImportError as error:
            raise DependencyNotInstalled('render_mode="human" needs pygame: pip install pygame-ce') from error
        height, width = frame.shape[0] * self.scale, frame.shape[1] * self.scale
        if self._screen is None:
            pygame.display.init()
            pygame.display.set_caption(self.title)
            self._screen = pygame.display.set_mode((width, height))
            self._clock = pygame.time.Clock()
        surface = pygame.surfarray.make_surface(np.ascontiguousarray(frame.transpose(1, 0, 2)))
        self._screen.blit(pygame.transform.scale(surface, (width, height)), (0, 0))
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        """Closes the window, if one was opened."""
        if self._screen is not None:
            import pygame

            pygame.display.quit()
            self._screen = None
