"""Many Half-Cheetah worlds with per-world hidden parameters on MuJoCo Warp (imported only on use)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import mujoco
import mujoco_warp as mjw
import numpy as np
import warp as wp

# Warp prints a line per kernel module it loads; a library must not write to its users' stdout.
wp.config.quiet = True  # Warp before 1.20
if hasattr(wp, "LOG_WARNING"):  # Warp 1.20 ignores `quiet`: its logger prints at INFO by default
    wp.config.log_level = wp.LOG_WARNING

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
# When only some worlds reset, their examples run in a model of this many slots (WarpWorlds.subset_worlds).
SUBSET_WORLDS = 256


def run_captured(graph: object, fn, device: wp.context.Device) -> object:
    """Runs ``fn`` (a sequence of kernel launches) through a captured graph; returns the graph to keep.

    The first call (``graph`` None) runs ``fn`` directly, which loads every kernel module it uses (MjWarp
    builds some kernels anew on each call, and a module must not be loaded while a CUDA stream is being
    captured), then captures it for the next calls. Where capturing fails, ``False`` is returned and
    ``fn`` runs directly every time.
    """
    if graph is False:
        fn()
    elif graph is None:
        fn()
        try:
            with wp.ScopedCapture(device=device) as capture:
                fn()
            return capture.graph
        except Exception:  # noqa: BLE001  (a device or driver without graph capture: launch directly)
            return False
    else:
        wp.capture_launch(graph)
    return graph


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
        self._reset_graph = None
        self._reset_mask: wp.array | None = None
        self._stock = model
        # (id(model), scratch worlds) -> [scratch Data, its input arrays, its captured graph]
        self._scratches: dict[tuple[int, int], list] = {}
        self.subset_worlds = SUBSET_WORLDS
        self._subset_models: dict[int, mjw.Model] = {}
        # Set when DeviceTasks wrote the batched fields on the device: _host must be read back before use.
        self.host_copy_stale = False

    def set_worlds(self, worlds: Sequence[int], models: Sequence[mujoco.MjModel]) -> None:
        """Copies each compiled model's per-world constants into its world's slot."""
        if self.host_copy_stale:
            self._host = {name: getattr(self.model, name).numpy() for name in PER_WORLD_FIELDS}
            self.host_copy_stale = False
        for name, host in self._host.items():
            for world, model in zip(worlds, models, strict=True):
                host[world] = np.asarray(getattr(model, name)).reshape(host.shape[1:])
            getattr(self.model, name).assign(host)

    def reset_worlds(self, mask: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Resets the masked worlds as ``mj_resetData`` does, then sets their qpos (k, nq), qvel (k, nv)."""
        with wp.ScopedDevice(self.device):
            if self._reset_mask is None:
                # mjw.reset_data builds its kernels anew on every call (≈ 70 ms of Python on this CPU):
                # captured once, with the mask in a persistent array, a reset is one graph launch.
                self._reset_mask = wp.zeros(self.nworld, dtype=bool)
            self._reset_mask.assign(np.asarray(mask, dtype=bool))
            self._reset_graph = run_captured(
                self._reset_graph,
                lambda: mjw.reset_data(self.model, self.data, reset=self._reset_mask),
                self.device,
            )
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
        return self._one_step(self.model, self.nworld, qpos, qvel, ctrl)

    def one_step_from_worlds(
        self, worlds: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``one_step_from`` for some worlds only: ``qpos[k, j]`` simulated with world ``worlds[j]``'s constants.

        When few worlds reset, simulating every world's examples would waste the batch: their constants
        are gathered on the device into a model of as many slots (the next power of two, at most
        ``subset_worlds``, in groups beyond) and only those are simulated. Every world at once takes
        ``one_step_from``.

        Args:
            worlds: (k,) world indices.
            qpos, qvel, ctrl: (n, k, ·) start states and controls.
        """
        worlds = np.asarray(worlds, dtype=np.int32)
        if len(worlds) == self.nworld and (worlds == np.arange(self.nworld)).all():
            return self.one_step_from(qpos, qvel, ctrl)
        # Slots: the next power of two of the reset worlds (a few sizes, each compiled and captured once).
        size = min(self.subset_worlds, self.nworld, 1 << int(len(worlds) - 1).bit_length())
        if size == self.nworld:  # no smaller batch to gather into: every world's slot, the others idle
            full = [np.zeros((a.shape[0], self.nworld, a.shape[2])) for a in (qpos, qvel, ctrl)]
            for array, part in zip(full, (qpos, qvel, ctrl), strict=True):
                array[:, worlds] = part
            q, v = self.one_step_from(*full)
            return q[:, worlds], v[:, worlds]
        if size not in self._subset_models:
            with wp.ScopedDevice(self.device):
                batch = dict.fromkeys(PER_WORLD_FIELDS, size)
                self._subset_models[size] = mjw.put_model(self._stock, batch_sizes=batch)
        subset_model = self._subset_models[size]
        next_qpos, next_qvel = np.empty(qpos.shape), np.empty(qvel.shape)
        for start in range(0, len(worlds), size):
            group = worlds[start : start + size]
            slots = np.full(size, group[0], dtype=np.int32)  # unused slots: copies of a used one, discarded
            slots[: len(group)] = group
            with wp.ScopedDevice(self.device):
                index = wp.array(slots, dtype=int)
                for name in PER_WORLD_FIELDS:
                    src, dst = getattr(self.model, name), getattr(subset_model, name)
                    kernel = _gather_rows_3d if src.ndim == 3 else _gather_rows
                    wp.launch(kernel, dim=dst.shape[:2], inputs=[index, src], outputs=[dst])
            cols = slice(start, start + len(group))
            pad = ((0, 0), (0, size - len(group)), (0, 0))
            q, v = self._one_step(subset_model, size, *(np.pad(a[:, cols], pad) for a in (qpos, qvel, ctrl)))
            next_qpos[:, cols], next_qvel[:, cols] = q[:, : len(group)], v[:, : len(group)]
        return next_qpos, next_qvel

    def _one_step(
        self, model: mjw.Model, nmodel: int, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        # One scratch Data (and its captured graph) per model: c rows of examples of its nmodel worlds.
        n = qpos.shape[0]
        chunk = max(1, min(n, EXAMPLE_WORLDS // nmodel))
        key = (id(model), chunk * nmodel)
        if key not in self._scratches:
            with wp.ScopedDevice(self.device):
                scratch = mjw.put_data(self._stock, mujoco.MjData(self._stock), nworld=chunk * nmodel)
                inputs = tuple(wp.zeros_like(a) for a in (scratch.qpos, scratch.qvel, scratch.ctrl))
            self._scratches = {k: v for k, v in self._scratches.items() if k[0] != id(model)}  # one per model
            self._scratches[key] = [scratch, inputs, None]
        entry = self._scratches[key]
        scratch, inputs = entry[0], entry[1]
        next_qpos, next_qvel = np.empty(qpos.shape), np.empty(qvel.shape)
        for start in range(0, n, chunk):
            rows = slice(start, min(n, start + chunk))
            k = rows.stop - rows.start
            pad = ((0, chunk - k), (0, 0), (0, 0))  # a short last chunk runs on zero states, discarded
            for array, host in zip(inputs, (qpos, qvel, ctrl), strict=True):
                array.assign(np.pad(host[rows], pad).reshape(chunk * nmodel, -1).astype(np.float32))
            with wp.ScopedDevice(self.device):
                entry[2] = run_captured(entry[2], lambda: self._simulate(model, scratch, inputs), self.device)
            next_qpos[rows] = scratch.qpos.numpy().reshape(chunk, nmodel, -1)[:k]
            next_qvel[rows] = scratch.qvel.numpy().reshape(chunk, nmodel, -1)[:k]
        return next_qpos, next_qvel

    def _simulate(self, model: mjw.Model, scratch: mjw.Data, inputs: tuple[wp.array, ...]) -> None:
        # One graph: reset the scratch worlds, copy the start states and controls in, frame_skip steps.
        mjw.reset_data(model, scratch)
        for array, source in zip((scratch.qpos, scratch.qvel, scratch.ctrl), inputs, strict=True):
            wp.copy(array, source)
        for _ in range(self.frame_skip):
            mjw.step(model, scratch)


@wp.kernel
def _gather_rows(index: wp.array(dtype=int), src: wp.array2d(dtype=Any), dst: wp.array2d(dtype=Any)):
    slot, element = wp.tid()
    dst[slot, element] = src[index[slot], element]


@wp.kernel
def _gather_rows_3d(index: wp.array(dtype=int), src: wp.array3d(dtype=Any), dst: wp.array3d(dtype=Any)):
    slot, element = wp.tid()
    for part in range(dst.shape[2]):
        dst[slot, element, part] = src[index[slot], element, part]


# ---------------------------------------------------------------------------------------------------------
# New tasks on the device: the compiler's geometry and inertia rules as one Warp kernel, then set_const.

CAPSULE = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
# The derived fields the kernel below writes; set_const derives the rest of PER_WORLD_FIELDS from them.
TASK_FIELDS = (
    "geom_size",
    "geom_pos",
    "body_pos",
    "body_mass",
    "body_ipos",
    "body_iquat",
    "body_inertia",
    "geom_friction",
    "actuator_gear",
)


class AffineGeometry:
    """geom_size, geom_pos and body_pos as affine functions of the parameter ratios, fitted to compiles.

    The model builder moves and stretches geoms and bodies linearly in each length ratio (the cheetah's
    rule: a capsule's half-length, its offset and its child's position scale with its ratio; the torso's
    ends and the thighs' x with the torso's). The table ``const + lin @ ratios`` is fitted from one compile
    per parameter (ratio 2, the others 1) and checked against a compile at other ratios, so a builder
    whose rule is not affine is refused at construction instead of giving wrong bodies.

    Args:
        build: ratios (p,) -> compiled ``MjModel`` of that task.
        n_params: p, the number of ratios.
        check_ratios: a ratio vector to check the fit at.

    Raises:
        ValueError: if the geometry is not affine in the ratios, or geom or body orientations change.
    """

    FIELDS = ("geom_size", "geom_pos", "body_pos")
    FIXED = ("geom_quat", "body_quat", "geom_type", "geom_bodyid", "body_parentid")

    def __init__(self, build, n_params: int, check_ratios: np.ndarray) -> None:
        ones = np.ones(n_params)
        base = build(ones)
        self.model = base
        f1 = self._flat(base)
        lin = np.zeros((f1.size, n_params))
        for j in range(n_params):
            ratios = ones.copy()
            ratios[j] = 2.0
            lin[:, j] = self._flat(build(ratios)) - f1
        self.const = f1 - lin.sum(axis=1)
        self.lin = lin
        check = build(np.asarray(check_ratios, dtype=np.float64))
        error = np.abs(self.const + lin @ check_ratios - self._flat(check)).max()
        if error > 1e-9:
            raise ValueError(
                f"the model's geom sizes and positions are not affine in its ratios (fit error {error:.3g} m "
                "at a check task, expected <= 1e-9): tasks cannot be derived on the device"
            )
        for name in self.FIXED:
            if not np.array_equal(getattr(check, name), getattr(base, name)):
                raise ValueError(f"{name} changes with the ratios: tasks cannot be derived on the device")

    def _flat(self, model: mujoco.MjModel) -> np.ndarray:
        return np.concatenate(
            [np.asarray(getattr(model, name), dtype=np.float64).ravel() for name in self.FIELDS]
        )


@wp.func
def _quat_mul(a: wp.vec4d, b: wp.vec4d) -> wp.vec4d:
    # MuJoCo's quaternion layout (w, x, y, z), Hamilton product a * b.
    return wp.vec4d(
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    )


@wp.func
def _quat_mat(q: wp.vec4d) -> wp.mat33d:
    # Rotation matrix of a unit quaternion (w, x, y, z); its columns are the rotated axes.
    w, x, y, z = q[0], q[1], q[2], q[3]
    one, two = wp.float64(1.0), wp.float64(2.0)
    return wp.mat33d(
        one - two * (y * y + z * z), two * (x * y - w * z), two * (x * z + w * y),
        two * (x * y + w * z), one - two * (x * x + z * z), two * (y * z - w * x),
        two * (x * z - w * y), two * (y * z + w * x), one - two * (x * x + y * y),
    )  # fmt: skip


@wp.func
def _eig3(full: wp.mat33d):
    """Eigenvalues (decreasing) and eigenframe quaternion of a symmetric 3x3 matrix, as the compiler finds them.

    Jacobi rotations accumulated in a quaternion, each zeroing the largest off-diagonal element (built from
    the half-angle tangent, accurate for small angles), until it is within 4e-15 of the largest element;
    then the eigenvalues sorted by quarter turns about the third axis. The same procedure as MuJoCo's
    compiler (``mjuu_eig3``), so the same frame: an eigenframe is unique only up to its axes' signs.
    """
    scale = wp.float64(0.0)
    for i in range(3):
        for j in range(3):
            scale = wp.max(scale, wp.abs(full[i, j]))
    tol = scale * wp.float64(4e-15)
    q = wp.vec4d(wp.float64(1.0), wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
    eig = wp.vec3d()
    for _it in range(500):
        v = _quat_mat(q)
        d = wp.transpose(v) * full * v
        eig = wp.vec3d(d[0, 0], d[1, 1], d[2, 2])
        # Warp mutates a variable in a loop only if it was declared with its type: int(...), not a literal.
        rk, ck, rotk = int(1), int(2), int(0)  # noqa: UP018
        if wp.abs(d[0, 1]) > wp.abs(d[0, 2]) and wp.abs(d[0, 1]) > wp.abs(d[1, 2]):
            rk, ck, rotk = 0, 1, 2
        elif wp.abs(d[0, 2]) > wp.abs(d[1, 2]):
            rk, ck, rotk = 0, 2, 1
        off = d[rk, ck]
        if wp.abs(off) <= tol:
            break
        tau = (d[ck, ck] - d[rk, rk]) / (wp.float64(2.0) * off)
        t = wp.float64(0.0)
        if tau >= wp.float64(0.0):
            t = wp.float64(1.0) / (tau + wp.sqrt(wp.float64(1.0) + tau * tau))
        else:
            t = wp.float64(-1.0) / (-tau + wp.sqrt(wp.float64(1.0) + tau * tau))
        h = t / (wp.float64(1.0) + wp.sqrt(wp.float64(1.0) + t * t))  # tan(angle / 2)
        c = wp.float64(1.0) / wp.sqrt(wp.float64(1.0) + h * h)
        turn = wp.vec4d(c, wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
        if rotk == 1:
            turn[2] = h * c
        elif rotk == 0:
            turn[1] = -h * c
        else:
            turn[3] = -h * c
        q = wp.normalize(_quat_mul(q, turn))
    eps = scale * wp.float64(1e-12)
    half = wp.float64(0.707106781186548)
    for j in range(3):
        j1 = j % 2
        if eig[j1] + eps < eig[j1 + 1]:
            swap = eig[j1]
            eig[j1] = eig[j1 + 1]
            eig[j1 + 1] = swap
            turn = wp.vec4d(half, wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
            turn[(j1 + 2) % 3 + 1] = half
            q = wp.normalize(_quat_mul(q, turn))
    return eig, q


@wp.func
def _affine(
    offset: wp.array(dtype=wp.float64),
    lin: wp.array2d(dtype=wp.float64),
    r: wp.array2d(dtype=wp.float64),
    k: int,
    row: int,
) -> wp.float64:
    # Row `row` of the affine table at task k: offset + lin @ ratios.
    value = offset[row]
    for j in range(lin.shape[1]):
        value += lin[row, j] * r[k, j]
    return value


@wp.func
def _capsule(radius: wp.float64, half: wp.float64, density: wp.float64):
    # The compiler's capsule: a cylinder of height 2 * half and two hemispheres; mass and the diagonal
    # inertia about its centre in its own frame (axis z).
    two, three, five = wp.float64(2.0), wp.float64(3.0), wp.float64(5.0)
    r2, height = radius * radius, two * half
    cylinder = density * wp.float64(wp.pi) * r2 * height
    sphere = density * wp.float64(4.0) * wp.float64(wp.pi) * r2 * radius / three
    across = cylinder * (three * r2 + height * height) / wp.float64(12.0) + sphere * (
        two * r2 / five + height * height / wp.float64(4.0) + three * height * radius / wp.float64(8.0)
    )
    along = cylinder * r2 / two + sphere * two * r2 / five
    return cylinder + sphere, wp.vec3d(across, across, along)


@wp.func
def _affine3(
    offset: wp.array(dtype=wp.float64),
    lin: wp.array2d(dtype=wp.float64),
    r: wp.array2d(dtype=wp.float64),
    k: int,
    element: int,
) -> wp.vec3d:
    # Element `element` (3 rows) of the table: geom g's size is element g, its pos ngeom + g, body b's pos
    # 2 ngeom + b.
    return wp.vec3d(
        _affine(offset, lin, r, k, 3 * element),
        _affine(offset, lin, r, k, 3 * element + 1),
        _affine(offset, lin, r, k, 3 * element + 2),
    )


@wp.kernel
def _derive_tasks(
    count: wp.array(dtype=int),
    worlds: wp.array(dtype=int),
    ratios: wp.array2d(dtype=wp.float64),
    offset: wp.array(dtype=wp.float64),
    lin: wp.array2d(dtype=wp.float64),
    geom_density: wp.array(dtype=wp.float64),
    geom_quat0: wp.array(dtype=wp.vec4d),
    body_geomadr: wp.array(dtype=int),
    body_geomnum: wp.array(dtype=int),
    friction0: wp.array(dtype=wp.vec3d),
    friction_column: int,
    gear0: wp.array2d(dtype=wp.float64),
    gear_column: wp.array(dtype=int),
    total_mass: wp.float64,
    # outputs: the world's slots of the batched model fields
    geom_size: wp.array2d(dtype=wp.vec3),
    geom_pos: wp.array2d(dtype=wp.vec3),
    body_pos: wp.array2d(dtype=wp.vec3),
    body_mass: wp.array2d(dtype=float),
    body_ipos: wp.array2d(dtype=wp.vec3),
    body_iquat: wp.array2d(dtype=wp.quat),
    body_inertia: wp.array2d(dtype=wp.vec3),
    geom_friction: wp.array2d(dtype=wp.vec3),
    actuator_gear: wp.array2d(dtype=wp.spatial_vector),
):
    k = wp.tid()
    if k >= count[0]:  # launched over every world, captured once: only the first count[0] are reset
        return
    w = worlds[k]
    ngeom, nbody = geom_quat0.shape[0], body_geomadr.shape[0]
    # Rows of the affine table: geom_size, then geom_pos, then body_pos, 3 per element.
    for g in range(ngeom):
        geom_size[w, g] = wp.vec3(_affine3(offset, lin, ratios, k, g))
        geom_pos[w, g] = wp.vec3(_affine3(offset, lin, ratios, k, ngeom + g))
        f = friction0[g]
        geom_friction[w, g] = wp.vec3(wp.vec3d(f[0] * ratios[k, friction_column], f[1], f[2]))
    for b in range(nbody):
        body_pos[w, b] = wp.vec3(_affine3(offset, lin, ratios, k, 2 * ngeom + b))
    # mj_setTotalmass: every body's mass and inertia scaled by total_mass / (the compiled total).
    compiled = wp.float64(0.0)
    for b in range(1, nbody):
        for g in range(body_geomadr[b], body_geomadr[b] + body_geomnum[b]):
            size = _affine3(offset, lin, ratios, k, g)
            mass, inertia = _capsule(size[0], size[1], geom_density[g])
            compiled += mass
    scale = total_mass / compiled
    for b in range(1, nbody):
        adr, num = body_geomadr[b], body_geomnum[b]
        if num == 1:
            # One geom: the body's inertial frame is the geom's frame.
            size = _affine3(offset, lin, ratios, k, adr)
            mass, inertia = _capsule(size[0], size[1], geom_density[adr])
            body_mass[w, b] = float(mass * scale)
            body_ipos[w, b] = wp.vec3(_affine3(offset, lin, ratios, k, ngeom + adr))
            q = geom_quat0[adr]
            body_iquat[w, b] = wp.quat(float(q[0]), float(q[1]), float(q[2]), float(q[3]))
            body_inertia[w, b] = wp.vec3(inertia * scale)
        else:
            # Several: their centre of mass, the summed inertia about it (each geom's rotated into the body
            # frame plus m (|d|² I - d dᵀ)), then its principal axes.
            mass = wp.float64(0.0)
            com = wp.vec3d()
            for g in range(adr, adr + num):
                size = _affine3(offset, lin, ratios, k, g)
                m, inertia = _capsule(size[0], size[1], geom_density[g])
                mass += m
                com += m * _affine3(offset, lin, ratios, k, ngeom + g)
            com = com / mass
            full = wp.mat33d()
            for g in range(adr, adr + num):
                size = _affine3(offset, lin, ratios, k, g)
                m, inertia = _capsule(size[0], size[1], geom_density[g])
                rot = _quat_mat(geom_quat0[g])
                d = _affine3(offset, lin, ratios, k, ngeom + g) - com
                full += rot * wp.diag(inertia) * wp.transpose(rot)
                full += m * (wp.dot(d, d) * wp.identity(3, dtype=wp.float64) - wp.outer(d, d))
            eig, q = _eig3(full)
            body_mass[w, b] = float(mass * scale)
            body_ipos[w, b] = wp.vec3(com)
            body_iquat[w, b] = wp.quat(float(q[0]), float(q[1]), float(q[2]), float(q[3]))
            body_inertia[w, b] = wp.vec3(eig * scale)
    for a in range(gear0.shape[0]):
        ratio = wp.float64(1.0)
        if gear_column[a] >= 0:
            ratio = ratios[k, gear_column[a]]
        actuator_gear[w, a] = wp.spatial_vector(
            float(gear0[a, 0] * ratio), float(gear0[a, 1]), float(gear0[a, 2]),
            float(gear0[a, 3]), float(gear0[a, 4]), float(gear0[a, 5]),
        )  # fmt: skip


class DeviceTasks:
    """Gives worlds new tasks on the device: the compiler's rules as one kernel, then ``set_const``.

    For a model whose geoms (of its moving bodies) are capsules sized and placed affinely in the ratios
    (:class:`AffineGeometry`), with masses from density scaled to ``total_mass`` (``mj_setTotalmass``),
    sliding friction scaled by ratio ``friction_column`` and each actuator's gear by ratio
    ``gear_columns[a]`` (-1: fixed). The kernel writes ``TASK_FIELDS``; MjWarp's ``set_const`` then
    recomputes subtree masses, bounds, ``*_invweight0``, ``actuator_acc0`` and the camera and light
    references of every world, as ``mj_setConst`` does after a compile. No host MuJoCo call per world.

    Args:
        worlds: the batch to write into.
        geometry: the affine geometry (its ``model`` is the ratio-1 compile).
        geom_density: (ngeom,) density of each geom.
        friction_column, gear_columns: which ratio scales friction and each gear.
        total_mass: the mass every task's bodies are scaled to.

    Raises:
        ValueError: if a moving body has a geom that is not a capsule, or no geom.
    """

    def __init__(
        self,
        worlds: WarpWorlds,
        geometry: AffineGeometry,
        geom_density: np.ndarray,
        friction_column: int,
        gear_columns: Sequence[int],
        total_mass: float,
    ) -> None:
        model = geometry.model
        moving = model.geom_bodyid > 0
        if (model.geom_type[moving] != CAPSULE).any() or (model.body_geomnum[1:] == 0).any():
            raise ValueError("device tasks need every moving body to have geoms, all capsules")
        self.worlds = worlds
        self.n_params = geometry.lin.shape[1]
        self.total_mass = float(total_mass)
        self.friction_column = int(friction_column)
        with wp.ScopedDevice(worlds.device):
            self._tables = dict(
                offset=wp.array(geometry.const, dtype=wp.float64),
                lin=wp.array(geometry.lin, dtype=wp.float64),
                geom_density=wp.array(np.asarray(geom_density, dtype=np.float64), dtype=wp.float64),
                geom_quat0=wp.array(model.geom_quat, dtype=wp.vec4d),
                body_geomadr=wp.array(model.body_geomadr, dtype=int),
                body_geomnum=wp.array(model.body_geomnum, dtype=int),
                friction0=wp.array(model.geom_friction, dtype=wp.vec3d),
                gear0=wp.array(model.actuator_gear, dtype=wp.float64),
                gear_column=wp.array(np.asarray(gear_columns, dtype=np.int32), dtype=int),
            )
        self._graph = None
        self._count: wp.array | None = None

    def set_tasks(self, worlds: np.ndarray, ratios: np.ndarray) -> None:
        """Gives ``worlds`` (k,) the tasks ``ratios`` (k, p): their constants, then every derived one.

        The kernel and ``set_const`` run as one graph captured at the first call (their Python launch
        overhead is most of their cost on a CPU); the worlds and ratios go in through persistent arrays.
        """
        w = self.worlds
        k = len(worlds)
        if k == 0:
            return
        ratios = np.asarray(ratios, dtype=np.float64)
        if ratios.shape != (k, self.n_params):
            raise ValueError(f"expected ratios of shape {(k, self.n_params)}, received {ratios.shape}")
        with wp.ScopedDevice(w.device):
            if self._count is None:
                self._count = wp.zeros(1, dtype=int)
                self._worlds = wp.zeros(w.nworld, dtype=int)
                self._ratios = wp.ones((w.nworld, self.n_params), dtype=wp.float64)
            index = np.zeros(w.nworld, dtype=np.int32)
            index[:k] = worlds
            padded = np.ones((w.nworld, self.n_params))
            padded[:k] = ratios
            self._count.assign(np.array([k], dtype=np.int32))
            self._worlds.assign(index)
            self._ratios.assign(padded)
            self._graph = run_captured(self._graph, self._launch, w.device)
        w.host_copy_stale = True

    def _launch(self) -> None:
        t, m = self._tables, self.worlds.model
        wp.launch(
            _derive_tasks,
            dim=self.worlds.nworld,
            inputs=[
                self._count, self._worlds, self._ratios, t["offset"], t["lin"], t["geom_density"],
                t["geom_quat0"], t["body_geomadr"], t["body_geomnum"], t["friction0"], self.friction_column,
                t["gear0"], t["gear_column"], wp.float64(self.total_mass),
            ],
            outputs=[
                m.geom_size, m.geom_pos, m.body_pos, m.body_mass, m.body_ipos, m.body_iquat,
                m.body_inertia, m.geom_friction, m.actuator_gear,
            ],
        )  # fmt: skip
        # restore=False: the worlds' next step recomputes every kinematic quantity from qpos anyway
        # (set_const puts qpos back itself).
        mjw.set_const(m, self.worlds.data, restore=False)
