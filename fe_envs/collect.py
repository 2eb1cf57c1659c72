"""Multi-function datasets in the paper's layout: F functions sampled at D inputs each.

File format: a NumPy ``.npz`` archive (``numpy.load``), with

| key | dtype, shape | meaning |
|---|---|---|
| ``x`` | float32 (D, n), or (F, D, n) when inputs are not shared | inputs |
| ``y`` | float32 (F, D, m) | outputs of function f at the inputs |
| ``task`` | float32 (F, t) | each function's ``info["task"]`` (the cheetah's hidden ratios) |
| ``is_test`` | bool (F,) | the train/test split, by function |
| ``x_ood``, ``y_ood``, ``task_ood`` | as above | optional out-of-distribution functions (same x) |
| ``task_names`` | str (t,) | names of the task entries, where the env has them |
| ``env_id``, ``seed``, ``format_version`` | scalars | provenance |
| ``seeding`` | str scalar | ``"per-function"``, only in datasets collected on Ray (see below) |

For fe/HalfCheetahHiP every function shares the same D (state, action) inputs: states from the shipped
pool, actions uniform in [-1, 1], x = (obs, action), y = next obs − obs. For other environments each
function's reset ``info["function_data"]`` is stored as it comes (inputs per function).

Seeding. By default the functions come one after the other from one environment seeded once with
``seed`` (function f's task depends on the f before it). With ``use_ray=True`` (``fe-envs collect --ray
--num-workers K``) the functions are collected by K Ray workers (``fe_envs.integrations.ray_collect``),
and each function's environment is reset with its own seed, spawned from ``seed`` with
``numpy.random.SeedSequence.spawn``, so the dataset is byte-identical for every K (and every order in
which the workers finish). The two schemes give different datasets for the same ``seed``: the default
keeps the stream seeding so that datasets collected before Ray support can be reproduced exactly.

The target is locked and its folder checked before collection starts, so a read-only folder or a second
run aimed at the same file fails at once; the archive is written to a unique temporary file beside the
target and renamed at the end (``fe_envs.atomic``), so an interrupted run never leaves a file that looks
complete. A write that fails (a full disk, a file-size limit) removes the temporary file, leaves the target
as it was, and raises ``CollectWriteError`` naming the file and the system's reason.
"""

from __future__ import annotations

import functools
import numbers
import os
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from fe_envs.atomic import atomic_path, output_lock
from fe_envs.catalog import family_of
from fe_envs.envs import MAX_EXAMPLE_POINTS

FORMAT_VERSION = 1


class CollectWorkerError(RuntimeError):
    """A worker of a ``use_ray`` collection failed; the message names the functions and the worker's error."""


class CollectWriteError(OSError):
    """Writing the dataset failed (a full disk, a file-size limit, an I/O error); the target is unchanged.

    An ``OSError`` with the system's ``errno``; ``fe-envs collect`` reports it on its one error line.
    """


def collect(
    env_id: str,
    n_functions: int,
    n_points: int,
    path: str | os.PathLike[str] | None,
    *,
    test_fraction: float = 0.5,
    n_ood_functions: int = 0,
    seed: int = 0,
    progress: bool = True,
    env_kwargs: dict[str, Any] | None = None,
    use_ray: bool = False,
    num_workers: int | None = None,
) -> dict[str, np.ndarray]:
    """Collects a dataset and writes it to ``path`` (see the module docstring for the schema).

    Args:
        env_id: a registered fe/ environment id.
        n_functions: F, functions (episodes with new tasks).
        n_points: D, inputs per function (at most ``MAX_EXAMPLE_POINTS``, 1 000 000).
        path: the ``.npz`` file to write (None: only return the arrays).
        test_fraction: share of the functions marked ``is_test``.
        n_ood_functions: functions from the family's OOD id (``fe_envs.catalog``; cheetah only), on the
            same inputs.
        seed: seeds the task stream and the inputs.
        progress: show a progress bar.
        env_kwargs: extra ``gym.make`` arguments.
        use_ray: collect on Ray (local, or the cluster named by ``RAY_ADDRESS``), with per-function
            seeds (module docstring); needs ``fe-envs[ray]``.
        num_workers: with ``use_ray``, K workers of one CPU each (None: every CPU of the cluster).

    Returns:
        The arrays written.

    Raises (the first three before any work starts):
        ValueError: a bad argument.
        PermissionError: the folder of ``path`` cannot be written.
        fe_envs.atomic.OutputLockedError: another process is writing ``path``.
        CollectWorkerError: a Ray worker failed (the message is the worker's); nothing is written.
        CollectWriteError: writing ``path`` failed (e.g. the disk is full); ``path`` is as it was.
        ModuleNotFoundError: ``use_ray`` without Ray installed.
    """
    for name, value in (
        ("n_functions", n_functions),
        ("n_points", n_points),
        ("n_ood_functions", n_ood_functions),
        ("seed", seed),
    ):
        if not isinstance(value, numbers.Integral) or isinstance(value, bool):
            raise ValueError(f"{name} must be an integer, got {value!r}")
    if n_functions < 1 or n_points < 1:
        raise ValueError(f"n_functions and n_points must be >= 1, got {n_functions} and {n_points}")
    # The envs' own limit; pendulum's and cheetah's inputs are drawn without their constructor.
    if n_points > MAX_EXAMPLE_POINTS:
        raise ValueError(
            f"n_points must be <= {MAX_EXAMPLE_POINTS} (the limit on example points), got {n_points}"
        )
    if n_ood_functions < 0 or seed < 0:
        raise ValueError(f"n_ood_functions and seed must be >= 0, got {n_ood_functions} and {seed}")
    if not 0.0 <= test_fraction <= 1.0:  # also False for NaN
        raise ValueError(f"test_fraction must be in [0, 1], got {test_fraction}")
    if num_workers is not None:
        if not use_ray:
            raise ValueError("num_workers needs use_ray=True (the default collection runs in this process)")
        if not isinstance(num_workers, numbers.Integral) or isinstance(num_workers, bool) or num_workers < 1:
            raise ValueError(f"num_workers must be an integer >= 1, got {num_workers!r}")
    args = (env_id, n_functions, n_points, test_fraction, n_ood_functions, seed, progress, env_kwargs)
    if use_ray:
        try:
            from fe_envs.integrations.ray_collect import collect_on_ray
        except ModuleNotFoundError as error:
            if error.name != "ray":
                raise
            raise ModuleNotFoundError('use_ray needs Ray: pip install "fe-envs[ray]"', name="ray") from error

        gather = functools.partial(collect_on_ray, *args, num_workers=num_workers)
    else:
        gather = functools.partial(_collect, *args)

    if path is None:
        return gather()
    path = os.fspath(path)
    if not path.endswith(".npz"):
        raise ValueError(f"path must end in .npz, got {path!r}")
    with output_lock(path):
        arrays = gather()
        try:
            with atomic_path(path) as tmp, open(tmp, "wb") as out:
                np.savez(out, **arrays)
        except OSError as error:
            size = sum(a.nbytes for a in arrays.values())
            written = CollectWriteError(
                f"could not write {path} ({size / 2**20:.1f} MiB of arrays): {error.strerror or error}; "
                "the collected data is lost, the file is as it was (free space or raise the file-size "
                "limit, then run again)"
            )
            written.errno = error.errno
            raise written from error
    return arrays


def _collect(
    env_id: str,
    n_functions: int,
    n_points: int,
    test_fraction: float,
    n_ood_functions: int,
    seed: int,
    progress: bool,
    env_kwargs: dict[str, Any] | None,
) -> dict[str, np.ndarray]:
    import fe_envs  # noqa: F401  (registers the ids)

    kwargs = dict(env_kwargs or {})
    ood_id = family_of(env_id).ood_id if n_ood_functions else None
    if n_ood_functions and ood_id is None:
        raise ValueError(f"{env_id} has no OOD variant to collect from")
    env = gym.make(env_id, **{"n_example_points": 0, **kwargs}).unwrapped
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    arrays: dict[str, Any] = {"env_id": np.array(env_id), "seed": np.array(seed)}
    if hasattr(env, "simulate_transitions"):
        x = env.example_transitions(n_points, rng)["x"]
        arrays["x"] = x
        arrays["y"], arrays["task"] = _shared_inputs(env, x, n_functions, seed, progress, "functions")
        if ood_id is not None:
            ood = gym.make(ood_id, **{"n_example_points": 0, **kwargs}).unwrapped
            arrays["y_ood"], arrays["task_ood"] = _shared_inputs(
                ood, x, n_ood_functions, seed + 1, progress, "OOD functions"
            )
    else:
        env = gym.make(env_id, n_example_points=n_points, **kwargs).unwrapped
        xs, ys, tasks = [], [], []
        for f in tqdm(range(n_functions), desc="functions", disable=not progress):
            _, info = env.reset(seed=seed if f == 0 else None)
            xs.append(info["function_data"]["x"])
            ys.append(info["function_data"]["y"])
            tasks.append(info["task"])
        arrays["x"], arrays["y"], arrays["task"] = np.stack(xs), np.stack(ys), np.stack(tasks)
    names = getattr(env, "hidden_param_names", None)
    if names is not None:
        arrays["task_names"] = np.array(names)
    arrays["is_test"] = split_functions(n_functions, test_fraction, rng)
    arrays["format_version"] = np.array(FORMAT_VERSION)
    return arrays


def split_functions(n_functions: int, test_fraction: float, rng: np.random.Generator) -> np.ndarray:
    """``is_test``: a random ``round(test_fraction * n_functions)`` of the functions, drawn with ``rng``."""
    n_test = int(round(test_fraction * n_functions))
    is_test = np.zeros(n_functions, dtype=bool)
    is_test[rng.permutation(n_functions)[:n_test]] = True
    return is_test


def _shared_inputs(
    env: Any, x: np.ndarray, n_functions: int, seed: int, progress: bool, what: str
) -> tuple[np.ndarray, np.ndarray]:
    ys = np.empty((n_functions, x.shape[0], env.observation_space.shape[0]), dtype=np.float32)
    tasks = []
    for f in tqdm(range(n_functions), desc=what, disable=not progress):
        _, info = env.reset(seed=seed if f == 0 else None)
        ys[f] = env.simulate_transitions(x)
        tasks.append(info["task"])
    return ys, np.stack(tasks).astype(np.float32)


def load(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Reads a dataset written by ``collect`` (no pickled objects are loaded)."""
    with np.load(os.fspath(path), allow_pickle=False) as archive:
        data = {key: archive[key] for key in archive.files}
    version = int(data.get("format_version", -1))
    if version != FORMAT_VERSION:
        raise ValueError(f"{path} has dataset format version {version}; this fe_envs reads {FORMAT_VERSION}")
    return data
