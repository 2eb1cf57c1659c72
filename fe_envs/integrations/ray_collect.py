"""``fe-envs collect --ray``: the functions of a dataset collected by K Ray workers, the same for every K.

Each function f gets its own seed, spawned from the dataset's seed with ``numpy.random.SeedSequence``,
and its environment is reset with that seed alone; so function f's task and data depend on nothing but
(seed, f), and the dataset is byte-identical whichever worker collects f, in whichever order, for any K.
The seed tree: ``SeedSequence(seed).spawn(4)`` gives the streams of the shared inputs, the train/test
split, the functions (``.spawn(F)``, one child per function) and the OOD functions (``.spawn(F_ood)``).

The driver hands out chunks of functions to K actors of one CPU each (each keeps its environment between
chunks) and reports progress as chunks complete. Results are assembled in memory; ``fe_envs.collect``
writes the archive only when every function is in, so a failed or interrupted run leaves no file. A
worker's error is raised here as ``fe_envs.collect.CollectWorkerError``, with the worker's exception
type and message.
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

# Chunks per worker: enough to balance uneven workers and report progress, few enough that the
# per-call overhead (about a millisecond) stays negligible.
CHUNKS_PER_WORKER = 4
MAX_CHUNK = 16


def seed_of(child: np.random.SeedSequence) -> int:
    """The integer ``reset`` seed of one function's ``SeedSequence`` child."""
    return int(child.generate_state(1, np.uint32)[0])


def ood_id(env_id: str) -> str:
    """The id of ``env_id``'s out-of-distribution variant (``fe/X-v0`` → ``fe/X-OOD-v0``)."""
    return env_id.replace("-v", "-OOD-v", 1)


@ray.remote(num_cpus=1)
class FunctionWorker:
    """One Ray worker: builds its environments on first use and collects the functions it is given.

    Environments are built in the methods, not the constructor, so that a bad argument comes back as the
    failed call's error (with its message) instead of as a dead actor.
    """

    def __init__(self, env_id: str, n_points: int, env_kwargs: dict[str, Any]) -> None:
        self._env_id, self._n_points, self._kwargs = env_id, n_points, env_kwargs
        self._envs: dict[tuple[str, int], Any] = {}

    def _env(self, env_id: str, n_example_points: int) -> Any:
        if (env_id, n_example_points) not in self._envs:
            import fe_envs  # noqa: F401  (registers the ids in this worker process)

            kwargs = {"n_example_points": n_example_points, **self._kwargs}
            # One simulation thread per worker: the workers are the parallelism.
            creator = gym.envs.registration.load_env_creator(gym.spec(env_id).entry_point)
            if "n_threads" in inspect.signature(creator).parameters:
                kwargs.setdefault("n_threads", 1)
            self._envs[env_id, n_example_points] = gym.make(env_id, **kwargs).unwrapped
        return self._envs[env_id, n_example_points]

    def describe(self) -> dict[str, Any]:
        """Whether the functions share inputs (``simulate_transitions``), and the task names if any."""
        env = self._env(self._env_id, 0)
        return {
            "shared": hasattr(env, "simulate_transitions"),
            "task_names": getattr(env, "hidden_param_names", None),
        }

    def shared_inputs(self, seed: np.random.SeedSequence) -> np.ndarray:
        """The D shared inputs x, drawn with ``seed``'s generator."""
        return self._env(self._env_id, 0).example_transitions(self._n_points, np.random.default_rng(seed))[
            "x"
        ]

    def functions(self, seeds: list[int], x: np.ndarray | None, ood: bool) -> dict[str, np.ndarray]:
        """Function f for each seed: ``y`` (and ``x`` unless shared) and ``task``, stacked."""
        if x is not None:
            env = self._env(ood_id(self._env_id) if ood else self._env_id, 0)
            ys, tasks = [], []
            for seed in seeds:
                _, info = env.reset(seed=seed)
                ys.append(env.simulate_transitions(x).astype(np.float32))
                tasks.append(info["task"])
            return {"y": np.stack(ys), "task": np.stack(tasks).astype(np.float32)}
        env = self._env(self._env_id, self._n_points)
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
            the cluster has CPUs (the actors would wait forever).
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
    workers: list[Any] = []
    try:
        cpus = int(ray.cluster_resources().get("CPU", 0))
        k = cpus if num_workers is None else num_workers
        if not 1 <= k <= cpus:
            raise ValueError(f"num_workers={k} needs {k} CPUs of one worker each; the Ray cluster has {cpus}")
        workers = [FunctionWorker.remote(env_id, n_points, dict(env_kwargs or {})) for _ in range(k)]
        inputs_seq, split_seq, functions_seq, ood_seq = np.random.SeedSequence(seed).spawn(4)
        about = _get(workers[0].describe.remote(), "the environment's description")
        if n_ood_functions and not about["shared"]:
            raise ValueError(f"{env_id} has no OOD variant to collect from")
        arrays: dict[str, Any] = {"env_id": np.array(env_id), "seed": np.array(seed)}
        x = (
            _get(workers[0].shared_inputs.remote(inputs_seq), "the shared inputs")
            if about["shared"]
            else None
        )
        if x is not None:
            arrays["x"] = x
        x_ref = None if x is None else ray.put(x)
        jobs = [(False, f, s) for f, s in enumerate(functions_seq.spawn(n_functions))]
        jobs += [(True, f, s) for f, s in enumerate(ood_seq.spawn(n_ood_functions))]
        results = _run(workers, jobs, x_ref, progress)
        for ood, key in ((False, ""), (True, "_ood")):
            parts = [results[(o, start)] for o, start in sorted(results) if o == ood]
            if parts:
                for name in parts[0]:
                    arrays[name + key] = np.concatenate([p[name] for p in parts])
        if about["task_names"] is not None:
            arrays["task_names"] = np.array(about["task_names"])
        arrays["is_test"] = split_functions(n_functions, test_fraction, np.random.default_rng(split_seq))
        arrays["seeding"] = np.array("per-function")
        arrays["format_version"] = np.array(FORMAT_VERSION)
        return arrays
    finally:
        for worker in workers:
            ray.kill(worker)
        if started:
            ray.shutdown()


def _run(
    workers: list[Any], jobs: list[tuple[bool, int, np.random.SeedSequence]], x_ref: Any, progress: bool
) -> dict[tuple[bool, int], dict[str, np.ndarray]]:
    """Runs ``jobs`` (ood, index, seed) in chunks on ``workers``, a new chunk to each worker that finishes."""
    size = max(1, min(MAX_CHUNK, math.ceil(len(jobs) / (CHUNKS_PER_WORKER * len(workers)))))
    chunks = []
    for ood in (False, True):
        mine = [(f, s) for o, f, s in jobs if o == ood]
        chunks += [(ood, mine[i : i + size]) for i in range(0, len(mine), size)]
    chunks.reverse()  # popped from the end: the in-distribution functions first
    idle, pending, results = list(workers), {}, {}
    with tqdm(total=len(jobs), desc="functions", disable=not progress) as bar:
        while chunks or pending:
            while idle and chunks:
                worker, (ood, chunk) = idle.pop(), chunks.pop()
                ref = worker.functions.remote([seed_of(s) for _, s in chunk], x_ref, ood)
                pending[ref] = (worker, ood, chunk)
            (ready,), _ = ray.wait(list(pending), num_returns=1)
            worker, ood, chunk = pending.pop(ready)
            first, last = chunk[0][0], chunk[-1][0]
            what = f"{'OOD ' if ood else ''}functions {first}..{last}"
            results[(ood, first)] = _get(ready, what)
            bar.update(len(chunk))
            idle.append(worker)
    return results


def _get(ref: Any, what: str) -> Any:
    """``ray.get(ref)``, with a worker's exception raised as ``CollectWorkerError`` carrying its message."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as error:
        cause = getattr(error, "cause", None) or error
        raise CollectWorkerError(
            f"a collect worker failed on {what}: {type(cause).__name__}: {cause}"
        ) from error
