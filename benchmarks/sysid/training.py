"""Training in lockstep, held-out evaluation, and the two experiments: the comparison and an ablation."""

from __future__ import annotations

import functools
import os
import random
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from benchmarks import _timing
from benchmarks._sizing import n_parameters
from benchmarks.sysid.cache import RunCache
from benchmarks.sysid.config import (
    ALL_LABELS,
    CLIP,
    PAPER,
    Data,
    Scale,
    evaluation_examples,
    evaluation_order,
    query_start,
)
from benchmarks.sysid.models import Model, build_model
from benchmarks.sysid.rollout import held_out_pool_states, rollout_errors, simulate
from benchmarks.sysid.transfer import add_linear_combinations, transfer_table
from fe_envs.atomic import atomic_path

# Learning curves are also measured at these first steps, where the inner-product FE's plateau sits.
EARLY_STEPS = (1, 2, 5, 10, 15)


@torch.no_grad()
def evaluate(
    model: Model,
    split: str,
    scale: Scale,
    n_functions: int | None = None,
    n_queries: int | None = None,
    n_examples: int | None = None,
) -> float:
    """MSE (y / std units) on the split's functions: examples from a fixed pool, scored on fixed queries.

    ``n_examples`` overrides the model's ``eval_examples`` (the example-count study).
    """
    data = model.data
    y, task = data.y[split][:n_functions], data.task[split][:n_functions]
    ex = evaluation_examples(data, scale, n_examples or model.eval_examples)
    start = query_start(scale)
    q = evaluation_order(data)[start : start + (n_queries or scale.eval_queries)]
    was_training = model.module.training
    model.module.eval()
    total, count = 0.0, 0
    for start in range(0, y.shape[0], scale.eval_chunk):
        yf, tf = y[start : start + scale.eval_chunk], task[start : start + scale.eval_chunk]
        f = yf.shape[0]
        pred = model.predict(data.x[ex].expand(f, -1, -1), yf[:, ex], data.x[q].expand(f, -1, -1), tf)
        total += float((((pred - yf[:, q]) / data.y_std) ** 2).sum())
        count += pred.numel()
    model.module.train(was_training)
    return total / count


def new_state_queries(data: Data, scale: Scale, seed: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    """Queries at states no model trained on: ``x`` (Q, 23) and the test functions' true Δs (F, Q, 17).

    The states are ``held_out_pool_states`` (the shipped pool's states that are not among the dataset's
    inputs, or simulated ones when the dataset drew nearly all of them), with uniformly random actions
    (the training distribution of actions); ``Q = eval_queries``.
    """
    rng = np.random.default_rng(seed)
    pool = held_out_pool_states(data)
    states = pool[rng.choice(len(pool), size=scale.eval_queries, replace=len(pool) < scale.eval_queries)]
    tasks = data.task["test"].cpu().numpy().astype(np.float64)
    actions = rng.uniform(-1.0, 1.0, size=(len(tasks), scale.eval_queries, 1, 6))
    actions[:] = actions[0]  # the same queries for every function
    start = np.broadcast_to(states, (len(tasks), *states.shape))
    delta = simulate(tasks, start, actions)[:, :, 1] - start
    x = np.concatenate([states, actions[0, :, 0]], axis=1)
    as_tensor = functools.partial(torch.as_tensor, dtype=data.x.dtype, device=data.x.device)
    return as_tensor(x), as_tensor(delta)


@torch.no_grad()
def evaluate_new_states(
    model: Model, scale: Scale, queries: tuple[torch.Tensor, torch.Tensor], n_examples: int | None = None
) -> float:
    """As `evaluate` on the test functions (the same examples), scored at ``queries``' new states."""
    data = model.data
    x_new, y_new = queries
    ex = evaluation_examples(data, scale, n_examples or model.eval_examples)
    was_training = model.module.training
    model.module.eval()
    total, count = 0.0, 0
    for start in range(0, y_new.shape[0], scale.eval_chunk):
        yf = data.y["test"][start : start + scale.eval_chunk]
        tf = data.task["test"][start : start + scale.eval_chunk]
        f = yf.shape[0]
        pred = model.predict(data.x[ex].expand(f, -1, -1), yf[:, ex], x_new.expand(f, -1, -1), tf)
        total += float((((pred - y_new[start : start + f]) / data.y_std) ** 2).sum())
        count += pred.numel()
    model.module.train(was_training)
    return total / count


def _step(
    model: Model, x: torch.Tensor, y: torch.Tensor, task: torch.Tensor, n_slots: int, where: str, sync: Any
) -> None:
    """One Adam step of ``model`` on the batch, clipped; ``sync`` waits for a GPU to finish it."""
    loss = model.loss(x, y, task, n_slots)
    if not torch.isfinite(loss):
        raise FloatingPointError(f"{model.name}: loss {float(loss)} at {where}")
    model.optimizer.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters, CLIP)
    model.optimizer.step()
    sync()


# The paper's number of steps: a longer run also records every model's held-out MSE there.
PAPER_STEPS = 1000


def _save_checkpoint(
    path: str,
    step: int,
    models: list[Model],
    generator: torch.Generator,
    order_rng: random.Random,
    record: dict,
) -> None:
    state = {
        "step": step,
        "generator": generator.get_state(),
        "order_rng": order_rng.getstate(),
        "record": record,
        "models": {
            m.name: {
                "module": m.module.state_dict(),
                "optimizer": m.optimizer.state_dict(),
                "generator": m.generator.get_state(),
            }
            for m in models
        },
    }
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    with atomic_path(path, suffix=".pt") as tmp:
        torch.save(state, tmp)


def _load_checkpoint(
    path: str, models: list[Model], generator: torch.Generator, order_rng: random.Random
) -> dict[str, Any]:
    """Restores the models, their optimisers and every random stream; returns the checkpoint's dict."""
    state = torch.load(path, map_location="cpu", weights_only=False)
    if sorted(state["models"]) != sorted(m.name for m in models):
        raise ValueError(f"checkpoint {path} holds models {sorted(state['models'])}, not these")
    for m in models:
        saved = state["models"][m.name]
        m.module.load_state_dict(saved["module"])
        m.optimizer.load_state_dict(saved["optimizer"])
        m.generator.set_state(saved["generator"])
    generator.set_state(state["generator"])
    order_rng.setstate(state["order_rng"])
    return state


def train_lockstep(
    models: list[Model],
    scale: Scale,
    n_steps: int,
    seed: int,
    curves: bool,
    log: str,
    checkpoint: str | None = None,
    partial: bool = False,
    snapshot: Callable[[Model], Any] | None = None,
) -> dict[str, dict[str, Any]]:
    """Trains every model on the same batches, one step each in a shuffled order, timing each step.

    A run longer than the paper's ``PAPER_STEPS`` records ``snapshot(model)`` of every model there.
    With ``checkpoint`` the run saves itself there every ``scale.checkpoint_every`` steps and resumes
    from it (the same batches, orders and models as an uninterrupted run). ``partial`` takes the
    checkpoint's models as they are, without training further. With ``scale.stop_when_converged`` the
    run ends at the first curve step past a third of ``n_steps`` where every model's curve has converged.
    """
    data = models[0].data
    device = data.x.device
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    n_slots = max(m.n_examples for m in models)
    n_points = n_slots + max(m.n_queries for m in models)
    generator = torch.Generator().manual_seed(seed)
    order_rng = random.Random(seed)
    record = {m.name: {"wall": [], "cpu": [], "steps": [], "test": [], "ood": []} for m in models}
    first, last = 1, n_steps
    if checkpoint is not None and os.path.exists(checkpoint):
        state = _load_checkpoint(checkpoint, models, generator, order_rng)
        record, first = state["record"], state["step"] + 1
        print(f"  {log}: resumed from {checkpoint} after step {state['step']}", flush=True)
        if partial:
            last = state["step"]
            for r in record.values():
                r["partial"] = True
    elif partial:
        raise FileNotFoundError(f"no checkpoint {checkpoint} to take partial results from")
    n_train = data.y["train"].shape[0]
    for step in range(first, last + 1):
        functions = torch.randperm(n_train, generator=generator)[: scale.functions_per_step].to(device)
        points = torch.randperm(data.x.shape[0], generator=generator)[:n_points].to(device)
        x = data.x[points].expand(len(functions), -1, -1)
        y, task = data.y["train"][functions][:, points], data.task["train"][functions]
        order = list(models)
        order_rng.shuffle(order)
        for model in order:
            sync()
            where = f"step {step} (seed {seed})"
            wall, cpu = _timing.clocks(functools.partial(_step, model, x, y, task, n_slots, where, sync))
            record[model.name]["wall"].append(wall)
            record[model.name]["cpu"].append(cpu)
        if snapshot is not None and step == PAPER_STEPS and n_steps > PAPER_STEPS:
            for model in models:
                record[model.name][f"at_{PAPER_STEPS}_steps"] = snapshot(model)
        done = False
        if curves and (step % scale.eval_every == 0 or step == n_steps or step in EARLY_STEPS):
            for model in models:
                r = record[model.name]
                r["steps"].append(step)
                for split in ("test", "ood"):
                    r[split].append(evaluate(model, split, scale, scale.curve_functions, scale.curve_queries))
            print(
                f"  {log} step {step}: "
                + ", ".join(f"{m.name} {record[m.name]['test'][-1]:.3f}" for m in models),
                flush=True,
            )
            done = (
                scale.stop_when_converged
                and step >= n_steps / 3
                and all(converged(r["steps"], [r["test"]])["converged"] for r in record.values())
            )
        if checkpoint is not None and scale.checkpoint_every and (step % scale.checkpoint_every == 0 or done):
            _save_checkpoint(checkpoint, step, models, generator, order_rng, record)
        if done:
            print(f"  {log}: every model converged by step {step}", flush=True)
            break
    for model in models:
        model.module.eval()
        if model.kind == "fe":
            model.module.trained_method = model.module.method
    return record


def paired_ratio(times: list[float], reference: list[float]) -> float:
    return float(np.median(np.asarray(times) / np.asarray(reference)))


# A learning curve counts as converged when its last fifth improved the median MSE by under this fraction.
CONVERGED_GAIN = 0.05


def converged(steps: list[int], curves: list[list[float]]) -> dict[str, Any]:
    """Whether the median curve (over seeds) has flattened: its relative gain over the last fifth of steps."""
    median = np.median(np.asarray(curves), axis=0)
    # The last curve point at or before 80 % of the run (not after it: a sparse curve is not flattered).
    start = median[max(0, int(np.searchsorted(steps, 0.8 * steps[-1], side="right")) - 1)]
    gain = float((start - median[-1]) / start)
    return {"last_fifth_gain": gain, "converged": bool(gain < CONVERGED_GAIN)}


# The plateau of the inner-product FE: how many steps the median held-out curve takes to reach this MSE.
PLATEAU_MSE = 0.5


def steps_to(steps: list[int], curves: list[list[float]], level: float = PLATEAU_MSE) -> int | None:
    """The first curve step at which the median held-out MSE over seeds is at most ``level`` (None: never)."""
    median = np.median(np.asarray(curves), axis=0)
    below = np.flatnonzero(median <= level)
    return int(steps[below[0]]) if len(below) else None


# -- the two experiments ---------------------------------------------------------------------------------


def _finish(model: Model, record: dict[str, Any], scale: Scale) -> None:
    """Adds the final held-out MSE (and an FE's orthonormality gap) to a freshly trained model's record."""
    record["final"] = {split: evaluate(model, split, scale) for split in ("test", "ood")}
    if model.kind == "fe":
        # The Gram matrix's distance from I under the training inputs: 0 makes inner product = least squares.
        record["orthonormality_gap"] = model.module.orthonormality_gap(model.data.x[: scale.eval_examples])


def train_seed(
    data: Data,
    scale: Scale,
    seed: int,
    device: str,
    n_steps: int,
    names: list[str],
    cache: RunCache,
    partial: bool = False,
    snapshot: Callable[[Model], Any] | None = None,
) -> tuple[list[Model], dict[str, dict[str, Any]]]:
    """The models of one seed, trained (in lockstep) or loaded from ``cache``, and their records.

    The models still to train resume from, and checkpoint into, the cache's checkpoint of this seed's
    lockstep run; ``partial`` takes them from that checkpoint as they are (nothing is cached).
    """
    models = [build_model(name, data, scale, seed, device) for name in names]
    records: dict[str, dict[str, Any]] = {}
    for model in models:
        record = cache.load(model.name, seed, n_steps, model.module)
        if record is not None:
            model.module.eval()
            if model.kind == "fe":
                model.module.trained_method = model.module.method
            records[model.name] = record
            print(f"  seed {seed}: {model.name} loaded from the cache", flush=True)
    todo = [m for m in models if m.name not in records]
    if todo:
        checkpoint = cache.checkpoint_path([m.name for m in todo], seed, n_steps)
        trained = train_lockstep(
            todo,
            scale,
            n_steps,
            seed,
            curves=True,
            log=f"seed {seed}",
            checkpoint=checkpoint,
            partial=partial,
            snapshot=snapshot,
        )
        for model in todo:
            _finish(model, trained[model.name], scale)
            records[model.name] = trained[model.name]
            if not partial:
                cache.save(model.name, seed, n_steps, model.module, trained[model.name])
        if not partial and checkpoint is not None and os.path.exists(checkpoint):
            os.remove(checkpoint)  # every model it held is cached now
    return models, records


def run_main(
    data: Data,
    scale: Scale,
    seeds: list[int],
    device: str,
    n_steps: int,
    names: list[str],
    cache: RunCache,
    example_counts: list[int] | None = None,
    partial: bool = False,
) -> dict[str, Any]:
    """The comparison: every model in ``names`` (the MLP first, the reference of the time ratios).

    Models found in ``cache`` are loaded instead of trained; their step times were then measured in an
    earlier lockstep run (paired with that run's MLP steps only if it trained the MLP too).
    ``example_counts`` adds every FE's held-out MSE with each number of evaluation examples
    (``evaluation_examples``); ``partial`` takes unfinished runs from their checkpoints.
    """
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in names}
    queries = new_state_queries(data, scale)

    def snapshot(model: Model) -> dict[str, dict[str, float]]:
        return model_scores(model, scale, queries, example_counts or [])

    parameters: dict[str, int] = {}
    configs: dict[str, dict[str, Any]] = {}
    trained: list[list[Model]] = []
    for seed in seeds:
        models, records = train_seed(data, scale, seed, device, n_steps, names, cache, partial, snapshot)
        trained.append(models)
        parameters = {m.name: n_parameters(m.module) for m in models}
        configs = {m.name: m.config for m in models}
        for model in models:
            r = records[model.name]
            r["ratio_wall"] = paired_ratio(r["wall"], records["mlp"]["wall"])
            r["ratio_cpu"] = paired_ratio(r["cpu"], records["mlp"]["cpu"])
            r["new_states"] = evaluate_new_states(model, scale, queries)
            runs[model.name].append(r)
        print(
            f"seed {seed} final test MSE: "
            + ", ".join(f"{n} {runs[n][-1]['final']['test']:.4f}" for n in names),
            flush=True,
        )
    models_out: dict[str, Any] = {}
    for name, seed_runs in runs.items():
        # A run that stopped once converged may have fewer curve points than another seed's: the common part.
        n_curve = min(len(r["steps"]) for r in seed_runs)
        curve_steps = seed_runs[0]["steps"][:n_curve]
        curve_test = [r["test"][:n_curve] for r in seed_runs]
        test = [r["final"]["test"] for r in seed_runs]
        ood = [r["final"]["ood"] for r in seed_runs]
        new = [r["new_states"] for r in seed_runs]
        models_out[name] = {
            "label": ALL_LABELS[name],
            "parameters": parameters[name],
            "config": configs[name],
            "test_mse": test,
            "ood_mse": ood,
            "test_mse_summary": _timing.summary(test),
            "ood_mse_summary": _timing.summary(ood),
            "test_mse_new_states": new,
            "test_mse_new_states_summary": _timing.summary(new),
            "seconds_per_step": [float(np.median(r["wall"])) for r in seed_runs],
            "cpu_seconds_per_step": [float(np.median(r["cpu"])) for r in seed_runs],
            "time_ratio_to_mlp": _timing.summary([r["ratio_wall"] for r in seed_runs]),
            "cpu_time_ratio_to_mlp": _timing.summary([r["ratio_cpu"] for r in seed_runs]),
            "curve": {
                "steps": curve_steps,
                "test_mse": curve_test,
                "ood_mse": [r["ood"][:n_curve] for r in seed_runs],
            },
            "steps_trained": [len(r["wall"]) for r in seed_runs],
            "partial": any(r.get("partial", False) for r in seed_runs),
            "converged": converged(curve_steps, curve_test),
            f"steps_to_mse_{PLATEAU_MSE}": steps_to(curve_steps, curve_test),
        }
        at_paper = [r[f"at_{PAPER_STEPS}_steps"] for r in seed_runs if f"at_{PAPER_STEPS}_steps" in r]
        if at_paper:
            models_out[name][f"at_{PAPER_STEPS}_steps"] = summarise_scores(at_paper)
        if "orthonormality_gap" in seed_runs[0]:
            models_out[name]["orthonormality_gap"] = [r["orthonormality_gap"] for r in seed_runs]

    def ratio(name: str, split: str) -> float:
        key = f"{split}_mse_summary"
        return models_out[name][key]["median"] / models_out["transformer"][key]["median"]

    fe_names = [n for n in runs if n.startswith("fe_")]
    ratios: dict[str, Any] = {}
    if "transformer" in runs:
        ratios = {f"{n}_to_transformer": ratio(n, "test") for n in fe_names}
        ratios["ood"] = {f"{n}_to_transformer": ratio(n, "ood") for n in fe_names}
        ratios["new_states"] = {
            f"{n}_to_transformer": models_out[n]["test_mse_new_states_summary"]["median"]
            / models_out["transformer"]["test_mse_new_states_summary"]["median"]
            for n in [*fe_names, "oracle", "mlp"]
            if n in models_out
        }
    examples = examples_study(trained, scale, queries, example_counts) if example_counts else None
    add_linear_combinations(data, data.y["test"].shape[0])
    transfer = transfer_table(trained, runs, evaluate, scale)
    rollout = rollout_errors(trained, data, scale)
    ratios[f"rollout_{scale.rollout_horizon}_to_mlp"] = rollout["error_at_horizon_to_mlp"]
    result = {
        "models": models_out,
        "ratios": ratios,
        "transfer": transfer,
        "rollout": rollout,
        "paper": PAPER,
    }
    return result | ({"evaluation_examples": examples} if examples else {})


def model_scores(
    model: Model, scale: Scale, queries: tuple[torch.Tensor, torch.Tensor], counts: list[int]
) -> dict[str, dict[str, float]]:
    """Held-out MSE (dataset's states, new states, OOD) per number of evaluation examples.

    An FE is scored with each of ``counts`` and its own ``eval_examples``; the other models with their own.
    The same functions, queries and (nested) examples for every model and count.
    """
    own = model.eval_examples
    used = sorted({*counts, own}) if model.kind == "fe" else [own]
    return {
        str(count): {
            "test": evaluate(model, "test", scale, n_examples=count or None),
            "new_states": evaluate_new_states(model, scale, queries, n_examples=count or None),
            "ood": evaluate(model, "ood", scale, n_examples=count or None),
        }
        for count in used
    }


def summarise_scores(per_seed: list[dict[str, dict[str, float]]]) -> dict[str, Any]:
    """``model_scores`` of every seed: per count and split, the values over seeds and their summary."""
    out: dict[str, Any] = {}
    for count in per_seed[0]:
        out[count] = {}
        for split in ("test", "new_states", "ood"):
            values = [scores[count][split] for scores in per_seed]
            out[count][split] = values
            out[count][f"{split}_summary"] = _timing.summary(values)
    return out


def examples_study(
    trained: list[list[Model]],
    scale: Scale,
    queries: tuple[torch.Tensor, torch.Tensor],
    counts: list[int],
) -> dict[str, Any]:
    """Every model's ``model_scores`` after training, over seeds.

    The part of an FE's error that comes from the Monte Carlo inner product at evaluation shrinks with
    the count of examples, the part that its training left does not.
    """
    per_model: dict[str, list[dict[str, dict[str, float]]]] = {}
    for models in trained:
        for model in models:
            per_model.setdefault(model.name, []).append(model_scores(model, scale, queries, counts))
    return {
        "counts": counts,
        "models": {
            name: {"label": ALL_LABELS[name], **summarise_scores(scores)}
            for name, scores in per_model.items()
        },
    }


# The models each ablation trains. The paper ablated its FE (inner product) and FE + MLP after half its
# steps; at CPU scale the inner product has 3x least squares' error by then (the main run's curves), so
# both ablations train the least-squares FE and FE + MLP, the FEs that work here.
ABLATIONS = {"basis": ("fe_least_squares", "fe_mlp"), "examples": ("fe_least_squares", "fe_mlp")}


def run_ablation(
    axis: str, data: Data, scale: Scale, seeds: list[int], device: str, n_steps: int
) -> dict[str, Any]:
    """Held-out MSE after ``n_steps`` against k or against example points; the transformer as reference."""
    names = ABLATIONS[axis]
    values = scale.ablation_basis if axis == "basis" else scale.ablation_examples
    mse: dict[str, list[list[float]]] = {name: [[] for _ in values] for name in names}
    transformer: list[float] = []
    configs: dict[str, list[dict[str, Any]]] = {}
    for seed in seeds:
        models, where = [], []
        for name in names:
            for i, value in enumerate(values):
                kwargs = {"n_basis": value} if axis == "basis" else {"n_examples": value}
                model = build_model(name, data, scale, seed, device, **kwargs)
                model.name = f"{name}@{value}"
                models.append(model)
                where.append((name, i))
        models.append(build_model("transformer", data, scale, seed, device))
        configs = {
            name: [m.config for m, (n, _) in zip(models[:-1], where, strict=True) if n == name]
            for name in names
        }
        train_lockstep(models, scale, n_steps, seed, curves=False, log=axis)
        for model, (name, i) in zip(models[:-1], where, strict=True):
            mse[name][i].append(evaluate(model, "test", scale))
        transformer.append(evaluate(models[-1], "test", scale))
        print(
            f"ablation {axis} seed {seed}: "
            + ", ".join(f"{m.name} {mse[n][i][-1]:.4f}" for m, (n, i) in zip(models[:-1], where, strict=True))
            + f", transformer {transformer[-1]:.4f}",
            flush=True,
        )
    return {
        "axis": axis,
        "values": list(values),
        "models": {
            name: {
                "label": ALL_LABELS[name],
                "configs": configs[name],
                "test_mse": mse[name],
                "summary": [_timing.summary(v) for v in mse[name]],
            }
            for name in names
        },
        "transformer": {
            "test_mse": transformer,
            "summary": _timing.summary(transformer),
            "examples": scale.tf_examples,
            "config": models[-1].config,
        },
    }
