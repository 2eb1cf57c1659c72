"""Our function encoder against the authors' ``FunctionEncoder`` library 0.2.0, on identical quadratics.

Part of ``python -m benchmarks.encoder_speed`` (its ``authors_library`` key): held-out MSE and seconds
per training step of our encoder and of the authors' ``FunctionEncoder`` 0.2.0 (PyPI), on identical
quadratic data, at that library's defaults. Install it apart from this environment (it pins
numpy <= 1.26.4):

    pip install --no-deps --target /tmp/fe_lib_020 FunctionEncoder==0.2.0

It is found through ``--authors-lib`` or ``$FE_AUTHORS_LIB`` (default /tmp/fe_lib_020) and imported from
that folder by file location (``sys.path`` is left alone); without it the comparison records
``{"skipped": reason}``.

Run alone, ``python -m benchmarks.encoder_speed_authors [--steps 1000] [--seeds 3] [--methods
least_squares,inner_product] [--out benchmarks/results/encoder_speed_authors.json]`` compares both
methods at each side's defaults (ours: ``FunctionEncoder``'s defaults, Gram penalty 1e-3; for least
squares also ours at the library's penalty weight 1.0) and writes {meta, least_squares, inner_product},
each in the ``authors_library`` format.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import importlib.util
import os
import sys
import time
import types
from collections.abc import Callable
from typing import Any

import torch

from benchmarks import _output, _timing
from fe_envs.encoder import FunctionEncoder
from fe_envs.encoder.families import quadratics

DEFAULT_AUTHORS_LIB = "/tmp/fe_lib_020"


def _stub_torchvision() -> None:
    """The library's package __init__ imports a CIFAR dataset that imports torchvision, which it does not
    declare; nothing used here touches it, so an empty stand-in is enough when torchvision is absent."""
    try:
        import torchvision  # noqa: F401
    except ImportError:
        stub = types.ModuleType("torchvision")
        stub.transforms = types.ModuleType("torchvision.transforms")
        stub.transforms.transforms = types.ModuleType("torchvision.transforms.transforms")
        sys.modules.setdefault("torchvision", stub)
        sys.modules.setdefault("torchvision.transforms", stub.transforms)


def import_authors_library(path: str) -> tuple[types.ModuleType | None, str]:
    """Imports the authors' ``FunctionEncoder`` package from the folder ``path``, or says why it cannot."""
    package = os.path.join(path, "FunctionEncoder")
    if not os.path.isfile(os.path.join(package, "__init__.py")):
        return None, (
            f"the authors' library is not at {path}; install it with "
            f"`pip install --no-deps --target {path} FunctionEncoder==0.2.0`"
        )
    loaded = sys.modules.get("FunctionEncoder")
    if loaded is not None:
        if os.path.abspath(loaded.__file__).startswith(os.path.abspath(package) + os.sep):
            return loaded, ""
        return (
            None,
            f"another FunctionEncoder is already imported ({loaded.__file__}), not the copy in {path}",
        )
    _stub_torchvision()
    spec = importlib.util.spec_from_file_location(
        "FunctionEncoder", os.path.join(package, "__init__.py"), submodule_search_locations=[package]
    )
    authors = importlib.util.module_from_spec(spec)
    sys.modules["FunctionEncoder"] = authors  # its own modules import it by name while it executes
    try:
        spec.loader.exec_module(authors)
    except Exception as error:  # any import-time failure means: skip this comparison
        for name in [n for n in sys.modules if n == "FunctionEncoder" or n.startswith("FunctionEncoder.")]:
            del sys.modules[name]
        return None, f"importing the authors' library from {path} failed: {type(error).__name__}: {error}"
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
    "lr": 1e-3,
    "clip_grad_norm": 1.0,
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
        # Not _timing.clocks: the time runs across yields, while fit_batches trains on the batches.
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


# Our encoders of the comparison, by the key prefix of their figures: the library's penalty weight
# ("ours"), that weight rescaled to the library's penalty-to-fit balance, and our encoder's default.
VARIANTS = ("ours", "ours_balanced", "ours_default")


def _one_seed(
    authors: types.ModuleType,
    seed: int,
    steps: int,
    chunk: int,
    test: tuple[torch.Tensor, torch.Tensor],
    checkpoints: set[int],
    method: str,
    variants: tuple[str, ...],
) -> dict[str, Any]:
    """Trains our first variant and theirs side by side on one seed's data, then our other variants.

    Times per step are the first variant's and the library's, measured chunk by chunk in turn.
    """
    c = AUTHORS_DEFAULTS
    f, n_ex, n_q = c["functions_per_step"], c["n_examples"], c["n_queries"]
    xs, ys, _ = quadratics(
        steps * f, n_ex + n_q, seed=seed, coefficient_range=c["coefficient_range"], x_range=c["x_range"]
    )
    xs_t = torch.from_numpy(xs).reshape(steps, f, -1, 1)
    ys_t = torch.from_numpy(ys).reshape(steps, f, -1, 1)

    def ours(variant: str) -> FunctionEncoder:
        torch.manual_seed(seed)
        kwargs = {"regularization": c["regularization"]}
        model = FunctionEncoder(
            1,
            1,
            c["n_basis"],
            method=method,
            layout="shared",
            hidden_size=c["hidden_size"],
            n_layers=c["hidden_layers"],
            **kwargs,
        )
        model.fit_normalization(xs, ys)
        if variant == "ours":
            model.config["gram_penalty"] = c["norm_penalty"]
        elif variant == "ours_balanced":
            # We fit in units of y/σ_y, the library in y's own units, so the same penalty weight counts
            # σ_y² times more against the fit here; this keeps the library's balance: weight / σ_y².
            model.config["gram_penalty"] = c["norm_penalty"] / float(model.y_scale) ** 2
        return model

    models = {variant: ours(variant) for variant in variants}
    torch.manual_seed(seed)
    theirs = authors.FunctionEncoder(
        input_size=(1,),
        output_size=(1,),
        data_type="deterministic",
        n_basis=c["n_basis"],
        method=method,
        regularization_parameter=c["norm_penalty"],
        optimizer_kwargs={"lr": c["lr"]},
    )
    first = models[variants[0]]
    # Both networks are 1 → 256 → 256 → 256 → 100 nn.Linear stacks built in the same order, so one
    # seed gives both the same initial weights: training is the only difference.
    identical = all(
        torch.equal(a, b)
        for a, b in zip(first.basis_net.parameters(), theirs.basis_functions.parameters(), strict=True)
    )
    ours_clock, theirs_clock = {"wall": 0.0, "cpu": 0.0}, {"wall": 0.0, "cpu": 0.0}
    curve: list[dict[str, Any]] = []

    def theirs_then_evaluate(start: int, stop: int) -> None:
        # The same chunk for the library right after ours, so both see the same machine load.
        dataset = _authors_dataset(
            authors, xs_t[start:stop].flatten(0, 1), ys_t[start:stop].flatten(0, 1), n_ex
        )
        wall, cpu = _timing.clocks(
            lambda: theirs.train_model(
                torch.utils.data.DataLoader(dataset, batch_size=f, shuffle=False),
                grad_steps=stop - start,
                progress_bar=False,
            )
        )
        theirs_clock["wall"] += wall
        theirs_clock["cpu"] += cpu
        if stop in checkpoints:
            curve.append(
                {
                    "step": stop,
                    f"{variants[0]}_mse": _mse(first, test, n_ex, f),
                    "theirs_mse": _mse(theirs, test, n_ex, f),
                }
            )

    def evaluator(variant: str) -> Callable[[int, int], None]:
        def evaluate(start: int, stop: int) -> None:
            if stop in checkpoints:
                point = next(point for point in curve if point["step"] == stop)
                point[f"{variant}_mse"] = _mse(models[variant], test, n_ex, f)

        return evaluate

    fit = {
        "lr": c["lr"],
        "clip_grad_norm": c["clip_grad_norm"],
        "n_examples": n_ex,
        "n_queries": n_q,
        "seed": seed,
    }
    first.fit_batches(_chunks(xs_t, ys_t, chunk, ours_clock, theirs_then_evaluate), progress=False, **fit)
    for variant in variants[1:]:
        models[variant].fit_batches(
            _chunks(xs_t, ys_t, chunk, {"wall": 0.0, "cpu": 0.0}, evaluator(variant)), progress=False, **fit
        )
    variance = float(test[1][:, n_ex:].var())
    final = curve[-1]
    row: dict[str, Any] = {"seed": seed, "identical_initial_weights": identical}
    for name in (*variants, "theirs"):
        row[f"{name}_mse"] = final[f"{name}_mse"]
        row[f"{name}_relative_mse"] = final[f"{name}_mse"] / variance
    row.update(
        {
            "ours_seconds_per_step": ours_clock["wall"] / steps,
            "theirs_seconds_per_step": theirs_clock["wall"] / steps,
            "step_time_ratio": ours_clock["wall"] / theirs_clock["wall"],
            "ours_cpu_seconds_per_step": ours_clock["cpu"] / steps,
            "theirs_cpu_seconds_per_step": theirs_clock["cpu"] / steps,
            "cpu_step_time_ratio": ours_clock["cpu"] / theirs_clock["cpu"],
            "curve": curve,
        }
    )
    return row


def authors_library(
    *,
    path: str,
    steps: int,
    seeds: tuple[int, ...],
    chunk: int,
    test_functions: int,
    method: str = "least_squares",
    variants: tuple[str, ...] = ("ours", "ours_balanced"),
) -> dict[str, Any]:
    """Our encoder against the authors' library on identical quadratics; {"skipped": why} without it.

    ``variants`` (from ``VARIANTS``) are our encoders; the first is timed against the library's.
    """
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
    rows = [_one_seed(authors, seed, steps, chunk, test, checkpoints, method, variants) for seed in seeds]
    numbers = [key for key, value in rows[0].items() if isinstance(value, float)]
    return {
        "library": f"FunctionEncoder {_installed_version(path)} from {path}",
        "config": dict(
            c, method=method, steps=steps, chunk=chunk, test_functions=test_functions, variants=list(variants)
        ),
        "identical_initial_weights": all(row.pop("identical_initial_weights") for row in rows),
        "seeds": rows,
        "median": {key: _timing.median([row[key] for row in rows]) for key in numbers},
    }


def authors_summary(authors: dict[str, Any]) -> list[str]:
    """The comparison's lines of the printed summary."""
    lines: list[str] = []
    if "skipped" in authors:
        lines.append(f"\nauthors' library: skipped ({authors['skipped']})")
        return lines
    names = [*authors["config"]["variants"], "theirs"]
    lines += [
        f"\nquadratics, {authors['config']['method']}, ours vs {authors['library']}, "
        f"{authors['config']['steps']} steps each (ours: the library's penalty weight; balanced: its "
        "penalty-to-fit balance; default: our default), times of the first:",
        "  seed     held-out MSE: "
        + " ".join(f"{n:>13s}" for n in names)
        + "   ms/step: ours theirs ratio   CPU ms/step: ours theirs ratio",
    ]
    for row in authors["seeds"] + [dict(authors["median"], seed="median")]:
        lines.append(
            f"  {row['seed']!s:8s} {'':14s}"
            + " ".join(f"{row[f'{n}_mse']:13.4g}" for n in names)
            + f" {row['ours_seconds_per_step'] * 1e3:14.1f} {row['theirs_seconds_per_step'] * 1e3:6.1f} "
            f"{row['step_time_ratio']:5.2f} {row['ours_cpu_seconds_per_step'] * 1e3:18.1f} "
            f"{row['theirs_cpu_seconds_per_step'] * 1e3:6.1f} {row['cpu_step_time_ratio']:5.2f}"
        )
    for row in authors["seeds"]:
        points = "; ".join(
            f"{p['step']}: " + " / ".join(f"{p[f'{n}_mse']:.3g}" for n in names) for p in row["curve"]
        )
        lines.append(f"  seed {row['seed']}, MSE by step ({' / '.join(names)}): {points}")
    return lines


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Both methods against the library at each side's defaults; writes ``--out``."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--authors-lib", default=os.environ.get("FE_AUTHORS_LIB", DEFAULT_AUTHORS_LIB))
    parser.add_argument("--steps", type=int, default=1000, help="gradient steps (its example: 1000)")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--methods", default="least_squares,inner_product")
    parser.add_argument("--test-functions", type=int, default=100)
    parser.add_argument("--out", default=str(_output.RESULTS / "encoder_speed_authors.json"))
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    began = time.perf_counter()
    meta = {**_output.machine(), "torch_threads": torch.get_num_threads()}
    meta.update(command=_output.command("benchmarks.encoder_speed_authors", argv))
    result: dict[str, Any] = {"meta": meta}
    for method in args.methods.split(","):
        # Our default penalty only acts on least squares (the inner product has no Gram matrix).
        variants = ("ours_default", "ours") if method == "least_squares" else ("ours_default",)
        result[method] = authors_library(
            path=args.authors_lib,
            steps=args.steps,
            seeds=tuple(range(args.seeds)),
            chunk=max(1, args.steps // 8),
            test_functions=args.test_functions,
            method=method,
            variants=variants,
        )
        print("\n".join(authors_summary(result[method])), flush=True)
    meta["wall_s"] = round(time.perf_counter() - began, 1)
    _output.write_json(args.out, result)
    print(f"wrote {args.out} ({meta['wall_s']:.0f} s)")
    return result


if __name__ == "__main__":
    main()
