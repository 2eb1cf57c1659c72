"""The Ms. Pac-Man emulator core shared by the goal environment and its goal-set script.

One ALE instance, the paper's five actions, a 4-frame skip (one sub-step; an agent step of the paper's
code is three of them), and a deterministic start state taken once after the game's intro. The constants were measured on ale-py 0.12 with its bundled
``ms_pacman`` ROM; ``tests/envs/test_ms_pacman_goal.py`` re-checks each of them.
"""

from __future__ import annotations

from numbers import Real

import ale_py
import numpy as np
from ale_py import roms

#: The paper's action set, in order: NOOP, UP, RIGHT, LEFT, DOWN.
ACTIONS: tuple[ale_py.Action, ...] = (
    ale_py.Action.NOOP,
    ale_py.Action.UP,
    ale_py.Action.RIGHT,
    ale_py.Action.LEFT,
    ale_py.Action.DOWN,
)
ACTION_NAMES: tuple[str, ...] = ("NOOP", "UP", "RIGHT", "LEFT", "DOWN")
FRAME_SKIP = 4
#: No-op frames after ``reset_game`` while the intro tune plays and the joystick is ignored.
#: Ms. Pac-Man first moves on frame 265, whatever is pressed; the start state is the frame before.
INTRO_FRAMES = 264
#: RAM addresses of Ms. Pac-Man's position (x rightwards, y downwards, 1 unit = 1 screen pixel).
RAM_X, RAM_Y = 10, 16
#: RAM byte 39 is an animation timer: 255 during play, 51-53 in the pause after a ghost is eaten,
#: 73..83 through the death animation. It jumps to 73 on the frame Ms. Pac-Man is caught, 75-81
#: frames before ``ale.lives()`` drops.
RAM_TIMER = 39
DEATH_TIMER_RANGE = (73, 83)
#: The sprite is drawn one frame late: its bounding-box centre is within 1 px of
#: (x_prev - 8.5, y_prev + 5.5), where (x_prev, y_prev) is the RAM position one frame earlier.
SPRITE_OFFSET = (-8.5, 5.5)
#: Ms. Pac-Man's colour in the RGB frame (no other object in the maze area has it).
SPRITE_RGB = (210, 164, 74)
SCREEN_SHAPE = (210, 160)


class PacmanEmulator:
    """Ms. Pac-Man in one ALE instance, stepped in agent steps of ``FRAME_SKIP`` frames.

    Sticky actions follow ALE v5 semantics (on each frame, with probability
    ``repeat_action_probability``, the previous frame's action is repeated), but the draws come
    from a generator the caller passes, so that all randomness is seeded through the environment.

    Args:
        repeat_action_probability: probability of repeating the previous frame's action, in [0, 1).

    Raises:
        ValueError: if ``repeat_action_probability`` is outside [0, 1).
    """

    def __init__(self, repeat_action_probability: float = 0.0) -> None:
        if (
            isinstance(repeat_action_probability, bool)
            or not isinstance(repeat_action_probability, Real)
            or not 0.0 <= repeat_action_probability < 1.0
        ):
            raise ValueError(
                f"repeat_action_probability must be in [0, 1), got {repeat_action_probability!r}"
            )
        self.repeat_action_probability = float(repeat_action_probability)
        self.ale = ale_py.ALEInterface()
        self.ale.setLoggerMode(ale_py.LoggerMode.Error)
        # ALE's own sticky actions draw from ALE's RNG, which only a ROM reload reseeds.
        self.ale.setFloat("repeat_action_probability", 0.0)
        self.ale.loadROM(roms.get_rom_path("ms_pacman"))
        self.ale.reset_game()
        for _ in range(INTRO_FRAMES):
            self.ale.act(ACTIONS[0])
        self.start_state = self.ale.cloneState()
        self.start_lives = self.ale.lives()
        # restoreState restores RAM and CPU but not the frame buffer: keep the start screens.
        self._start_gray = self.ale.getScreenGrayscale()
        self._start_rgb = self.ale.getScreenRGB()
        self._at_start = True
        self._ram = np.zeros(128, dtype=np.uint8)
        self._prev_action = ACTIONS[0]

    def reset(self) -> None:
        """Restores the post-intro start state (the same state every time)."""
        self.ale.restoreState(self.start_state)
        self._prev_action = ACTIONS[0]
        self._at_start = True

    def clone(self) -> ale_py.ALEState:
        """Returns a snapshot of the emulator state (used by the goal-set search)."""
        return self.ale.cloneState()

    def restore(self, state: ale_py.ALEState) -> None:
        """Restores a :meth:`clone` snapshot; the screen stays stale until the next step."""
        self.ale.restoreState(state)
        self._prev_action = ACTIONS[0]
        self._at_start = False

    def step(
        self,
        action: int,
        rng: np.random.Generator | None = None,
        screens: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> bool:
        """Plays one agent step: ``FRAME_SKIP`` frames of ``action``, ending early if she is caught.

        Args:
            action: index into :data:`ACTIONS` (validated by the caller).
            rng: generator for sticky-action draws; needed when ``repeat_action_probability > 0``.
            screens: two (210, 160) uint8 buffers for the grayscale screens of the last two frames
                (the second-to-last in ``screens[0]``), or ``None`` to skip reading the screen.
                When she is caught early, both hold the frame she was caught on.

        Returns:
            Whether Ms. Pac-Man was caught (death animation started or a life lost) in the step.
        """
        ale = self.ale
        chosen = ACTIONS[action]
        sticky = (
            rng.random(FRAME_SKIP) < self.repeat_action_probability
            if self.repeat_action_probability > 0.0
            else None
        )
        self._at_start = False
        for frame in range(FRAME_SKIP):
            executed = self._prev_action if sticky is not None and sticky[frame] else chosen
            ale.act(executed)
            self._prev_action = executed
            if self.caught():
                if screens is not None:
                    ale.getScreenGrayscale(screens[1])
                    screens[0][...] = screens[1]
                return True
            if screens is not None and frame >= FRAME_SKIP - 2:
                ale.getScreenGrayscale(screens[frame - FRAME_SKIP + 2])
        return False

    def agent_step(self, action: int, sub_steps: int, rng: np.random.Generator | None = None) -> bool:
        """Plays ``sub_steps`` steps of :meth:`step` with the same action, without reading the screen.

        Returns:
            Whether she was caught; the sub-steps after a capture are not played.
        """
        return any(self.step(action, rng) for _ in range(sub_steps))

    def caught(self) -> bool:
        """Whether the death animation runs or a life has been lost since the start state."""
        self.ale.getRAM(self._ram)
        timer = int(self._ram[RAM_TIMER])
        return DEATH_TIMER_RANGE[0] <= timer <= DEATH_TIMER_RANGE[1] or self.ale.lives() < self.start_lives

    def position(self) -> tuple[int, int]:
        """Ms. Pac-Man's position (x, y) from RAM: screen pixels, up to :data:`SPRITE_OFFSET`."""
        self.ale.getRAM(self._ram)
        return int(self._ram[RAM_X]), int(self._ram[RAM_Y])

    def ram(self, out: np.ndarray) -> None:
        """Copies the 128-byte RAM into ``out``."""
        self.ale.getRAM(out)

    def grayscale(self, out: np.ndarray) -> None:
        """Copies the current grayscale screen into ``out``, a (210, 160) uint8 buffer."""
        if self._at_start:
            out[...] = self._start_gray
        else:
            self.ale.getScreenGrayscale(out)

    def rgb(self) -> np.ndarray:
        """Returns a fresh copy of the current RGB screen, (210, 160, 3) uint8."""
        return self._start_rgb.copy() if self._at_start else self.ale.getScreenRGB()
