"""One way to evaluate any policy on a family's standard task splits, and the statistics to report it.

A *split* is a fixed list of tasks: task i is what ``env.reset(seed=split.seeds[i])`` draws (the hidden
parameters, runner or goal, this episode's example data and the start state), on the split's env id and
``gym.make`` arguments. Every policy evaluated on a split meets the same tasks, so per-task results can be
compared pairwise. The standard splits of a family (:func:`splits`):

- ``"train"``: tasks of the training distribution (tag: the training runners; Ms. Pac-Man: the training
  goals);
- ``"test"``: held-out tasks. Tag and Ms. Pac-Man: the held-out runners and goals, which no run trains on.
  Half-Cheetah and the pendulum: in-distribution tasks from a reserved block of seeds (a training run's
  resets are seeded below it and then drawn from the env's own stream, so no run meets them);
- ``"ood"``: tasks drawn outside the training ranges, where the family has an OOD id;
- ``"validation"``: where the family has one (``fe/TagPO-v2``'s validation runners), tasks no run trains
  on for making choices, so that the held-out tasks are evaluated once, after every choice.

:func:`evaluate` runs a policy — a Stable-Baselines3 model (anything with ``predict``) or a callable from
a batch of observations to a batch of actions — under the wrapper stack you pass, and returns per-task
returns (and success where the env reports it). :func:`iqm`, :func:`paired_difference` and
:func:`probability_of_improvement` aggregate runs × tasks with rliable's stratified bootstrap.

Example:
    >>> import numpy as np
    >>> from fe_envs.evaluation import evaluate, splits
    >>> sorted(splits("fe/PendulumHiP-v0"))
    ['ood', 'test', 'train']
    >>> zero_torque = lambda obs: np.zeros((len(obs), 1), np.float32)
    >>> result = evaluate(zero_torque, "fe/PendulumHiP-v0", "test", n_tasks=3)
    >>> result.returns.shape, result.tasks.shape
    ((3,), (3, 4))
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fe_envs.catalog import Family, family_of

# Seed blocks of the standard splits: task i of a split is reset with seed BLOCK + i. Far above the seeds
# that runs start from (0-99 and their vector envs' offsets), and apart so splits never share a task.
SEED_BLOCKS = {"train": 1_000_000, "test": 2_000_000, "ood": 3_000_000, "validation": 4_000_000}
DEFAULT_TASKS = 50

Policy = Any  # an object with ``predict(obs, deterministic=...)``, or a callable (batch of obs) -> actions
Wrap = Callable[[Any], Any]


@dataclass(frozen=True)
class Split:
    """A fixed list of tasks: ``gym.make(env_id, **env_kwargs).reset(seed=seeds[i])`` is task i."""

    name: str
    env_id: str
    env_kwargs: Mapping[str, Any]
    seeds: tuple[int, ...]


@dataclass
class Evaluation:
    """Per-task results of one policy on one split (one episode a task; ``episodes_per_task`` averaged).

    Attributes:
        split: the split evaluated.
        returns: float (tasks,), the undiscounted episode return of each task.
        lengths: float (tasks,), the episode lengths.
        tasks: float32 (tasks, task_dim), ``info["task"]`` at each task's reset: what the tasks were.
        success: float (tasks,) success rate, where the env reports ``is_success``; else None.
    """

    split: Split
    returns: np.ndarray
    lengths: np.ndarray
    tasks: np.ndarray
    success: np.ndarray | None = None

    def summary(self) -> dict[str, float]:
        """Mean, median, min and max return (and the success rate) over the split's tasks."""
        out = {
            "return_mean": float(self.returns.mean()),
            "return_median": float(np.median(self.returns)),
            "return_min": float(self.returns.min()),
            "return_max": float(self.returns.max()),
        }
        if self.success is not None:
            out["success_rate"] = float(self.success.mean())
        return out


def _test_kwargs(family: Family) -> Mapping[str, Any] | None:
    """The held-out split's arguments for families whose held-out tasks are a named set."""
    entry = family.eval_splits.get("test")
    return None if entry is None else entry[1]


def splits(env_id: str, n_tasks: int = DEFAULT_TASKS) -> dict[str, Split]:
    """The standard splits (``train``, ``test``, and ``ood`` and ``validation`` where the family has them)
    of ``env_id``.

    Args:
        env_id: any registered fe_envs id; its family decides the splits, and an OOD id's own family is
            its in-distribution one (``fe/HalfCheetahHiP-OOD-v0`` gives the cheetah's splits).
        n_tasks: tasks in each split.

    Raises:
        ValueError: for an id that fe_envs does not register, or ``n_tasks`` < 1.
    """
    family = family_of(env_id)
    if not isinstance(n_tasks, int | np.integer) or isinstance(n_tasks, bool) or n_tasks < 1:
        raise ValueError(f"n_tasks must be a positive integer; received {n_tasks!r}")
    main = family.ids[0] if env_id == family.ood_id else env_id
    train = dict(family.train_kwargs)
    test = _test_kwargs(family)
    entries: dict[str, tuple[str, Mapping[str, Any]]] = {
        "train": (main, train),
        "test": (main, train if test is None else dict(test)),
    }
    if family.ood_id is not None:
        entries["ood"] = (family.ood_id, train)
    if "validation" in family.eval_splits:
        entries["validation"] = (main, dict(family.eval_splits["validation"][1]))
    return {
        name: Split(name, target, kwargs, tuple(range(SEED_BLOCKS[name], SEED_BLOCKS[name] + n_tasks)))
        for name, (target, kwargs) in entries.items()
    }


def get_split(env_id: str, split: str | Split, n_tasks: int | None = None) -> Split:
    """``split`` itself, or the standard split of that name (first ``n_tasks`` tasks)."""
    if isinstance(split, Split):
        return split if n_tasks is None else _first(split, n_tasks)
    available = splits(env_id, n_tasks or DEFAULT_TASKS)
    if split not in available:
        raise ValueError(f"split must be one of {sorted(available)} for {env_id}; received {split!r}")
    return available[split]


def _first(split: Split, n_tasks: int) -> Split:
    if not 1 <= n_tasks <= len(split.seeds):
        raise ValueError(
            f"n_tasks must be in [1, {len(split.seeds)}] for split {split.name!r}; got {n_tasks}"
        )
    return Split(split.name, split.env_id, split.env_kwargs, split.seeds[:n_tasks])


def _actor(policy: Policy, deterministic: bool) -> Callable[[Any], np.ndarray]:
    predict = getattr(policy, "predict", None)
    if callable(predict):
        return lambda obs: predict(obs, deterministic=deterministic)[0]
    if callable(policy):
        return policy
    raise TypeError(
        "policy must have predict(obs, deterministic=...) (a Stable-Baselines3 model) or be a callable "
        f"from a batch of observations to a batch of actions; received {type(policy).__name__}"
    )


def _stack(observations: Sequence[Any]) -> Any:
    if isinstance(observations[0], dict):
        return {key: np.stack([o[key] for o in observations]) for key in observations[0]}
    return np.stack(observations)


def evaluate(
    policy: Policy,
    env_id: str,
    split: str | Split = "test",
    *,
    wrap: Wrap | None = None,
    n_tasks: int | None = None,
    episodes_per_task: int = 1,
    deterministic: bool = True,
    env_kwargs: Mapping[str, Any] | None = None,
    n_parallel: int = 16,
) -> Evaluation:
    """Runs ``policy`` once on every task of ``split`` (the same tasks for every policy).

    Args:
        policy: a Stable-Baselines3 model (``predict`` is called with ``deterministic``) or a callable
            from a batch of observations (leading dim: envs) to a batch of actions.
        env_id: the id whose family gives the splits (see :func:`splits`).
        split: ``"train"``, ``"test"``, ``"ood"`` or a :class:`Split`.
        wrap: the wrapper stack, ``env -> wrapped env`` (e.g. ``lambda env: with_context(env, "fe")``);
            the policy sees what it returns. None: the bare env.
        n_tasks: the first ``n_tasks`` tasks of the split (default: all of a standard split's 50).
        episodes_per_task: episodes on each task, averaged; episode j > 0 of a task is reset with its
            seed plus ``j * 100_003`` and the task set exactly through the env's reset option, so it
            meets the same task from another start state.
        deterministic: passed to ``predict`` (ignored for a callable).
        env_kwargs: further ``gym.make`` arguments (e.g. ``n_example_points``, ``obs_type``); the
            split's own arguments win where both name a key.
        n_parallel: envs stepped together, so the policy acts on batches.

    Returns:
        An :class:`Evaluation` with one entry per task, in the split's order.

    Raises:
        ValueError: for an unknown split, a bad ``n_tasks`` or ``episodes_per_task``.
        TypeError: for a policy that is neither.
    """
    import gymnasium as gym

    import fe_envs  # noqa: F401  (registers the ids)

    chosen = get_split(env_id, split, n_tasks)
    if not isinstance(episodes_per_task, int) or episodes_per_task < 1:
        raise ValueError(f"episodes_per_task must be a positive integer; received {episodes_per_task!r}")
    act = _actor(policy, deterministic)
    kwargs = {**(env_kwargs or {}), **chosen.env_kwargs}
    jobs = [(t, e) for t in range(len(chosen.seeds)) for e in range(episodes_per_task)]
    returns = np.zeros((len(chosen.seeds), episodes_per_task))
    lengths = np.zeros_like(returns)
    success = np.full_like(returns, np.nan)
    tasks: list[np.ndarray | None] = [None] * len(chosen.seeds)

    envs = [gym.make(chosen.env_id, **kwargs) for _ in range(min(n_parallel, len(jobs)))]
    envs = [wrap(env) if wrap is not None else env for env in envs]
    running: list[tuple[int, int] | None] = [None] * len(envs)
    observations: list[Any] = [None] * len(envs)
    next_job = 0

    def start(slot: int) -> None:
        nonlocal next_job
        if next_job == len(jobs):
            running[slot] = None
            return
        task, episode = jobs[next_job]
        next_job += 1
        seed = chosen.seeds[task]
        if episode == 0:
            obs, info = envs[slot].reset(seed=seed)
            tasks[task] = np.asarray(info["task"], np.float32)
        else:
            options = _same_task(chosen.env_id, tasks[task])
            obs, info = envs[slot].reset(seed=seed + episode * 100_003, options=options)
        running[slot], observations[slot] = (task, episode), obs

    try:
        for slot in range(len(envs)):
            start(slot)
        while any(job is not None for job in running):
            live = [slot for slot, job in enumerate(running) if job is not None]
            actions = np.asarray(act(_stack([observations[s] for s in live])))
            for action, slot in zip(actions, live, strict=True):
                task, episode = running[slot]
                obs, reward, terminated, truncated, info = envs[slot].step(action)
                returns[task, episode] += float(reward)
                lengths[task, episode] += 1
                observations[slot] = obs
                if terminated or truncated:
                    if "is_success" in info:
                        success[task, episode] = float(info["is_success"])
                    start(slot)
    finally:
        for env in envs:
            env.close()

    has_success = not np.isnan(success).any()
    return Evaluation(
        split=chosen,
        returns=returns.mean(axis=1),
        lengths=lengths.mean(axis=1),
        tasks=np.stack(tasks),
        success=success.mean(axis=1) if has_success else None,
    )


def _same_task(env_id: str, task: np.ndarray) -> dict[str, Any]:
    """The reset option that sets ``task`` (``info["task"]`` of an earlier episode) exactly."""
    name = family_of(env_id).name
    if name in ("half_cheetah_hip", "pendulum_hip"):
        return {"hidden_params": task.astype(np.float64)}
    if name.startswith("tag_po"):
        return {"adversary": int(np.argmax(task))}
    if name == "ms_pacman_goal":
        return {"goal": tuple(float(v) * 170.0 for v in task)}
    raise ValueError(f"no reset option sets a task of family {name!r}")


# --- Statistics over runs x tasks ----------------------------------------------------------------------
#
# The point estimates are rliable's (Agarwal et al., 2021: IQM = 25 % trimmed mean over runs x tasks;
# probability of improvement = the Mann-Whitney U statistic per task, averaged over tasks). Their
# bootstrap is ours, vectorised over replicates: rliable's (through arch) takes about 25 s for one IQM
# interval and 110 s for one probability-of-improvement interval at 2,000 replicates on 3 x 50 scores,
# and cannot pair two variants' tasks. tests/test_evaluation.py checks both against rliable's.


def _scores(scores: Any, what: str) -> np.ndarray:
    array = np.asarray(scores, dtype=np.float64)
    if array.ndim != 2 or 0 in array.shape:
        raise ValueError(f"{what} must be a (runs, tasks) array; received shape {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"{what} holds non-finite values")
    return array


def _resample(scores: np.ndarray, columns: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(reps, runs, tasks): for each replicate, runs drawn with replacement within each chosen task."""
    runs = scores.shape[0]
    reps, tasks = columns.shape
    rows = rng.integers(runs, size=(reps, runs, tasks))
    return scores[rows, columns[:, None, :]]


def _task_columns(tasks: int, reps: int, rng: np.random.Generator, resample: bool) -> np.ndarray:
    if resample:
        return rng.integers(tasks, size=(reps, tasks))
    return np.broadcast_to(np.arange(tasks), (reps, tasks))


def _iqm_of(samples: np.ndarray) -> np.ndarray:
    from scipy.stats import trim_mean

    return trim_mean(samples.reshape(len(samples), -1), 0.25, axis=1)


def _interval(samples: np.ndarray) -> tuple[float, float]:
    low, high = np.percentile(samples, [2.5, 97.5])
    return float(low), float(high)


def iqm(scores: Any, *, reps: int = 2000, seed: int = 0) -> dict[str, float]:
    """IQM of a (runs, tasks) score array with a stratified-bootstrap 95 % interval.

    Each replicate resamples the tasks and, within each task, the runs (rliable's ``task_bootstrap``):
    a split's tasks are a sample of the family's task distribution, not a fixed benchmark, so their
    variation belongs in the interval. Returns ``{"iqm", "low", "high", "median", "min", "max"}``, the
    last three over the runs' mean scores.
    """
    from rliable import metrics

    array = _scores(scores, "scores")
    rng = np.random.default_rng(seed)
    columns = _task_columns(array.shape[1], reps, rng, resample=True)
    low, high = _interval(_iqm_of(_resample(array, columns, rng)))
    runs = array.mean(axis=1)
    return {
        "iqm": float(metrics.aggregate_iqm(array)),
        "low": low,
        "high": high,
        "median": float(np.median(runs)),
        "min": float(runs.min()),
        "max": float(runs.max()),
    }


def _same_tasks(x: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
    a, b = _scores(x, "x"), _scores(y, "y")
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"x and y must cover the same tasks; received {a.shape[1]} and {b.shape[1]} tasks")
    return a, b


def paired_difference(x: Any, y: Any, *, reps: int = 2000, seed: int = 0) -> dict[str, float]:
    """IQM(x) − IQM(y) on the same tasks, with a paired bootstrap 95 % interval.

    ``x`` (runs_x, tasks) and ``y`` (runs_y, tasks) hold the same tasks in the same columns. Each replicate
    draws one set of task indices for both (the pairing: a hard task is hard for both variants) and the
    runs within each task independently for each variant. Also returns ``"fraction_better"``: the share
    of tasks whose mean over runs is higher in x.
    """
    from rliable import metrics

    a, b = _same_tasks(x, y)
    rng = np.random.default_rng(seed)
    columns = _task_columns(a.shape[1], reps, rng, resample=True)
    samples = _iqm_of(_resample(a, columns, rng)) - _iqm_of(_resample(b, columns, rng))
    low, high = _interval(samples)
    return {
        "difference": float(metrics.aggregate_iqm(a) - metrics.aggregate_iqm(b)),
        "low": low,
        "high": high,
        "fraction_better": float((a.mean(axis=0) > b.mean(axis=0)).mean()),
    }


def _improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) per replicate: x (reps, runs_x, tasks), y (reps, runs_y, tasks); ties count a half."""
    greater = (x[:, :, None, :] > y[:, None, :, :]).mean(axis=(1, 2))
    ties = (x[:, :, None, :] == y[:, None, :, :]).mean(axis=(1, 2))
    return (greater + 0.5 * ties).mean(axis=1)


def probability_of_improvement(x: Any, y: Any, *, reps: int = 2000, seed: int = 0) -> dict[str, float]:
    """P(X > Y): the chance a run of x beats a run of y on a task of the split, with its 95 % interval.

    rliable's definition and bootstrap: runs resampled within each task, each variant independently, the
    tasks fixed.
    """
    from rliable import metrics

    a, b = _same_tasks(x, y)
    rng = np.random.default_rng(seed)
    columns = _task_columns(a.shape[1], reps, rng, resample=False)
    low, high = _interval(_improvement(_resample(a, columns, rng), _resample(b, columns, rng)))
    return {"probability": float(metrics.probability_of_improvement(a, b)), "low": low, "high": high}


def performance_profile(scores: Mapping[str, Any], taus: Any) -> dict[str, np.ndarray]:
    """The fraction of runs × tasks scoring above each τ, per variant (rliable's performance profile)."""
    from rliable import library as rly

    data = {name: _scores(value, name) for name, value in scores.items()}
    profiles, _ = rly.create_performance_profile(data, np.asarray(taus, dtype=np.float64), reps=1)
    return {name: np.asarray(profile) for name, profile in profiles.items()}
