"""``fe-envs collect --ray``: the functions of a dataset collected by K Ray workers, the same for every K.

Each function f gets its own seed, spawned from the dataset's seed with ``numpy.random.SeedSequence``,
and its environment is reset with that seed alone; so function f's task and data depend on nothing but
(seed, f), and the dataset is byte-identical whichever worker collects f, in whichever order, for any K.
The seed tree: ``SeedSequence(seed).spawn(4)`` gives the streams of the shared inputs, the train/test
split, the functions (``.spawn(F)``, one child per function) and the OOD functions (``.spawn(F_ood)``).

The driver runs the functions in chunks as Ray tasks of one CPU each, at most K at a time (a new one
as one finishes; Ray reuses its worker processes), and reports progress as chunks complete. Results
are assembled in memory; ``fe_envs.collect`` writes the archive only when every function is in, so a
failed or interrupted run leaves no file. A worker's error is raised here as
``fe_envs.collect.CollectWorkerError``, with the worker's exception type and message.
"""

from __future__ import annotations

import inspect
import math
from typing import Any

import gymnasium as gym
import numpy as np
import ray
from tqdm.auto import tqdm

from fe_envs.collect import FORMAT_VERSION, CollectWorkerError, split_functions

# Chunks per task slot: enough to balance uneven workers and report progress, few enough that each
# task's overhead (about a millisecond, plus building the environment) stays small.
CHUNKS_PER_TASK_SLOT = 4
MAX_CHUNK = 16


def seed_of(child: np.random.SeedSequence) -> int:
    """The integer ``reset`` seed of one function's ``SeedSequence`` child."""
    return int(child.generate_state(1, np.uint32)[0])


def ood_id(env_id: str) -> str:
    """The id of ``env_id``'s out-of-distribution variant (``fe/X-v0`` → ``fe/X-OOD-v0``)."""
    return env_id.replace("-v", "-OOD-v", 1)


def _make(env_id: str, n_example_points: int, env_kwargs: dict[str, Any]) -> Any:
    import fe_envs  # noqa: F401  (registers the ids in the worker process)

    kwargs = {"n_example_points": n_example_points, **env_kwargs}
    # One simulation thread per task: the K tasks running at once are the parallelism.
    creator = gym.envs.registration.load_env_creator(gym.spec(env_id).entry_point)
    if "n_threads" in inspect.signature(creator).parameters:
        kwargs.setdefault("n_threads", 1)
    return gym.make(env_id, **kwargs).unwrapped


@ray.remote(num_cpus=1)
def _describe(env_id: str, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """Whether the functions share inputs (``simulate_transitions``), and the task names if any."""
    env = _make(env_id, 0, env_kwargs)
    return {
        "shared": hasattr(env, "simulate_transitions"),
        "task_names": getattr(env, "hidden_param_names", None),
    }


@ray.remote(num_cpus=1)
def _shared_inputs(env_id: str, n_points: int, env_kwargs: dict[str, Any], seed: Any) -> np.ndarray:
    """The D shared inputs x, drawn with the generator of ``seed`` (a ``SeedSequence``)."""
    return _make(env_id, 0, env_kwargs).example_transitions(n_points, np.random.default_rng(seed))["x"]


@ray.remote(num_cpus=1)
def _functions(
    env_id: str, n_points: int, env_kwargs: dict[str, Any], seeds: list[int], x: np.ndarray | None
) -> dict[str, np.ndarray]:
    """Function f for each seed, stacked: ``y`` and ``task``, and ``x`` unless the inputs are shared."""
    if x is not None:
        env = _make(env_id, 0, env_kwargs)
        ys, tasks = [], []
        for seed in seeds:
            _, info = env.reset(seed=seed)
            ys.append(env.simulate_transitions(x).astype(np.float32))
            tasks.append(info["task"])
        return {"y": np.stack(ys), "task": np.stack(tasks).astype(np.float32)}
    env = _make(env_id, n_points, env_kwargs)
    infos = [env.reset(seed=seed)[1] for seed in seeds]
    return {
        "x": np.stack([info["function_data"]["x"] for info in infos]),
        "y": np.stack([info["function_data"]["y"] for info in infos]),
        "task": np.stack([info["task"] for info in infos]),
    }


def collect_on_ray(
    env_id: str,
    n_functions: int,
    n_points: int,
    test_fraction: float,
    n_ood_functions: int,
    seed: int,
    progress: bool,
    env_kwargs: dict[str, Any] | None,
    *,
    num_workers: int | None = None,
) -> dict[str, np.ndarray]:
    """The arrays of ``fe_envs.collect.collect`` (arguments checked there), from Ray, with per-function seeds.

    Uses the running Ray if there is one, else starts one with ``ray.init()`` (local, or the cluster named
    by ``RAY_ADDRESS``) and shuts it down at the end.

    Raises:
        ValueError: an unknown id, OOD functions for an env without an OOD variant, or more workers than
            the cluster has CPUs (the tasks would wait forever).
        CollectWorkerError: a worker failed; the message names the functions and gives the worker's error.
    """
    import fe_envs  # noqa: F401  (registers the ids)

    if env_id not in gym.registry:
        raise ValueError(f"expected a registered environment id, received {env_id!r}")
    if n_ood_functions and ood_id(env_id) not in gym.registry:
        raise ValueError(f"{env_id} has no OOD variant to collect from")
    started = not ray.is_initialized()
    if started:
        ray.init()
    try:
        cpus = int(ray.cluster_resources().get("CPU", 0))
        k = cpus if num_workers is None else num_workers
        if not 1 <= k <= cpus:
            raise ValueError(f"num_workers={k} needs {k} CPUs, one per task; the Ray cluster has {cpus}")
        kwargs = dict(env_kwargs or {})
        inputs_seq, split_seq, functions_seq, ood_seq = np.random.SeedSequence(seed).spawn(4)
        about = _get(_describe.remote(env_id, kwargs), "the environment's description")
        if n_ood_functions and not about["shared"]:
            raise ValueError(f"{env_id} has no OOD variant to collect from")
        arrays: dict[str, Any] = {"env_id": np.array(env_id), "seed": np.array(seed)}
        x_ref = None
        if about["shared"]:
            arrays["x"] = _get(
                _shared_inputs.remote(env_id, n_points, kwargs, inputs_seq), "the shared inputs"
            )
            x_ref = ray.put(arrays["x"])
        with tqdm(total=n_functions + n_ood_functions, desc="functions", disable=not progress) as bar:
            for env, children, key, label in (
                (env_id, functions_seq.spawn(n_functions), "", "functions"),
                (ood_id(env_id), ood_seq.spawn(n_ood_functions), "_ood", "OOD functions"),
            ):
                if children:
                    part = _run(k, children, (env, n_points, kwargs), x_ref, bar, label)
                    arrays.update({name + key: value for name, value in part.items()})
        if about["task_names"] is not None:
            arrays["task_names"] = np.array(about["task_names"])
        arrays["is_test"] = split_functions(n_functions, test_fraction, np.random.default_rng(split_seq))
        arrays["seeding"] = np.array("per-function")
        arrays["format_version"] = np.array(FORMAT_VERSION)
        return arrays
    finally:
        if started:
            ray.shutdown()


def _run(
    k: int,
    children: list[np.random.SeedSequence],
    env: tuple[str, int, dict[str, Any]],
    x_ref: Any,
    bar: tqdm,
    label: str,
) -> dict[str, np.ndarray]:
    """The functions of ``children``, stacked in order, collected in chunks by at most ``k`` tasks at once.

    ``env`` is (id, points, kwargs) of the environment and ``x_ref`` the shared inputs (None if none).
    """
    size = max(1, min(MAX_CHUNK, math.ceil(len(children) / (CHUNKS_PER_TASK_SLOT * k))))
    chunks = [(i, [seed_of(c) for c in children[i : i + size]]) for i in range(0, len(children), size)]
    chunks.reverse()  # popped from the end: submitted in order
    pending: dict[Any, tuple[int, int]] = {}
    parts: dict[int, dict[str, np.ndarray]] = {}
    try:
        while chunks or pending:
            while chunks and len(pending) < k:
                first, seeds = chunks.pop()
                pending[_functions.remote(*env, seeds, x_ref)] = (first, len(seeds))
            (ready,), _ = ray.wait(list(pending), num_returns=1)
            first, count = pending.pop(ready)
            parts[first] = _get(ready, f"{label} {first}..{first + count - 1}")
            bar.update(count)
    finally:
        for ref in pending:  # after a failure or Ctrl-C: the rest would only be thrown away
            ray.cancel(ref)
    ordered = [parts[first] for first in sorted(parts)]
    return {name: np.concatenate([part[name] for part in ordered]) for name in ordered[0]}


def _get(ref: Any, what: str) -> Any:
    """``ray.get(ref)``, with a worker's exception raised as ``CollectWorkerError`` carrying its message."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as error:  # the task raised: report its own exception
        cause = getattr(error, "cause", None) or error
        raise CollectWorkerError(
            f"a collect worker failed on {what}: {type(cause).__name__}: {cause}"
        ) from error
    except ray.exceptions.RayError as error:  # the worker process died (killed, out of memory, ...)
        raise CollectWorkerError(f"a collect worker was lost on {what}: {error}") from error
