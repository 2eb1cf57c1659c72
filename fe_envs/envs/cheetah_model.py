"""Building the Half-Cheetah model for a hidden-parameter vector, and simulating example transitions."""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Iterator

import gymnasium
import mujoco
import numpy as np
from mujoco import rollout

from fe_envs.envs import cheetah_params as params

STOCK_XML = os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", "half_cheetah.xml")
TOTAL_MASS = 14.0
LIMBS = ("bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot")
CHILD = {"bthigh": "bshin", "bshin": "bfoot", "fthigh": "fshin", "fshin": "ffoot"}
FULL_PHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS


@contextlib.contextmanager
def mujoco_warnings_to_python() -> Iterator[None]:
    """Routes MuJoCo's C warnings to Python ``RuntimeWarning``s while the block runs.

    Without a handler MuJoCo appends warnings to MUJOCO_LOG.TXT in the current directory, which a
    library must not do to its users. A handler the user installed is left in charge.
    """
    if mujoco.get_mju_user_warning() is not None:
        yield
        return
    mujoco.set_mju_user_warning(_warn)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(None)


def _warn(message: str) -> None:
    warnings.warn(f"MuJoCo: {message}", RuntimeWarning, 2)


def step_routing_warnings(model: mujoco.MjModel, data: mujoco.MjData, nstep: int) -> None:
    """``mujoco.mj_step(model, data, nstep=nstep)`` with MuJoCo's warnings routed to Python.

    The same as :func:`mujoco_warnings_to_python` around the call, written out because it runs on every
    environment step and the context manager costs about 1 µs.
    """
    if mujoco.get_mju_user_warning() is not None:
        mujoco.mj_step(model, data, nstep=nstep)
        return
    mujoco.set_mju_user_warning(_warn)
    try:
        mujoco.mj_step(model, data, nstep=nstep)
    finally:
        mujoco.set_mju_user_warning(None)


class CheetahModelBuilder:
    """Compiles the stock half_cheetah model with a given hidden-parameter vector.

    The stock model's ``settotalmass`` is deprecated in MuJoCo 4 (every compile warns); the spec drops it
    and ``mj_setTotalmass`` + ``mj_setConst`` give the same model bit for bit. Segment lengths change
    geometry and so need a compile (geom sizes cannot be edited in place: masses and inertias would go
    stale); friction and gears are edited in place afterwards.

    Args:
        xml_file: the model to start from (default: Gymnasium's half_cheetah.xml).
        visual: keep textures and materials (needed for rendering; compiling is ≈2× slower).
    """

    def __init__(self, xml_file: str = STOCK_XML, visual: bool = False) -> None:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*settotalmass.*")
            self.spec = mujoco.MjSpec.from_file(xml_file)
        self.spec.compiler.settotalmass = -1
        if not visual:
            for geom in self.spec.geoms:
                geom.material = ""
            for element in list(self.spec.textures) + list(self.spec.materials):
                self.spec.delete(element)
        self._geom = {g.name: g for g in self.spec.geoms}
        self._body = {b.name: b for b in self.spec.bodies}
        # Defaults read from the spec itself, so the geometry rule holds for any user XML of this shape.
        self._torso_fromto = np.array(self._geom["torso"].fromto, dtype=np.float64)
        self._head_pos = np.array(self._geom["head"].pos, dtype=np.float64)
        self._thigh_pos = {k: np.array(self._body[k].pos, dtype=np.float64) for k in ("bthigh", "fthigh")}
        self._limb_size = {k: np.array(self._geom[k].size, dtype=np.float64) for k in LIMBS}
        self._limb_pos = {k: np.array(self._geom[k].pos, dtype=np.float64) for k in LIMBS}
        self._child_pos = {k: np.array(self._body[c].pos, dtype=np.float64) for k, c in CHILD.items()}
        self.default_friction: np.ndarray | None = None
        self.default_gear: np.ndarray | None = None

    def build(self, ratios: np.ndarray, data: mujoco.MjData | None = None) -> mujoco.MjModel:
        """A compiled model for the 14 ratios (see ``cheetah_params.HIDDEN_PARAMETERS``).

        Args:
            ratios: the hidden-parameter ratios.
            data: scratch MjData of a model of the same structure (saves allocating one).
        """
        self._set_lengths(ratios[params.LENGTHS])
        model = self.spec.compile()
        if self.default_friction is None:
            self.default_friction = model.geom_friction[:, 0].copy()
            self.default_gear = model.actuator_gear[:, 0].copy()
        mujoco.mj_setTotalmass(model, TOTAL_MASS)
        self.set_in_place(model, ratios, data or mujoco.MjData(model))
        return model

    def set_in_place(self, model: mujoco.MjModel, ratios: np.ndarray, data: mujoco.MjData) -> None:
        """Sets friction and gears, then recomputes derived constants (e.g. ``actuator_acc0``)."""
        model.geom_friction[:, 0] = self.default_friction * ratios[params.INDEX["friction"]]
        model.actuator_gear[:, 0] = self.default_gear * ratios[params.GEARS]
        mujoco.mj_setConst(model, data)

    def _set_lengths(self, length_ratios: np.ndarray) -> None:
        torso, *limbs = length_ratios
        fromto = self._torso_fromto.copy()
        fromto[[0, 3]] *= torso  # x of both ends: the capsule spans -0.5r .. 0.5r
        self._geom["torso"].fromto = fromto
        head = self._head_pos.copy()
        head[0] = self._torso_fromto[3] * torso + (self._head_pos[0] - self._torso_fromto[3])
        self._geom["head"].pos = head
        for thigh in ("bthigh", "fthigh"):
            self._body[thigh].pos = self._thigh_pos[thigh] * np.array([torso, 1.0, 1.0])
        for limb, ratio in zip(LIMBS, limbs, strict=True):
            size = self._limb_size[limb].copy()
            size[1] *= ratio
            self._geom[limb].size = size
            self._geom[limb].pos = self._limb_pos[limb] * ratio
            if limb in CHILD:
                self._body[CHILD[limb]].pos = self._child_pos[limb] * ratio


class TransitionSimulator:
    """One-step simulations from many (state, action) pairs at once, in C threads (``mujoco.rollout``).

    Args:
        frame_skip: physics steps per environment step.
        n_threads: threads for the batch (each needs its own MjData).
    """

    def __init__(self, frame_skip: int, n_threads: int) -> None:
        self.frame_skip = frame_skip
        self.n_threads = max(1, int(n_threads))
        self._datas: list[mujoco.MjData] = []

    def next_states(
        self, model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """qpos, qvel after ``frame_skip`` steps from each (qpos, qvel) under constant ``actions``.

        Every simulation starts from a zero solver warm start, as a freshly reset MjData does, so the
        result does not depend on which thread ran it or what it ran before.
        """
        if len(self._datas) != self.n_threads:
            self._datas = [mujoco.MjData(model) for _ in range(self.n_threads)]
        n = qpos.shape[0]
        state = np.zeros((n, mujoco.mj_stateSize(model, FULL_PHYSICS)))
        state[:, 1 : 1 + model.nq] = qpos
        state[:, 1 + model.nq : 1 + model.nq + model.nv] = qvel
        control = np.repeat(actions[:, None, :], self.frame_skip, axis=1)
        with mujoco_warnings_to_python():
            out, _ = rollout.rollout(
                model,
                self._datas,
                state,
                control,
                nstep=self.frame_skip,
                initial_warmstart=np.zeros((n, model.nv)),
            )
        final = out[:, -1]
        return final[:, 1 : 1 + model.nq], final[:, 1 + model.nq : 1 + model.nq + model.nv]
