"""Function-encoder speed: training steps against an MLP, coefficients, and the authors' library.

Usage:
    python benchmarks/encoder_speed.py [--quick] [--out benchmarks/results/encoder_speed.json]
                                       [--threads 1] [--authors-lib /tmp/fe_lib_020]

The machine is shared and noisy, so everything compared is measured in one run, interleaved: each
repetition runs every candidate once, in a freshly shuffled order. Figures are medians; a ratio is the
median of the per-repetition ratios. Shape letters: f functions, d points, n input dim, m output dim,
k basis functions.

1. ``training_step``: one gradient step (loss, backward, clip, Adam) of our FunctionEncoder against a
   plain MLP (``fe_envs.encoder.baselines.MLPRegressor``, same loss) on the same f × d points, at
   Half-Cheetah sizes (n = 23, m = 17, k = 100, per-output layout) scaled for a CPU: FE (inner
   product), FE (least squares), FE + MLP (residual, inner product as in the paper) and an MLP with
   about the FE's parameter count (the paper's comparison: FE 700×4 vs MLP 1000×4), each ÷ the MLP of
   the same trunk. Goal: FE ≤ 1.10× MLP. ``macs_per_point`` is the forward multiply-adds of each
   network, to tell what the basis output layer (m·k wide against the MLP's m) costs by construction.
2. ``coefficients``: ``compute_coefficients`` (no gradients) from 1,000 and 10,000 example points,
   both methods, both layouts.
3. ``authors_library``: held-out MSE and seconds per training step of our encoder and of the authors'
   ``FunctionEncoder`` 0.2.0 (PyPI), on identical quadratic data, at that library's defaults. Install
   it apart from this environment (it pins numpy <= 1.26.4):
       pip install --no-deps --target /tmp/fe_lib_020 FunctionEncoder==0.2.0
   It is found through ``--authors-lib`` or ``$FE_AUTHORS_LIB`` (default /tmp/fe_lib_020); without it
   this part records ``{"skipped": reason}``.

JSON keys:
    meta: date, python, platform, cpu, cpu_count, numpy, torch, torch_threads, torch_interop_threads,
        load_average_start, load_average_end, quick, command, wall_s
    training_step: list of {name, n, m, k, hidden_size, n_layers, layout, f, d, n_examples,
        n_queries, mlp_param_matched_hidden, repeats, parameters{variant}, macs_per_point{variant},
        seconds{variant}, cpu_seconds{variant}, ratio_to_mlp{variant}, cpu_ratio_to_mlp{variant}}
        with variants mlp, fe_inner_product, fe_least_squares, fe_residual, mlp_param_matched
        (seconds are wall time, cpu_ the process's CPU time: steadier on a shared machine)
    coefficients: {n, m, k, hidden_size, n_layers, repeats, results: list of {layout, method,
        n_points, seconds, cpu_seconds}}
    authors_library: {skipped} or {library, config, identical_initial_weights, seeds: list of {seed,
        ours_mse, ours_balanced_mse, theirs_mse, the same as *_relative_mse (÷ the test outputs'
        variance), ours_seconds_per_step, theirs_seconds_per_step, step_time_ratio, their cpu_*
        counterparts, curve: list of {step, ours_mse, ours_balanced_mse, theirs_mse}}, median{every
        number of a seed}}. "balanced" is our encoder with the penalty weight divided by σ_y², the
        library's balance of basis-norm penalty against fit (it fits raw y, we fit y/σ_y).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import math
import os
import random
import sys
import time
import types
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _timing  # noqa: E402

from fe_envs.encoder import FunctionEncoder  # noqa: E402
from fe_envs.encoder.baselines import MLPRegressor  # noqa: E402
from fe_envs.encoder.families import quadratics  # noqa: E402
from fe_envs.encoder.training import step_loss  # noqa: E402

DEFAULT_OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "encoder_speed.json")
DEFAULT_AUTHORS_LIB = "/tmp/fe_lib_020"
CLIP = 1.0
LR = 1e-3


def interleaved(
    tasks: dict[str, Callable[[], object]], repeats: int, seed: int = 0
) -> dict[str, dict[str, list[float]]]:
    """Times every task once per repetition, in a shuffled order; {"wall"|"cpu": {task: seconds}}.

    Wall time is what a user waits; process CPU time is what the task itself costs, and is the
    steadier of the two on a shared machine, where a process is preempted at random. The order is
    shuffled so that no task always follows the same neighbour (and inherits its cold caches).
    """
    for task in tasks.values():  # warm-up: allocator pools, Adam state, lazily built kernels
        task()
    times: dict[str, dict[str, list[float]]] = {"wall": {n: [] for n in tasks}, "cpu": {n: [] for n in tasks}}
    order = list(tasks)
    rng = random.Random(seed)
    for _ in range(repeats):
        rng.shuffle(order)
        for name in order:
            wall, cpu = time.perf_counter(), time.process_time()
            tasks[name]()
            times["cpu"][name].append(time.process_time() - cpu)
            times["wall"][name].append(time.perf_counter() - wall)
    return times


def median(values: list[float]) -> float:
    return float(np.median(values))


def paired_ratios(times: dict[str, list[float]], reference: str) -> dict[str, float]:
    """Median over repetitions of time(task) / time(reference), each pair measured side by side."""
    return {
        name: median([a / b for a, b in zip(values, times[reference], strict=True)])
        for name, values in times.items()
        if name != reference
    }


def n_parameters(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def macs_per_point(module: torch.nn.Module) -> int:
    """Forward multiply-adds per input point of every linear layer in ``module``."""
    return sum(
        layer.in_features * layer.out_features
        for layer in module.modules()
        if isinstance(layer, torch.nn.Linear)
    )


def matched_width(target_parameters: int, n: int, m: int, n_layers: int) -> int:
    """The hidden width w of an n → w×n_layers → m MLP with about ``target_parameters`` parameters."""
    # (n + 1)w + (n_layers − 1)(w² + w) + (w + 1)m = target, a quadratic in w.
    a, b, c = n_layers - 1, n + 1 + (n_layers - 1) + m, m - target_parameters
    return round((-b + math.sqrt(b * b - 4 * a * c)) / (2 * a))


# -- 1. training step: FE against an MLP ----------------------------------------------------------------


def _adam_step(
    loss_fn: Callable[[], torch.Tensor], parameters: list[torch.nn.Parameter]
) -> Callable[[], None]:
    """One training step as ``fit_batches`` takes it: loss, backward, clip, Adam."""
    optimizer = torch.optim.Adam(parameters, lr=LR)

    def run() -> None:
        loss = loss_fn()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(parameters, CLIP)
        optimizer.step()

    return run


def training_step(
    name: str, *, hidden_size: int, f: int, d: int, repeats: int, matched_hidden: int | None = None
) -> dict[str, Any]:
    """Seconds per training step of each variant on the same f × d points, and each ÷ the MLP's.

    ``matched_hidden`` is the width of the parameter-matched MLP (default: solved for the FE's count).
    """
    n, m, k, n_layers = 23, 17, 100, 4
    n_examples = d // 2
    generator = torch.Generator().manual_seed(0)
    xs = torch.randn(f, d, n, generator=generator)
    ys = torch.randn(f, d, m, generator=generator)

    def encoder(method: str, residual: bool) -> FunctionEncoder:
        model = FunctionEncoder(
            n,
            m,
            k,
            method=method,
            layout="per_output",
            residual=residual,
            hidden_size=hidden_size,
            n_layers=n_layers,
        )
        model.fit_normalization(xs, ys)
        return model.train()

    models: dict[str, torch.nn.Module] = {
        "fe_inner_product": encoder("inner_product", False),
        "fe_least_squares": encoder("least_squares", False),
        "fe_residual": encoder("inner_product", True),
    }
    fe_parameters = n_parameters(models["fe_inner_product"])
    matched_hidden = matched_hidden or matched_width(fe_parameters, n, m, n_layers)
    for variant, width in (("mlp", hidden_size), ("mlp_param_matched", matched_hidden)):
        mlp = MLPRegressor(n, m, hidden_size=width, n_layers=n_layers)
        mlp.x_mean.copy_(xs.reshape(-1, n).mean(0))
        mlp.x_std.copy_(xs.reshape(-1, n).std(0))
        mlp.y_scale.copy_(ys.reshape(-1, m).std(0))
        models[variant] = mlp.train()

    def loss_fn(variant: str) -> Callable[[], torch.Tensor]:
        model = models[variant]
        if isinstance(model, MLPRegressor):
            # MLPRegressor.fit's loss: regression on every point, in scaled output units.
            return lambda: torch.mean((model(xs) / model.y_scale - ys / model.y_scale) ** 2)
        split = torch.Generator().manual_seed(0)
        return lambda: step_loss(model, xs, ys, n_examples, d - n_examples, split)[0]

    tasks = {v: _adam_step(loss_fn(v), list(model.parameters())) for v, model in models.items()}
    times = interleaved(tasks, repeats)
    return {
        "name": name,
        "n": n,
        "m": m,
        "k": k,
        "hidden_size": hidden_size,
        "n_layers": n_layers,
        "layout": "per_output",
        "f": f,
        "d": d,
        "n_examples": n_examples,
        "n_queries": d - n_examples,
        "mlp_param_matched_hidden": matched_hidden,
        "repeats": repeats,
        "parameters": {v: n_parameters(model) for v, model in models.items()},
        "macs_per_point": {v: macs_per_point(model) for v, model in models.items()},
        "seconds": {v: median(t) for v, t in times["wall"].items()},
        "cpu_seconds": {v: median(t) for v, t in times["cpu"].items()},
        "ratio_to_mlp": paired_ratios(times["wall"], "mlp"),
        "cpu_ratio_to_mlp": paired_ratios(times["cpu"], "mlp"),
    }


# -- 2. coefficients ---------------------------------------------------------------------------------


def coefficients(*, hidden_size: int, repeats: int, point_counts: tuple[int, ...]) -> dict[str, Any]:
    """Seconds of ``compute_coefficients`` on one function's (d, n) numpy data, every layout × method × d."""
    n, m, k, n_layers = 23, 17, 100, 4
    rng = np.random.default_rng(0)
    xs = rng.normal(size=(max(point_counts), n)).astype(np.float32)
    ys = rng.normal(size=(max(point_counts), m)).astype(np.float32)
    tasks: dict[str, Callable[[], object]] = {}
    keys: dict[str, tuple[str, str, int]] = {}
    for layout in ("shared", "per_output"):
        torch.manual_seed(0)
        model = FunctionEncoder(n, m, k, layout=layout, hidden_size=hidden_size, n_layers=n_layers).eval()
        for method in ("inner_product", "least_squares"):
            for d in point_counts:
                key = f"{layout}/{method}/{d}"
                keys[key] = (layout, method, d)
                tasks[key] = lambda model=model, method=method, d=d: model.compute_coefficients(
                    xs[:d], ys[:d], method=method
                )
    times = interleaved(tasks, repeats)
    return {
        "n": n,
        "m": m,
        "k": k,
        "hidden_size": hidden_size,
        "n_layers": n_layers,
        "repeats": repeats,
        "results": [
            {
                "layout": layout,
                "method": method,
                "n_points": d,
                "seconds": median(times["wall"][key]),
                "cpu_seconds": median(times["cpu"][key]),
            }
            for key, (layout, method, d) in keys.items()
        ],
    }


# -- 3. the authors' library --------------------------------------------------------------------------


def import_authors_library(path: str) -> tuple[types.ModuleType | None, str]:
    """Imports the authors' ``FunctionEncoder`` package from ``path``, or says why it cannot."""
    if not os.path.isdir(os.path.join(path, "FunctionEncoder")):
        return None, (
            f"the authors' library is not at {path}; install it with "
            f"`pip install --no-deps --target {path} FunctionEncoder==0.2.0`"
        )
    try:
        import torchvision  # noqa: F401
    except ImportError:
        # Its package __init__ imports a CIFAR dataset that imports torchvision, which it does not
        # declare; nothing used here touches it, so an empty stand-in is enough.
        stub = types.ModuleType("torchvision")
        stub.transforms = types.ModuleType("torchvision.transforms")
        stub.transforms.transforms = types.ModuleType("torchvision.transforms.transforms")
        sys.modules.setdefault("torchvision", stub)
        sys.modules.setdefault("torchvision.transforms", stub.transforms)
    # Appended, not prepended: the folder can then shadow nothing already importable.
    if path not in sys.path:
        sys.path.append(path)
    try:
        import FunctionEncoder as authors  # noqa: N813
    except Exception as error:  # any import-time failure means: skip this comparison
        return None, f"importing the authors' library from {path} failed: {type(error).__name__}: {error}"
    if not os.path.abspath(authors.__file__).startswith(os.path.abspath(path) + os.sep):
        return None, f"`import FunctionEncoder` found {authors.__file__}, not the copy in {path}"
    return authors, ""


def _installed_version(path: str) -> str:
    return next(
        (
            d.version
            for d in importlib.metadata.distributions(path=[path])
            if d.metadata["Name"] == "FunctionEncoder"
        ),
        "(version unknown)",
    )


def _authors_dataset(authors: types.ModuleType, xs: torch.Tensor, ys: torch.Tensor, n_examples: int):
    """The library's dataset of fixed functions xs (F, D, 1), ys (F, D, 1): examples first, then queries."""

    class FixedFunctions(authors.BaseDataset):
        def __init__(self) -> None:
            super().__init__(
                input_size=(1,),
                output_size=(1,),
                data_type="deterministic",
                n_examples=n_examples,
                n_queries=xs.shape[1] - n_examples,
                device="cpu",
            )

        def __getitem__(self, i: int):
            return xs[i, :n_examples], ys[i, :n_examples], xs[i, n_examples:], ys[i, n_examples:], {}

        def __len__(self) -> int:
            return xs.shape[0]

    return FixedFunctions()


AUTHORS_DEFAULTS: dict[str, Any] = {
    # The library's defaults: FunctionEncoder(n_basis=100, method="least_squares",
    # regularization_parameter=1.0, Adam lr 1e-3), MLP hidden_size=256 with n_layers=4 counting Linear
    # layers (3 hidden layers: our n_layers=3), compute_representation's lambd=1e-3, clipping at 1;
    # QuadraticDataset: a, b, c uniform in (-3, 3), x in (-10, 10), 100 examples and 1000 queries per
    # function; 10 functions per step as in its QuadraticExample.py.
    "n_basis": 100,
    "hidden_size": 256,
    "hidden_layers": 3,
    "method": "least_squares",
    "regularization": 1e-3,
    "norm_penalty": 1.0,
    "lr": LR,
    "clip_grad_norm": CLIP,
    "functions_per_step": 10,
    "n_examples": 100,
    "n_queries": 1000,
    "coefficient_range": (-3.0, 3.0),
    "x_range": (-10.0, 10.0),
}


def _chunks(
    xs: torch.Tensor,
    ys: torch.Tensor,
    chunk: int,
    clock: dict[str, float],
    after_chunk: Callable[[int, int], None],
):
    """Batches xs[s], ys[s] for ``fit_batches``, calling ``after_chunk(start, stop)`` after each chunk.

    ``fit_batches`` pulls the batches, so the time from yielding a chunk's first batch to being asked
    for the one after its last is its training time; ``after_chunk`` runs outside that clock.
    """
    for start in range(0, xs.shape[0], chunk):
        stop = min(start + chunk, xs.shape[0])
        wall, cpu = time.perf_counter(), time.process_time()
        for step in range(start, stop):
            yield xs[step], ys[step]
        clock["wall"] += time.perf_counter() - wall
        clock["cpu"] += time.process_time() - cpu
        after_chunk(start, stop)


@torch.no_grad()
def _mse(model: Any, test: tuple[torch.Tensor, torch.Tensor], n_examples: int, batch: int) -> float:
    """Held-out MSE of either library: coefficients from each function's examples, error on the rest.

    In batches of functions, since the library's inner product materialises an (f, d, k, k) tensor.
    """
    errors = []
    for i in range(0, test[0].shape[0], batch):
        x, y = test[0][i : i + batch], test[1][i : i + batch]
        prediction = model.predict_from_examples(x[:, :n_examples], y[:, :n_examples], x[:, n_examples:])
        errors.append((prediction - y[:, n_examples:]) ** 2)
    return float(torch.cat(errors).mean())


def _one_seed(
    authors: types.ModuleType,
    seed: int,
    steps: int,
    chunk: int,
    test: tuple[torch.Tensor, torch.Tensor],
    checkpoints: set[int],
) -> dict[str, Any]:
    """Trains ours and theirs side by side on one seed's data, then ours with the library's balance."""
    c = AUTHORS_DEFAULTS
    f, n_ex, n_q = c["functions_per_step"], c["n_examples"], c["n_queries"]
    xs, ys, _ = quadratics(
        steps * f, n_ex + n_q, seed=seed, coefficient_range=c["coefficient_range"], x_range=c["x_range"]
    )
    xs_t = torch.from_numpy(xs).reshape(steps, f, -1, 1)
    ys_t = torch.from_numpy(ys).reshape(steps, f, -1, 1)

    def ours(gram_penalty: float) -> FunctionEncoder:
        torch.manual_seed(seed)
        model = FunctionEncoder(
            1,
            1,
            c["n_basis"],
            method=c["method"],
            layout="shared",
            hidden_size=c["hidden_size"],
            n_layers=c["hidden_layers"],
            regularization=c["regularization"],
            gram_penalty=gram_penalty,
        )
        model.fit_normalization(xs, ys)
        return model

    nominal = ours(c["norm_penalty"])
    # We fit in units of y/σ_y, the library in y's own units, so the same penalty weight counts σ_y²
    # times more against the fit here. This encoder keeps the library's balance: weight / σ_y².
    balanced = ours(c["norm_penalty"] / float(nominal.y_scale) ** 2)
    torch.manual_seed(seed)
    theirs = authors.FunctionEncoder(
        input_size=(1,),
        output_size=(1,),
        data_type="deterministic",
        n_basis=c["n_basis"],
        method=c["method"],
        regularization_parameter=c["norm_penalty"],
        optimizer_kwargs={"lr": c["lr"]},
    )
    # Both networks are 1 → 256 → 256 → 256 → 100 nn.Linear stacks built in the same order, so one
    # seed gives both the same initial weights: training is the only difference.
    identical = all(
        torch.equal(a, b)
        for a, b in zip(nominal.basis_net.parameters(), theirs.basis_functions.parameters(), strict=True)
    )
    ours_clock, theirs_clock = {"wall": 0.0, "cpu": 0.0}, {"wall": 0.0, "cpu": 0.0}
    curve: list[dict[str, Any]] = []

    def theirs_then_evaluate(start: int, stop: int) -> None:
        # The same chunk for the library right after ours, so both see the same machine load.
        dataset = _authors_dataset(
            authors, xs_t[start:stop].flatten(0, 1), ys_t[start:stop].flatten(0, 1), n_ex
        )
        wall, cpu = time.perf_counter(), time.process_time()
        theirs.train_model(
            torch.utils.data.DataLoader(dataset, batch_size=f, shuffle=False),
            grad_steps=stop - start,
            progress_bar=False,
        )
        theirs_clock["wall"] += time.perf_counter() - wall
        theirs_clock["cpu"] += time.process_time() - cpu
        if stop in checkpoints:
            curve.append(
                {
                    "step": stop,
                    "ours_mse": _mse(nominal, test, n_ex, f),
                    "theirs_mse": _mse(theirs, test, n_ex, f),
                }
            )

    def evaluate_balanced(start: int, stop: int) -> None:
        if stop in checkpoints:
            next(point for point in curve if point["step"] == stop)["ours_balanced_mse"] = _mse(
                balanced, test, n_ex, f
            )

    fit = {
        "lr": c["lr"],
        "clip_grad_norm": c["clip_grad_norm"],
        "n_examples": n_ex,
        "n_queries": n_q,
        "seed": seed,
    }
    nominal.fit_batches(_chunks(xs_t, ys_t, chunk, ours_clock, theirs_then_evaluate), progress=False, **fit)
    balanced.fit_batches(
        _chunks(xs_t, ys_t, chunk, {"wall": 0.0, "cpu": 0.0}, evaluate_balanced), progress=False, **fit
    )
    variance = float(test[1][:, n_ex:].var())
    final = curve[-1]
    return {
        "seed": seed,
        "identical_initial_weights": identical,
        "ours_mse": final["ours_mse"],
        "theirs_mse": final["theirs_mse"],
        "ours_balanced_mse": final["ours_balanced_mse"],
        "ours_relative_mse": final["ours_mse"] / variance,
        "theirs_relative_mse": final["theirs_mse"] / variance,
        "ours_balanced_relative_mse": final["ours_balanced_mse"] / variance,
        "ours_seconds_per_step": ours_clock["wall"] / steps,
        "theirs_seconds_per_step": theirs_clock["wall"] / steps,
        "step_time_ratio": ours_clock["wall"] / theirs_clock["wall"],
        "ours_cpu_seconds_per_step": ours_clock["cpu"] / steps,
        "theirs_cpu_seconds_per_step": theirs_clock["cpu"] / steps,
        "cpu_step_time_ratio": ours_clock["cpu"] / theirs_clock["cpu"],
        "curve": curve,
    }


def authors_library(
    *, path: str, steps: int, seeds: tuple[int, ...], chunk: int, test_functions: int
) -> dict[str, Any]:
    """Our encoder against the authors' library on identical quadratics; {"skipped": why} without it."""
    authors, reason = import_authors_library(path)
    if authors is None:
        print(f"authors' library comparison skipped: {reason}")
        return {"skipped": reason}
    c = AUTHORS_DEFAULTS
    n_points = c["n_examples"] + c["n_queries"]
    test_x, test_y, _ = quadratics(
        test_functions, n_points, seed=10_000, coefficient_range=c["coefficient_range"], x_range=c["x_range"]
    )
    test = (torch.from_numpy(test_x), torch.from_numpy(test_y))
    # Held-out MSE after a doubling number of steps; the last is the result.
    checkpoints = {steps}
    while (point := min(checkpoints) // 2) >= chunk:
        checkpoints.add(point - point % chunk)
    rows = [_one_seed(authors, seed, steps, chunk, test, checkpoints) for seed in seeds]
    numbers = [key for key, value in rows[0].items() if isinstance(value, float)]
    return {
        "library": f"FunctionEncoder {_installed_version(path)} from {path}",
        "config": dict(c, steps=steps, chunk=chunk, test_functions=test_functions),
        "identical_initial_weights": all(row.pop("identical_initial_weights") for row in rows),
        "seeds": rows,
        "median": {key: median([row[key] for row in rows]) for key in numbers},
    }


# -- the run -------------------------------------------------------------------------------------------


def summary(result: dict[str, Any]) -> str:
    """The result as a few readable tables."""
    meta = result["meta"]
    lines = [f"torch {meta.get('torch')}, {meta['torch_threads']} thread(s), {meta.get('cpu')}"]
    for config in result["training_step"]:
        lines += [
            f"\ntraining step, {config['name']}: n={config['n']} m={config['m']} k={config['k']} "
            f"{config['hidden_size']}x{config['n_layers']} {config['layout']}, {config['f']} functions x "
            f"{config['d']} points ({config['n_examples']} examples), {config['repeats']} repeats",
            "  variant             wall ms   ÷ MLP    CPU ms   ÷ MLP   parameters   forward MACs ÷ MLP",
        ]
        macs, ratio, cpu_ratio = config["macs_per_point"], config["ratio_to_mlp"], config["cpu_ratio_to_mlp"]
        for variant, seconds in config["seconds"].items():
            lines.append(
                f"  {variant:18s} {seconds * 1e3:8.1f} {ratio.get(variant, 1.0):7.2f} "
                f"{config['cpu_seconds'][variant] * 1e3:9.1f} {cpu_ratio.get(variant, 1.0):7.2f} "
                f"{config['parameters'][variant]:12,d} {macs[variant] / macs['mlp']:12.2f}"
            )
    coeffs = result["coefficients"]
    lines.append(
        f"\ncompute_coefficients (no grad), {coeffs['hidden_size']}x{coeffs['n_layers']}, k={coeffs['k']}:"
    )
    for row in coeffs["results"]:
        lines.append(
            f"  {row['layout']:10s} {row['method']:13s} {row['n_points']:6d} points "
            f"{row['seconds'] * 1e3:8.1f} ms wall {row['cpu_seconds'] * 1e3:8.1f} ms CPU"
        )
    authors = result["authors_library"]
    if "skipped" in authors:
        lines.append(f"\nauthors' library: skipped ({authors['skipped']})")
        return "\n".join(lines)
    lines += [
        f"\nquadratics, ours vs {authors['library']}, {authors['config']['steps']} steps each "
        "(balanced: ours with the library's penalty-to-fit balance):",
        "  seed      held-out MSE: ours  balanced   theirs    ms/step: ours theirs ratio   CPU ms/step: ours"
        " theirs ratio",
    ]
    for row in authors["seeds"] + [dict(authors["median"], seed="median")]:
        lines.append(
            f"  {row['seed']!s:8s} {row['ours_mse']:17.4g} {row['ours_balanced_mse']:9.4g} "
            f"{row['theirs_mse']:8.4g} "
            f"{row['ours_seconds_per_step'] * 1e3:14.1f} {row['theirs_seconds_per_step'] * 1e3:6.1f} "
            f"{row['step_time_ratio']:5.2f} {row['ours_cpu_seconds_per_step'] * 1e3:18.1f} "
            f"{row['theirs_cpu_seconds_per_step'] * 1e3:6.1f} {row['cpu_step_time_ratio']:5.2f}"
        )
    for row in authors["seeds"]:
        points = "; ".join(
            f"{p['step']}: {p['ours_mse']:.3g} / {p['ours_balanced_mse']:.3g} / {p['theirs_mse']:.3g}"
            for p in row["curve"]
        )
        lines.append(f"  seed {row['seed']}, MSE by step (ours / balanced / theirs): {points}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a smoke run of a few seconds")
    parser.add_argument("--out", default=DEFAULT_OUT, help="where to write the JSON result")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument(
        "--authors-lib",
        default=os.environ.get("FE_AUTHORS_LIB", DEFAULT_AUTHORS_LIB),
        help="folder holding the authors' FunctionEncoder 0.2.0 (pip install --target)",
    )
    parser.add_argument(
        "--authors-steps",
        type=int,
        default=120,
        help="gradient steps per encoder in the authors' library comparison (its example: 1000; --quick: 4)",
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    began = time.perf_counter()
    meta = _timing.machine()
    meta.update(
        torch_threads=torch.get_num_threads(),
        torch_interop_threads=torch.get_num_interop_threads(),
        load_average_start=list(os.getloadavg()),
        quick=args.quick,
        command=" ".join([os.path.basename(sys.executable)] + sys.argv),
    )
    if args.quick:
        training = [training_step("hidden_256", hidden_size=256, f=2, d=200, repeats=3)]
        coeffs = coefficients(hidden_size=256, repeats=2, point_counts=(1000, 10000))
        authors = authors_library(path=args.authors_lib, steps=4, seeds=(0, 1, 2), chunk=2, test_functions=20)
    else:
        training = [
            training_step("hidden_256", hidden_size=256, f=5, d=400, repeats=15),
            training_step("paper_700", hidden_size=700, f=5, d=400, repeats=6, matched_hidden=1000),
        ]
        coeffs = coefficients(hidden_size=256, repeats=10, point_counts=(1000, 10000))
        authors = authors_library(
            path=args.authors_lib,
            steps=args.authors_steps,
            seeds=(0, 1, 2),
            chunk=max(1, args.authors_steps // 8),
            test_functions=100,
        )
    meta.update(load_average_end=list(os.getloadavg()), wall_s=time.perf_counter() - began)
    result = {"meta": meta, "training_step": training, "coefficients": coeffs, "authors_library": authors}
    _timing.write_json(args.out, result)
    print(summary(result))
    print(f"\nwrote {args.out} in {meta['wall_s']:.0f} s")
    return result


if __name__ == "__main__":
    main()
