"""Many Half-Cheetah worlds with per-world hidden parameters on MuJoCo Warp (imported only on use)."""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import mujoco_warp as mjw
import numpy as np
import warp as wp

# Warp prints a line per kernel module it loads; a library must not write to its users' stdout.
wp.config.quiet = True

# The MjWarp Model fields that differ between two compiled hidden-parameter variants (measured by comparing
# put_model of two variants field by field; each is a plain copy of the MjModel field of the same name).
# They are batched, one slot per world; everything else is shared. dof_length also differs, but MjWarp
# keeps it unbatched and reads it only for sleeping, which half_cheetah does not enable.
PER_WORLD_FIELDS = (
    "body_pos",
    "body_ipos",
    "body_iquat",
    "body_mass",
    "body_subtreemass",
    "body_inertia",
    "body_invweight0",
    "dof_invweight0",
    "geom_size",
    "geom_aabb",
    "geom_rbound",
    "geom_pos",
    "geom_friction",
    "cam_poscom0",
    "light_poscom0",
    "actuator_gear",
    "actuator_acc0",
)
# Example transitions are simulated in batches of at most this many worlds (device memory grows with it).
EXAMPLE_WORLDS = 16_384


class WarpWorlds:
    """``nworld`` copies of one model structure on a Warp device, each with its own physical constants.

    Each world's constants come from a compiled ``MjModel`` of that world's task (compiled on the host
    with MjSpec, as the CPU environment does, so derived quantities such as masses, inertias and
    ``actuator_acc0`` are MuJoCo's own). ``frame_skip`` physics steps run as one captured graph where the
    device supports capture.

    Args:
        model: a compiled model of the structure every world shares.
        nworld: number of worlds.
        device: a Warp device name ("cpu", "cuda", "cuda:0", ...).
        frame_skip: physics steps per ``step`` call.
    """

    def __init__(self, model: mujoco.MjModel, nworld: int, device: str, frame_skip: int) -> None:
        self.nworld = nworld
        self.frame_skip = frame_skip
        self.device = wp.get_device(device)
        self.nq, self.nv, self.nu = model.nq, model.nv, model.nu
        with wp.ScopedDevice(self.device):
            self.model = mjw.put_model(model, batch_sizes=dict.fromkeys(PER_WORLD_FIELDS, nworld))
            self.data = mjw.put_data(model, mujoco.MjData(model), nworld=nworld)
        self._host = {name: getattr(self.model, name).numpy() for name in PER_WORLD_FIELDS}
        self._graph = None
        self._stock = model
        self._scratch: mjw.Data | None = None

    def set_worlds(self, worlds: Sequence[int], models: Sequence[mujoco.MjModel]) -> None:
        """Copies each compiled model's per-world constants into its world's slot."""
        for name, host in self._host.items():
            for world, model in zip(worlds, models, strict=True):
                host[world] = np.asarray(getattr(model, name)).reshape(host.shape[1:])
            getattr(self.model, name).assign(host)

    def reset_worlds(self, mask: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Resets the masked worlds as ``mj_resetData`` does, then sets their qpos (k, nq), qvel (k, nv)."""
        with wp.ScopedDevice(self.device):
            mjw.reset_data(self.model, self.data, reset=wp.array(mask, dtype=bool))
        all_qpos, all_qvel = self.data.qpos.numpy(), self.data.qvel.numpy()
        all_qpos[mask], all_qvel[mask] = qpos, qvel
        self.data.qpos.assign(all_qpos)
        self.data.qvel.assign(all_qvel)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """qpos (nworld, nq) and qvel (nworld, nv) as float64 host arrays."""
        return self.data.qpos.numpy().astype(np.float64), self.data.qvel.numpy().astype(np.float64)

    def step(self, ctrl: np.ndarray) -> None:
        """``frame_skip`` physics steps of every world under controls ``ctrl`` (nworld, nu)."""
        self.data.ctrl.assign(np.asarray(ctrl, dtype=np.float32))
        with wp.ScopedDevice(self.device):
            if self._graph is None:
                # Capturing records kernel launches without running them; the first call captures, then runs.
                with wp.ScopedCapture() as capture:
                    for _ in range(self.frame_skip):
                        mjw.step(self.model, self.data)
                self._graph = capture.graph
            wp.capture_launch(self._graph)

    def one_step_from(
        self, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """qpos, qvel after ``frame_skip`` steps from each state, each under its own world's dynamics.

        Args:
            qpos: (n, nworld, nq) start positions, ``qpos[k, i]`` simulated with world i's constants.
            qvel: (n, nworld, nv) start velocities.
            ctrl: (n, nworld, nu) constant controls.

        Every simulation starts from a reset state (zero solver warm start), as the host simulator's do.
        Batched model fields are read at ``world % nworld`` (MjWarp's convention), so a scratch Data of
        ``c * nworld`` worlds simulates c states of every world at once.
        """
        n = qpos.shape[0]
        chunk = max(1, min(n, EXAMPLE_WORLDS // self.nworld))
        if self._scratch is None or self._scratch.nworld != chunk * self.nworld:
            with wp.ScopedDevice(self.device):
                self._scratch = mjw.put_data(
                    self._stock, mujoco.MjData(self._stock), nworld=chunk * self.nworld
                )
        scratch = self._scratch
        next_qpos, next_qvel = np.empty(qpos.shape), np.empty(qvel.shape)
        for start in range(0, n, chunk):
            rows = slice(start, min(n, start + chunk))
            k = rows.stop - rows.start
            pad = ((0, chunk - k), (0, 0), (0, 0))  # a short last chunk runs on zero states, discarded
            with wp.ScopedDevice(self.device):
                mjw.reset_data(self.model, scratch)
                for array, host in ((scratch.qpos, qpos), (scratch.qvel, qvel), (scratch.ctrl, ctrl)):
                    array.assign(np.pad(host[rows], pad).reshape(chunk * self.nworld, -1).astype(np.float32))
                for _ in range(self.frame_skip):
                    mjw.step(self.model, scratch)
            next_qpos[rows] = scratch.qpos.numpy().reshape(chunk, self.nworld, -1)[:k]
            next_qvel[rows] = scratch.qvel.numpy().reshape(chunk, self.nworld, -1)[:k]
        return next_qpos, next_qvel
