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
        seconds{variant}, ratio_to_mlp{variant}} with variants mlp, fe_inner_product,
        fe_least_squares, fe_residual, mlp_param_matched
    coefficients: {n, m, k, hidden_size, n_layers, repeats, results: list of {layout, method,
        n_points, seconds}}
    authors_library: {skipped} or {library, config, identical_initial_weights, seeds: list of
        {seed, ours_mse, theirs_mse, ours_relative_mse, theirs_relative_mse, ours_seconds_per_step,
        theirs_seconds_per_step, step_time_ratio}, median{the same keys but seed}}
"""

from __future__ import annotations

import argparse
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
    return authors, ""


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


def authors_library(
    *, path: str, steps: int, seeds: tuple[int, ...], chunk: int, test_functions: int
) -> dict[str, Any]:
    authors, reason = import_authors_library(path)
    if authors is None:
        print(f"authors' library comparison skipped: {reason}")
        return {"skipped": reason}

    # The library's defaults: FunctionEncoder(n_basis=100, method="least_squares",
    # regularization_parameter=1.0, Adam lr 1e-3), MLP hidden_size=256 with n_layers=4 counting Linear
    # layers (3 hidden layers: our n_layers=3), compute_representation's lambd=1e-3, clipping at 1;
    # QuadraticDataset: a, b, c uniform in (-3, 3), x in (-10, 10), 100 examples and 1000 queries per
    # function; 10 functions per step as in its QuadraticExample.py.
    config = {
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
        "coefficient_range": [-3.0, 3.0],
        "x_range": [-10.0, 10.0],
        "steps": steps,
        "test_functions": test_functions,
        "chunk": chunk,
    }
    f, n_ex, n_q = config["functions_per_step"], config["n_examples"], config["n_queries"]
    family = {"coefficient_range": (-3.0, 3.0), "x_range": (-10.0, 10.0)}
    test_x, test_y, _ = quadratics(config["test_functions"], n_ex + n_q, seed=10_000, **family)
    test_x_t, test_y_t = torch.from_numpy(test_x), torch.from_numpy(test_y)
    test_variance = float(test_y[:, n_ex:].var())
    # Held-out MSE after a doubling number of steps, the last one the result.
    checkpoints = {steps}
    while (point := min(checkpoints) // 2) >= chunk:
        checkpoints.add(point - point % chunk)
    rows, identical = [], True
    for seed in seeds:
        xs, ys, _ = quadratics(steps * f, n_ex + n_q, seed=seed, **family)
        xs_t, ys_t = (
            torch.from_numpy(xs).reshape(steps, f, -1, 1),
            torch.from_numpy(ys).reshape(steps, f, -1, 1),
        )
        torch.manual_seed(seed)
        ours = FunctionEncoder(
            1,
            1,
            config["n_basis"],
            method="least_squares",
            layout="shared",
            hidden_size=config["hidden_size"],
            n_layers=config["hidden_layers"],
            regularization=config["regularization"],
            gram_penalty=config["norm_penalty"],
        )
        torch.manual_seed(seed)
        theirs = authors.FunctionEncoder(
            input_size=(1,),
            output_size=(1,),
            data_type="deterministic",
            n_basis=config["n_basis"],
            method="least_squares",
            regularization_parameter=config["norm_penalty"],
            optimizer_kwargs={"lr": LR},
        )
        # Both networks are 1 → 256 → 256 → 256 → 100 nn.Linear stacks built in the same order, so one
        # seed gives both the same initial weights: training is the only difference.
        identical &= all(
            torch.equal(a, b)
            for a, b in zip(ours.basis_net.parameters(), theirs.basis_functions.parameters(), strict=True)
        )
        ours.fit_normalization(xs, ys)
        wall, cpu = {"ours": 0.0, "theirs": 0.0}, {"ours": 0.0, "theirs": 0.0}
        curve: list[dict[str, float]] = []

        def timed(side: str, began: tuple[float, float], wall=wall, cpu=cpu) -> None:
            wall[side] += time.perf_counter() - began[0]
            cpu[side] += time.process_time() - began[1]

        def batches(xs_t=xs_t, ys_t=ys_t, ours=ours, theirs=theirs, curve=curve, timed=timed):
            # Chunks of steps alternate between the libraries, so both see the same machine load.
            # Our fit_batches pulls batches from here: the time from yielding a chunk's first batch to
            # being asked for the one after its last is our chunk; theirs and evaluations run between.
            for start in range(0, steps, chunk):
                stop = min(start + chunk, steps)
                dataset = _authors_dataset(
                    authors, xs_t[start:stop].flatten(0, 1), ys_t[start:stop].flatten(0, 1), n_ex
                )
                loader = torch.utils.data.DataLoader(dataset, batch_size=f, shuffle=False)
                began = (time.perf_counter(), time.process_time())
                theirs.train_model(loader, grad_steps=stop - start, progress_bar=False)
                timed("theirs", began)
                began = (time.perf_counter(), time.process_time())
                for step in range(start, stop):
                    yield xs_t[step], ys_t[step]
                timed("ours", began)
                if stop in checkpoints:
                    ours_mse, theirs_mse = _held_out_mse(ours, theirs, test_x_t, test_y_t, n_ex, f)
                    curve.append({"step": stop, "ours_mse": ours_mse, "theirs_mse": theirs_mse})

        ours.fit_batches(
            batches(), lr=LR, clip_grad_norm=CLIP, n_examples=n_ex, n_queries=n_q, seed=seed, progress=False
        )
        rows.append(
            {
                "seed": seed,
                "ours_mse": curve[-1]["ours_mse"],
                "theirs_mse": curve[-1]["theirs_mse"],
                "ours_relative_mse": curve[-1]["ours_mse"] / test_variance,
                "theirs_relative_mse": curve[-1]["theirs_mse"] / test_variance,
                "ours_seconds_per_step": wall["ours"] / steps,
                "theirs_seconds_per_step": wall["theirs"] / steps,
                "step_time_ratio": wall["ours"] / wall["theirs"],
                "ours_cpu_seconds_per_step": cpu["ours"] / steps,
                "theirs_cpu_seconds_per_step": cpu["theirs"] / steps,
                "cpu_step_time_ratio": cpu["ours"] / cpu["theirs"],
                "curve": curve,
            }
        )
    keys = [key for key in rows[0] if key not in ("seed", "curve")]
    return {
        "library": f"FunctionEncoder {getattr(authors, '__version__', '0.2.0')} from {path}",
        "config": config,
        "identical_initial_weights": bool(identical),
        "seeds": rows,
        "median": {key: median([row[key] for row in rows]) for key in keys},
    }


@torch.no_grad()
def _held_out_mse(
    ours, theirs, xs: torch.Tensor, ys: torch.Tensor, n_examples: int, batch: int
) -> tuple[float, float]:
    """MSE of both on the query points of held-out functions, coefficients from their examples.

    In batches of functions: the library's inner product materialises (f, d, k, k) for the Gram matrix.
    """
    errors: dict[str, list[torch.Tensor]] = {"ours": [], "theirs": []}
    for start in range(0, xs.shape[0], batch):
        ex_x, ex_y = xs[start : start + batch, :n_examples], ys[start : start + batch, :n_examples]
        q_x, q_y = xs[start : start + batch, n_examples:], ys[start : start + batch, n_examples:]
        errors["ours"].append((ours.predict_from_examples(ex_x, ex_y, q_x) - q_y) ** 2)
        errors["theirs"].append((theirs.predict_from_examples(ex_x, ex_y, q_x) - q_y) ** 2)
    return float(torch.cat(errors["ours"]).mean()), float(torch.cat(errors["theirs"]).mean())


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
        f"\nquadratics, ours vs {authors['library']}, {authors['config']['steps']} steps each:",
        "  seed      held-out MSE ours   theirs    ms/step ours theirs  ratio"
        "   CPU ms/step ours theirs  ratio",
    ]
    for row in authors["seeds"] + [dict(authors["median"], seed="median")]:
        lines.append(
            f"  {row['seed']!s:8s} {row['ours_mse']:16.4g} {row['theirs_mse']:8.4g} "
            f"{row['ours_seconds_per_step'] * 1e3:12.1f} {row['theirs_seconds_per_step'] * 1e3:6.1f} "
            f"{row['step_time_ratio']:6.2f} {row['ours_cpu_seconds_per_step'] * 1e3:16.1f} "
            f"{row['theirs_cpu_seconds_per_step'] * 1e3:6.1f} {row['cpu_step_time_ratio']:6.2f}"
        )
    for row in authors["seeds"]:
        points = ", ".join(f"{p['step']}: {p['ours_mse']:.3g} vs {p['theirs_mse']:.3g}" for p in row["curve"])
        lines.append(f"  seed {row['seed']} MSE by step (ours vs theirs): {points}")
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
        steps = [training_step("hidden_256", hidden_size=256, f=2, d=200, repeats=3)]
        coeffs = coefficients(hidden_size=256, repeats=2, point_counts=(1000, 10000))
        authors = authors_library(path=args.authors_lib, steps=4, seeds=(0, 1, 2), chunk=2, test_functions=20)
    else:
        steps = [
            training_step("hidden_256", hidden_size=256, f=5, d=400, repeats=15),
            training_step("paper_700", hidden_size=700, f=5, d=400, repeats=6, matched_hidden=1000),
        ]
        coeffs = coefficients(hidden_size=256, repeats=10, point_counts=(1000, 10000))
        authors = authors_library(
            path=args.authors_lib, steps=160, seeds=(0, 1, 2), chunk=20, test_functions=100
        )
    meta.update(load_average_end=list(os.getloadavg()), wall_s=time.perf_counter() - began)
    result = {"meta": meta, "training_step": steps, "coefficients": coeffs, "authors_library": authors}
    _timing.write_json(args.out, result)
    print(summary(result))
    print(f"\nwrote {args.out} in {meta['wall_s']:.0f} s")
    return result


if __name__ == "__main__":
    main()
