"""The two-player partially observable tag game as a PettingZoo ``ParallelEnv`` (and its AEC view)."""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.logger import warn
from gymnasium.utils import EzPickle
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from fe_envs.envs._render import HumanWindow
from fe_envs.envs._tag_render import PATH_LENGTH, RENDER_FPS, draw_frame
from fe_envs.envs.tag_physics import ACTION_DIM, REWARD_SCALE, WALL, TagGame, validate_action

AGENTS = ("tagger", "runner")
RENDER_MODES = ("human", "rgb_array")


class TagParallelEnv(ParallelEnv, EzPickle):
    """Partially observable 1-v-1 tag on the mpe2 ``simple_tag`` physics, both players learning.

    ``"tagger"`` is mpe2's ``adversary_0`` and ``"runner"`` its ``agent_0``. Each observes only
    its own position (float32, shape ``(2,)``, in ``[-0.9, 0.9]``) and acts with 5 intensities in
    ``[0, 1]``: force ``(a[1] - a[2], a[3] - a[4])`` times its acceleration (the paper's sign
    convention; mpe2 1.1 mirrors it). Tagger: acceleration 3.0, maximum speed 1.0, radius 0.075;
    runner: 3.5, 1.1, 0.05; time step 0.1 s, damping 0.25; no obstacles; the players pass through
    each other. Values outside ``[0, 1]`` are clipped (Gymnasium's Box convention); a wrong shape or
    a NaN or infinite value raises ``ValueError``. Hard walls clamp each coordinate to ``±0.9`` and zero that velocity component.
    Both start at rest at the centre. Rewards are dense: runner ``+0.1 * distance``, tagger
    ``-0.1 * distance``, with no bonus for a tag. Nothing ends an episode early; both players are
    truncated after ``max_cycles`` steps. The game has no randomness: ``seed`` and ``options`` of
    `reset` are accepted (PettingZoo's API) and change nothing.

    The physics is ``fe_envs.envs.tag_physics``, a numpy reimplementation of mpe2's integrator
    that the tests check against mpe2's ``World.step``. `env` gives the same game as a PettingZoo
    ``AECEnv`` (players take turns, tagger first; the physics steps once both have acted).

    ``render_mode="rgb_array"`` makes `render` return a 256 x 256 RGB picture of the arena
    (walls grey, tagger red, runner blue with its last 20 positions as a line); ``"human"`` shows
    it in a pygame window at 10 frames per second.

    Args:
        max_cycles: Steps before both players are truncated (25 is mpe2's default and the
            league-training length of the paper; the ego environment uses 50).
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.

    Raises:
        ValueError: If ``max_cycles`` is not a positive integer or ``render_mode`` is unknown.
    """

    metadata: dict[str, Any] = {
        "name": "tag_po_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": RENDER_FPS,
        "is_parallelizable": True,
    }

    def __init__(self, max_cycles: int = 25, render_mode: str | None = None) -> None:
        if isinstance(max_cycles, bool) or not isinstance(max_cycles, int) or max_cycles < 1:
            raise ValueError(f"expected max_cycles to be a positive int, received {max_cycles!r}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"expected render_mode in {(None, *RENDER_MODES)}, received {render_mode!r}")
        EzPickle.__init__(self, max_cycles=max_cycles, render_mode=render_mode)
        self.max_cycles = max_cycles
        self.render_mode = render_mode
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self.observation_spaces = {
            agent: spaces.Box(-WALL, WALL, shape=(2,), dtype=np.float32) for agent in AGENTS
        }
        self.action_spaces = {
            agent: spaces.Box(0.0, 1.0, shape=(ACTION_DIM,), dtype=np.float32) for agent in AGENTS
        }
        self.state_space = spaces.Box(-np.inf, np.inf, shape=(8,), dtype=np.float32)
        self._game = TagGame()
        self._steps = 0
        self._runner_path: deque[np.ndarray] = deque(maxlen=PATH_LENGTH)
        self._window = HumanWindow("tag_po_v0", RENDER_FPS, scale=2)  # opens on the first frame

    def observation_space(self, agent: str) -> spaces.Box:
        """The (cached) observation space of ``agent``."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        """The (cached) action space of ``agent``."""
        return self.action_spaces[agent]

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Starts a game with both players at rest at the centre.

        Args:
            seed: Accepted for the API; the game is deterministic.
            options: Accepted for the API; nothing is configurable per game.

        Returns:
            Observations and (empty) infos keyed by agent.
        """
        del seed, options  # Deterministic game; see the class docstring.
        self._game.reset()
        self._steps = 0
        self._runner_path.clear()
        self.agents = list(AGENTS)
        if self.render_mode == "human":
            self.render()
        return self._observations(), {agent: {} for agent in AGENTS}

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Moves both players one step.

        Args:
            actions: One action per live agent, each 5 numbers in ``[0, 1]``.

        Returns:
            ``(observations, rewards, terminations, truncations, infos)`` keyed by agent.

        Raises:
            RuntimeError: If the game is over or has not been reset.
            ValueError: If an agent's action is missing or invalid, or an unknown agent is named.
        """
        if not self.agents:
            raise RuntimeError("the game is over (or was never started): call reset() first")
        if set(actions) != set(AGENTS):
            raise ValueError(f"expected actions for exactly {list(AGENTS)}, received {sorted(actions)}")
        tagger = validate_action(actions["tagger"], "action for 'tagger'")
        runner = validate_action(actions["runner"], "action for 'runner'")
        if self.render_mode is not None:
            self._runner_path.append(self._game.pos[1].copy())
        gap = self._game.step(tagger, runner)
        self._steps += 1
        rewards = {"tagger": -REWARD_SCALE * gap, "runner": REWARD_SCALE * gap}
        done = self._steps >= self.max_cycles
        terminations = dict.fromkeys(AGENTS, False)
        truncations = dict.fromkeys(AGENTS, done)
        observations = self._observations()
        if done:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, {agent: {} for agent in AGENTS}

    def render(self) -> np.ndarray | None:
        """The picture of the game for ``"rgb_array"`` (uint8 ``(256, 256, 3)``); shows it for ``"human"``.

        Returns ``None`` for ``"human"`` and when no ``render_mode`` was given.
        """
        if self.render_mode is None:
            warn("render() needs a render_mode, e.g. parallel_env(render_mode='rgb_array')")
            return None
        frame = draw_frame(self._game.pos[0], self._game.pos[1], self._runner_path)
        if self.render_mode == "rgb_array":
            return frame
        self._window.show(frame)
        return None

    def close(self) -> None:
        """Closes the ``"human"`` window, if one is open."""
        self._window.close()

    def state(self) -> np.ndarray:
        """Global state ``(tagger pos, tagger vel, runner pos, runner vel)``, float32 ``(8,)``."""
        return self._game.state()

    def _observations(self) -> dict[str, np.ndarray]:
        positions = self._game.pos.astype(np.float32)
        return {agent: positions[i].copy() for i, agent in enumerate(AGENTS)}


def parallel_env(max_cycles: int = 25, render_mode: str | None = None) -> TagParallelEnv:
    """Builds the PettingZoo game, in the style of ``mpe2.simple_tag_v3.parallel_env``."""
    return TagParallelEnv(max_cycles=max_cycles, render_mode=render_mode)


def env(max_cycles: int = 25, render_mode: str | None = None) -> AECEnv:
    """The same game as an ``AECEnv`` (players act in turn), in the style of ``mpe2.simple_tag_v3.env``."""
    return parallel_to_aec(parallel_env(max_cycles=max_cycles, render_mode=render_mode))
