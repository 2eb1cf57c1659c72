"""fe/HalfCheetahHiP as one batched vector env on MuJoCo Warp: many worlds, each with its own dynamics."""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from numbers import Integral
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from fe_envs.envs import cheetah_params as params
from fe_envs.envs._contract import (
    MAX_FRAME_SKIP,
    check_keywords,
    check_n_example_points,
    check_n_threads,
    check_reset_options,
    check_size,
    spawn_generators,
)
from fe_envs.envs.cheetah_model import TOTAL_MASS, CheetahModelBuilder, TransitionSimulator
from fe_envs.envs.half_cheetah_hip import RESET_OPTIONS, load_state_pool

# A world whose velocities pass this is treated as diverged, as MuJoCo C treats |qacc| > mjMAXVAL.
DIVERGED = 1e10

MAX_WORLDS = 1_000_000
"""The most worlds one vector env may simulate."""


def make_warp_vector_env(num_envs: int, device: str = "auto", **kwargs: Any) -> HalfCheetahHiPWarpVectorEnv:
    """The ``vector_entry_point`` of fe/HalfCheetahHiP-Warp-v0: every world on MuJoCo Warp.

    ``device="auto"`` takes Warp's CUDA device when there is one, else its CPU device.
    """
    if device == "auto":
        import warp as wp

        device = "cuda" if wp.is_cuda_available() else "cpu"
    return HalfCheetahHiPWarpVectorEnv(num_envs, device=device, **kwargs)


class HalfCheetahHiPWarpVectorEnv(gym.vector.VectorEnv):
    """fe/HalfCheetahHiP with ``num_envs`` worlds simulated together on MuJoCo Warp (CPU or GPU).

    ## Description
    The batched twin of :class:`~fe_envs.envs.half_cheetah_hip.HalfCheetahHiPEnv`: sub-environment i is
    that environment, seeded with ``seed + i`` (as ``SyncVectorEnv`` seeds its sub-environments), so
    tasks, start states and example inputs are drawn exactly as the CPU envs draw them. The physics of
    every world runs in one MuJoCo Warp batch (float32), ``frame_skip`` steps per call as one captured
    graph; each world's hidden parameters live in its own slot of the batched model fields
    (``_warp_sim.PER_WORLD_FIELDS``), filled from a model compiled on the host with MjSpec for that task.
    Trajectories agree with the CPU env's to float32 precision at first (same tasks, actions and start
    state: within 1e-3 in positions over 20 steps of a gait, tested) and then drift apart as contacts
    amplify rounding, as much as MuJoCo C's own trajectory moves when its start velocities move by 1e-6.
    The first env of a process compiles MjWarp's kernels (≈ 35 s, cached in ~/.cache/warp); each new
    ``num_envs`` compiles one more kernel (≈ 0.4 s, cached too).

    ## Action Space, Observation Space, Rewards, Starting State
    As the CPU env, batched: actions ``(N, 6)``, observations float64 ``(N, 17)``, rewards float64 ``(N,)``.

    ## Episode End
    Never terminates; truncated after ``max_episode_steps`` (the registered 1000). Autoreset is
    ``NEXT_STEP``: the step after a done resets that world (action ignored, reward 0, the new episode's
    reset info) with newly drawn hidden parameters. A diverging world (non-finite velocities or beyond
    1e10; checked once per env step where MuJoCo C checks every physics step) is reset to qpos0 and its
    episode truncated (a world that overflows MjWarp's contact or constraint buffers too), with a
    ``RuntimeWarning``, with reward 0 and ``info["unstable"]`` set for it.

    ## Perturbing Function
    As the CPU env. ``info`` batches the CPU env's contract: at reset (and for the worlds that reset in a
    step) ``function_data`` ``{"x": float32 (N, n, 23), "y": float32 (N, n, 17)}`` and ``task`` float32
    ``(N, 14)``; on steps ``function_sample`` ``{"x": (N, 23), "y": (N, 17)}``, ``x_position``,
    ``x_velocity``, ``reward_forward``, ``reward_ctrl``; every key with a ``_key`` mask as Gymnasium's
    vector envs write them. Example inputs are drawn as the CPU env draws them; by default their next
    states are simulated on the host with ``mujoco.rollout`` in float64 (the CPU env's simulator, so
    ``function_data`` equals the CPU env's); with ``examples_on_device=True`` the reset worlds' examples run
    in one batch of Warp worlds on the device (float32, within ~1e-4 of the host's). ``reset(options={"hidden_params": ...})`` takes
    an array ``(N, 14)`` (or one vector / name → ratio mapping for every world).

    ## Arguments
    ``num_envs`` (int, 1 to 1 000 000), ``device`` (Warp device: ``"cpu"``, ``"cuda"``, ``"cuda:0"``),
    ``max_episode_steps`` (int >= 1 or None: 1000 when made through ``gym.make_vec``), and the CPU env's
    ``ranges``, ``n_example_points``, ``n_threads``, ``frame_skip`` (with the same limits),
    ``forward_reward_weight``,
    ``ctrl_cost_weight`` and ``reset_noise_scale`` with the same defaults, ``examples_on_device``
    (bool or None, default None: the value of ``tasks_on_device``; see above) and ``tasks_on_device``
    (bool, default False; see New Tasks on the Device). Rendering is not supported.

    ## New Tasks on the Device
    By default a world's new task is compiled on the host with MjSpec (≈ 3 ms a world) and copied into
    its slots. With ``tasks_on_device=True`` the tasks are still drawn from the same seeded streams (so
    ``info["task"]``, start states and example inputs are unchanged), but the reset worlds' model fields are
    derived on the device by one Warp kernel applying the compiler's rules in float64 (geometry affine in
    the ratios, fitted to compiles and checked at construction; capsule masses and inertias from density,
    the torso's principal axes, ``mj_setTotalmass``; friction and gears), then MjWarp's ``set_const``
    (subtree masses, bounds, ``*_invweight0``, ``actuator_acc0``): no host MuJoCo call per world. Tested
    field by field against MjSpec compiles: the kernel's fields equal them rounded to float32, the
    ``set_const`` ones agree to 2e-6 of each field's scale. Examples are then simulated on the device.

    ## Registered Configurations
    ``gym.make_vec("fe/HalfCheetahHiP-Warp-v0", num_envs=N, device="cuda")`` (``device="auto"``, the
    default, takes CUDA when Warp sees it, else Warp's CPU device); ``ranges="ood"`` for the OOD
    dynamics. A separate id, because a vector entry point on fe/HalfCheetahHiP-v0 would become
    ``make_vec``'s default there, and Gymnasium refuses ``wrappers=`` with it. ``gym.make`` of the id
    gives the CPU env, the reference.

    ## Version History
    - v0: initial release. Later: sizes out of range are refused (``num_envs`` above 1 000 000, the
      CPU env's limits), and ``n_threads`` 0 or negative is no longer read as the default.
      ``tasks_on_device`` (default False, today's behaviour) makes new tasks on the device.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int,
        device: str = "cpu",
        max_episode_steps: int | None = None,
        ranges: str | Mapping[str, Any] = "train",
        n_example_points: int = 100,
        n_threads: int | None = None,
        frame_skip: int = 5,
        forward_reward_weight: float = 1.0,
        ctrl_cost_weight: float = 0.1,
        reset_noise_scale: float = 0.1,
        examples_on_device: bool | None = None,
        tasks_on_device: bool = False,
        **kwargs: Any,
    ) -> None:
        check_keywords("HalfCheetahHiPWarpVectorEnv", kwargs, ())
        num_envs = check_size(
            "num_envs", num_envs, 1, MAX_WORLDS, "each world holds its own MjWarp data on the device"
        )
        if max_episode_steps is not None:
            check_size("max_episode_steps", max_episode_steps, 1, 2**63 - 1, "the step counters are int64")
        n_example_points = check_n_example_points(n_example_points)
        n_threads = check_n_threads(n_threads)
        frame_skip = check_size("frame_skip", frame_skip, 1, MAX_FRAME_SKIP, "physics steps per env step")
        try:
            from fe_envs.envs._warp_sim import WarpWorlds  # warp is imported only when this env is made
        except ImportError as error:
            raise ImportError(
                "HalfCheetahHiPWarpVectorEnv needs MuJoCo Warp: pip install mujoco-warp==4.0.0 "
                f"'warp-lang>=1.20,<1.21' (tested with mujoco 4.1.0, the lock's); importing it failed: {error}"
            ) from error

        self.num_envs = num_envs
        self.max_episode_steps = max_episode_steps
        self.n_example_points = n_example_points
        self.tasks_on_device = bool(tasks_on_device)
        if examples_on_device is None:
            examples_on_device = self.tasks_on_device
        if self.tasks_on_device and not examples_on_device and n_example_points > 0:
            # The host simulator needs each world's compiled MjModel, which the device path never builds.
            raise ValueError(
                "tasks_on_device=True simulates the examples on the device: expected examples_on_device "
                f"True or None (or n_example_points=0), received examples_on_device={examples_on_device!r}"
            )
        self.examples_on_device = bool(examples_on_device)
        self._ranges = params.make_ranges(ranges)
        self._forward_reward_weight = forward_reward_weight
        self._ctrl_cost_weight = ctrl_cost_weight
        self._reset_noise_scale = reset_noise_scale
        self._builder = CheetahModelBuilder()
        stock = self._builder.build(np.ones(len(params.NAMES)))
        self._init_qpos, self._init_qvel = stock.qpos0.copy(), np.zeros(stock.nv)
        self.dt = stock.opt.timestep * frame_skip
        self._simulator = TransitionSimulator(frame_skip, n_threads or 1)
        self.worlds = WarpWorlds(stock, num_envs, device, frame_skip)
        self._device_tasks = _device_tasks(self._builder, self.worlds) if self.tasks_on_device else None
        self.device = device
        self.hidden_param_names: tuple[str, ...] = params.NAMES
        big = np.finfo(np.float64).max
        self.single_observation_space = gym.spaces.Box(-big, big, (17,), np.float64)
        low, high = stock.actuator_ctrlrange.T.astype(np.float32)
        self.single_action_space = gym.spaces.Box(low, high, (stock.nu,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.task_space = gym.spaces.Box(0.0, np.finfo(np.float32).max, (len(params.NAMES),), np.float32)
        self.metadata = {**self.metadata, "render_fps": int(np.round(1.0 / self.dt))}
        self._rngs: list[np.random.Generator | None] = [None] * num_envs
        self._task_rngs: list[np.random.Generator | None] = [None] * num_envs
        self._data_rngs: list[np.random.Generator | None] = [None] * num_envs
        self._tasks = np.ones((num_envs, len(params.NAMES)), dtype=np.float32)
        self._obs = np.zeros((num_envs, 17))
        self._elapsed = np.zeros(num_envs, dtype=np.int64)
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._has_episode = False

    @property
    def task(self) -> np.ndarray:
        """Every world's hidden-parameter ratios, float32 (N, 14) (a copy)."""
        return self._tasks.copy()

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Resets every world with newly drawn dynamics (or ``options["hidden_params"]``).

        Raises:
            ValueError: on unknown options, invalid hidden parameters or a seed list of the wrong length.
        """
        options = check_reset_options(options, RESET_OPTIONS)
        exact = self._parse_exact(options["hidden_params"]) if "hidden_params" in options else None
        if seed is None or isinstance(seed, Integral):
            seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"expected {self.num_envs} seeds, received {len(seeds)}")
        for i, world_seed in enumerate(seeds):
            if world_seed is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(world_seed)
            if world_seed is not None or self._task_rngs[i] is None:
                self._task_rngs[i], self._data_rngs[i] = spawn_generators(world_seed, 2)
        mask = np.ones(self.num_envs, dtype=bool)
        info = self._reset_worlds(mask, exact)
        self._has_episode = True
        return self._obs.copy(), info

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One env step of every world; worlds done at the previous step reset instead (NEXT_STEP).

        Raises:
            ValueError: if ``actions`` is not (N, 6) or holds NaN or infinity.
            RuntimeError: before the first ``reset``.
        """
        if not self._has_episode:
            raise RuntimeError("call reset() before step(): the vector environment has no episodes yet")
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise ValueError(
                f"Action dimension mismatch. Expected {self.action_space.shape}, found {actions.shape}"
            )
        if not np.isfinite(actions).all():
            raise ValueError("actions must be finite numbers; got NaN or infinity")
        stepping = ~self._autoreset
        previous = self._obs
        x_before = self.worlds.data.qpos.numpy()[:, 0].astype(np.float64)
        self.worlds.step(actions)
        qpos, qvel = self.worlds.state()
        finite = np.isfinite(qvel).all(axis=1) & (np.abs(qvel) < DIVERGED).all(axis=1)
        # A world that ran out of contact or constraint slots has wrong physics: treated alike.
        unstable = stepping & (~finite | (self.worlds.data.overflow.numpy() != 0))
        if unstable.any():
            self._warn_unstable(unstable)
            self.worlds.reset_worlds(unstable, self._init_qpos, self._init_qvel)
            qpos, qvel = self.worlds.state()
        x_velocity = (qpos[:, 0] - x_before) / self.dt
        obs = np.concatenate((qpos[:, 1:], qvel), axis=1)
        forward = self._forward_reward_weight * x_velocity
        ctrl_cost = self._ctrl_cost_weight * np.square(actions).sum(axis=1)
        rewards = np.where(stepping & ~unstable, forward - ctrl_cost, 0.0)
        self._elapsed += stepping
        limit = self.max_episode_steps or math.inf
        truncated = stepping & ((self._elapsed >= limit) | unstable)
        terminated = np.zeros(self.num_envs, dtype=bool)
        x = np.concatenate(
            (previous, np.clip(actions, self.single_action_space.low, self.single_action_space.high)), axis=1
        )
        step_info = {
            "x_position": qpos[:, 0],
            "x_velocity": x_velocity,
            "reward_forward": forward,
            "reward_ctrl": -ctrl_cost,
            "function_sample": {"x": x.astype(np.float32), "y": (obs - previous).astype(np.float32)},
        }
        self._obs = obs
        info = _masked(step_info, stepping)
        if unstable.any():
            info.update(_masked({"unstable": unstable.copy()}, unstable))
        resetting = self._autoreset.copy()  # _reset_worlds clears the flags
        if resetting.any():
            info = _merge(info, self._reset_worlds(resetting, None), resetting)
        info["task"], info["_task"] = self.task, np.ones(self.num_envs, dtype=bool)
        self._autoreset = truncated | terminated
        return self._obs.copy(), rewards, terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        """Releases the device arrays."""
        self.worlds = None
        self._device_tasks = None

    def _warn_unstable(self, unstable: np.ndarray) -> None:
        worlds = np.flatnonzero(unstable)
        warnings.warn(
            f"fe/HalfCheetahHiP (Warp): the simulation diverged (non-finite or huge velocities, or a contact "
            f"overflow) in world(s) {worlds.tolist()} under hidden_params {self._tasks[worlds].tolist()} (in "
            f"the order of hidden_param_names); they are reset to qpos0 and their episodes truncated "
            "(info['unstable'])",
            RuntimeWarning,
            stacklevel=3,
        )

    def _parse_exact(self, value: Any) -> np.ndarray:
        array = None if isinstance(value, Mapping) else np.asarray(value, dtype=np.float64)
        if array is not None and array.shape == (self.num_envs, len(params.NAMES)):
            return np.stack([params.parse_hidden_params(row) for row in array])
        if array is not None and array.ndim == 2:
            raise ValueError(
                f"hidden_params must be ({self.num_envs}, {len(params.NAMES)}) ratios, one row per world, "
                f"or one task for every world; got an array of shape {array.shape}"
            )
        return np.repeat(params.parse_hidden_params(value)[None], self.num_envs, axis=0)

    def _reset_worlds(self, mask: np.ndarray, exact: np.ndarray | None) -> dict[str, Any]:
        """Draws the masked worlds' tasks and start states exactly as the CPU env's ``reset`` does."""
        worlds = np.flatnonzero(mask)
        models: list[mujoco.MjModel] = []
        qpos, qvel = [], []
        n = self.n_example_points
        data_x = np.zeros((self.num_envs, n, 23))
        scale = self._reset_noise_scale
        # Every stream advances on every reset, as on the CPU; the arithmetic on the draws is batched.
        tasks = sample_tasks(self._ranges, [self._task_rngs[i] for i in worlds])
        if exact is not None:
            tasks = exact[worlds]
        self._tasks[worlds] = tasks.astype(np.float32)
        for i in worlds:
            rng = self._rngs[i]
            qpos.append(rng.uniform(low=-scale, high=scale, size=len(self._init_qpos)))
            qvel.append(rng.standard_normal(len(self._init_qvel)))
            if n > 0:
                data_x[i] = _example_inputs(n, self._data_rngs[i])
        qpos = self._init_qpos + np.array(qpos).reshape(len(worlds), -1)
        qvel = self._init_qvel + scale * np.array(qvel).reshape(len(worlds), -1)
        if self._device_tasks is None:
            models = [self._builder.build(ratios) for ratios in tasks]
            self.worlds.set_worlds(worlds, models)
        else:
            self._device_tasks.set_tasks(worlds, tasks)
        self.worlds.reset_worlds(mask, qpos, qvel)
        all_qpos, all_qvel = self.worlds.state()
        self._obs = self._obs.copy()
        self._obs[mask] = np.concatenate((all_qpos[mask, 1:], all_qvel[mask]), axis=1)
        self._elapsed[mask] = 0
        self._autoreset[mask] = False
        info: dict[str, Any] = {"x_position": all_qpos[:, 0], "task": self.task}
        if n > 0:
            data_y = np.zeros((self.num_envs, n, 17))
            if self.examples_on_device:
                data_y[worlds] = self._device_examples(data_x[worlds], worlds)
            else:
                for i, model in zip(worlds, models, strict=True):
                    data_y[i] = self._host_examples(model, data_x[i])
            info["function_data"] = {"x": data_x.astype(np.float32), "y": data_y.astype(np.float32)}
        return _masked(info, mask)

    def _host_examples(self, model: mujoco.MjModel, x: np.ndarray) -> np.ndarray:
        # The CPU env's simulate_transitions with this world's model: the same simulator, float64.
        n = x.shape[0]
        qpos = np.concatenate([np.zeros((n, 1)), x[:, :8]], axis=1)
        next_qpos, next_qvel = self._simulator.next_states(model, qpos, x[:, 8:17], x[:, 17:])
        return np.concatenate([next_qpos[:, 1:], next_qvel], axis=1) - x[:, :17]

    def _device_examples(self, x: np.ndarray, worlds: np.ndarray) -> np.ndarray:
        # The reset worlds' examples in one batch of worlds on the device (float32); x is (k, n, 23).
        x = x.transpose(1, 0, 2)
        qpos = np.concatenate([np.zeros((*x.shape[:2], 1)), x[..., :8]], axis=2)
        next_qpos, next_qvel = self.worlds.one_step_from_worlds(worlds, qpos, x[..., 8:17], x[..., 17:])
        y = np.concatenate([next_qpos[..., 1:], next_qvel], axis=2) - x[..., :17]
        return y.transpose(1, 0, 2)


def sample_tasks(ranges: params.RatioRanges, rngs: list[np.random.Generator]) -> np.ndarray:
    """``ranges.sample(rng)`` for each generator, (k, 14): the same draws and arithmetic, batched.

    One uniform draw per generator, as ``RatioRanges.sample`` makes; the band mapping (uniform on the
    band with its hole cut out) then runs once over every row, element for element the same operations,
    so the result is bit-identical (tested) at a fraction of the per-world cost.
    """
    if not rngs:
        return np.zeros((0, len(params.NAMES)))
    widths_below = ranges.hole_low - ranges.low
    widths = (ranges.high - ranges.low) - (ranges.hole_high - ranges.hole_low)
    u = np.array([rng.uniform(size=len(params.NAMES)) for rng in rngs]) * widths
    return np.where(u < widths_below, ranges.low + u, ranges.hole_high + (u - widths_below))


def _device_tasks(builder: CheetahModelBuilder, worlds: Any) -> Any:
    """The cheetah's compile rules on the device (``_warp_sim.DeviceTasks``), checked against MjSpec."""
    from fe_envs.envs._warp_sim import AffineGeometry, DeviceTasks

    # The fit is checked at a task away from the fitting points (every ratio moved, lengths included).
    geometry = AffineGeometry(builder.build, len(params.NAMES), np.linspace(0.6, 1.4, len(params.NAMES)))
    model = geometry.model
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(model.ngeom)]
    density = {geom.name: geom.density for geom in builder.spec.geoms}
    return DeviceTasks(
        worlds,
        geometry,
        np.array([density[name] for name in names]),
        params.INDEX["friction"],
        range(params.GEARS.start, params.GEARS.stop),
        TOTAL_MASS,
    )


def _example_inputs(n: int, rng: np.random.Generator) -> np.ndarray:
    """The CPU env's example inputs x = (obs, action), (n, 23): pool states, uniform actions, same draws."""
    pool_qpos, pool_qvel = load_state_pool()
    index = rng.integers(len(pool_qpos), size=n)
    obs = np.concatenate([pool_qpos[index, 1:], pool_qvel[index]], axis=1)
    return np.concatenate([obs, rng.uniform(-1.0, 1.0, size=(n, 6))], axis=1)


def _masked(info: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """Gymnasium's vector info layout: every key (nested dicts too) with its ``_key`` boolean mask."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        out[key] = _masked(value, mask) if isinstance(value, dict) else value
        out[f"_{key}"] = mask.copy()
    return out


def _merge(step_info: dict[str, Any], reset_info: dict[str, Any], reset: np.ndarray) -> dict[str, Any]:
    """Step info of the stepped worlds and reset info of the reset ones, one key set with their masks."""
    out = dict(step_info)
    for key, value in reset_info.items():
        if key.startswith("_"):
            continue
        if key not in out:
            out[key], out[f"_{key}"] = value, reset_info[f"_{key}"]
        elif isinstance(value, dict):
            out[key] = _merge(out[key], value, reset)
            out[f"_{key}"] = out[f"_{key}"] | reset
        else:
            out[key] = np.where(reset.reshape(-1, *([1] * (value.ndim - 1))), value, out[key])
            out[f"_{key}"] = out[f"_{key}"] | reset
    return out
