"""Function-encoder speed: training steps against an MLP, coefficients, and the authors' library.

Usage:
    python -m benchmarks.encoder_speed [--quick] [--out benchmarks/results/encoder_speed.json]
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
   ``FunctionEncoder`` 0.2.0 on identical quadratic data (``benchmarks/encoder_speed_authors.py``, which
   says how to install that library; without it this part records ``{"skipped": reason}``).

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
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from benchmarks import _output, _timing
from benchmarks._sizing import macs_per_point, matched_mlp_width, n_parameters
from benchmarks.encoder_speed_authors import DEFAULT_AUTHORS_LIB, authors_library, authors_summary
from fe_envs.encoder import FunctionEncoder
from fe_envs.encoder.baselines import MLPRegressor
from fe_envs.encoder.training import step_loss

DEFAULT_OUT = _output.RESULTS / "encoder_speed.json"
CLIP = 1.0
LR = 1e-3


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
    matched_hidden = matched_hidden or matched_mlp_width(fe_parameters, n, m, n_layers)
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
    times = _timing.wall_and_cpu(tasks, repeats)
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
        "seconds": {v: _timing.median(t) for v, t in times["wall"].items()},
        "cpu_seconds": {v: _timing.median(t) for v, t in times["cpu"].items()},
        "ratio_to_mlp": _timing.paired_ratios(times["wall"], "mlp"),
        "cpu_ratio_to_mlp": _timing.paired_ratios(times["cpu"], "mlp"),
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
    times = _timing.wall_and_cpu(tasks, repeats)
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
                "seconds": _timing.median(times["wall"][key]),
                "cpu_seconds": _timing.median(times["cpu"][key]),
            }
            for key, (layout, method, d) in keys.items()
        ],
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
    lines += authors_summary(result["authors_library"])
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a smoke run of a few seconds")
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="where to write the JSON result")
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
    meta = _output.machine()
    meta.update(
        torch_threads=torch.get_num_threads(),
        torch_interop_threads=torch.get_num_interop_threads(),
        load_average_start=list(os.getloadavg()),
        quick=args.quick,
        command=_output.command("benchmarks.encoder_speed", argv),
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
    _output.write_json(args.out, result)
    print(summary(result))
    print(f"\nwrote {args.out} in {meta['wall_s']:.0f} s")
    return result


if __name__ == "__main__":
    main()
