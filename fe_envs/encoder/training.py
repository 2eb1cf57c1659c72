"""Training the basis functions (the paper's Algorithm 1) and measuring held-out error."""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Iterator
from typing import TYPE_CHECKING, Any

import torch
from tqdm.auto import tqdm

from fe_envs.encoder import solvers

if TYPE_CHECKING:
    from fe_envs.encoder.model import FunctionEncoder


def check_steps(n_steps: Any) -> None:
    """Raises unless ``n_steps`` is an integer >= 1 (zero steps would leave a model marked as trained)."""
    if not isinstance(n_steps, numbers.Integral) or isinstance(n_steps, bool) or n_steps < 1:
        raise ValueError(f"n_steps must be an integer >= 1, got {n_steps!r}")


def _split(d: int, n_examples: int | None, n_queries: int | None) -> tuple[int, int]:
    examples = max(1, d // 2) if n_examples is None else n_examples
    queries = d - examples if n_queries is None else n_queries
    if examples < 1 or queries < 1 or examples + queries > d:
        raise ValueError(
            f"each function has {d} points, which cannot be split into {examples} examples and "
            f"{queries} queries (both must be >= 1 and sum to at most {d})"
        )
    return examples, queries


def step_loss(
    model: FunctionEncoder,
    xs: torch.Tensor,
    ys: torch.Tensor,
    n_examples: int | None = None,
    n_queries: int | None = None,
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, dict[str, float]]:
    """The training loss on one batch of functions (f, d, n)/(f, d, m).

    A random split of the d points, shared by the f functions, gives example points (coefficients,
    Eq. 4) and query points (loss, Eq. 6); only those points go through the networks. The residual
    variant adds the regression loss of the average network on them; least squares adds the basis-norm
    penalty Σ_k (G_kk − 1)².
    """
    f, d, _ = xs.shape
    n_examples, n_queries = _split(d, n_examples, n_queries)
    order = torch.randperm(d, generator=generator)[: n_examples + n_queries].to(xs.device)
    # Only the sampled points go through the networks: the first n_examples are examples, the rest queries.
    xs, ys = xs[:, order], ys[:, order]
    xs_n, ys_n = model.normalize_x(xs), ys / model.y_scale
    parts: dict[str, torch.Tensor] = {}
    mean = model.average(xs_n)
    if model.residual:
        # f̄ learns the mean function by plain regression; the basis then sees y − f̄(x) with f̄ held
        # fixed, so the two losses do not pull the average network in different directions.
        parts["average"] = torch.mean((mean - ys_n) ** 2)
        mean = mean.detach()
    target_ex, target_q = (ys_n - mean).split([n_examples, n_queries], dim=1)
    # One forward pass for examples and queries together, on the sampled points in split order (indexing
    # the (f, d, m, k) basis output instead costs a copy of it forward and a zero-filled scatter of its
    # size backward: a tenth of a step at Half-Cheetah sizes).
    g_ex, g_q = model.basis(xs_n).split([n_examples, n_queries], dim=1)
    coefficients, gram_matrix = solvers.coefficients(
        g_ex,
        target_ex,
        method=model.method,
        layout=model.layout,
        regularization=model.config["regularization"],
    )
    prediction = solvers.combine(g_q, coefficients, model.layout)
    parts["prediction"] = torch.mean((prediction - target_q) ** 2)
    if gram_matrix is not None and model.config["gram_penalty"] > 0:
        diagonal = torch.diagonal(gram_matrix, dim1=-2, dim2=-1)
        parts["gram"] = model.config["gram_penalty"] * torch.mean((diagonal - 1.0) ** 2)
    loss = sum(parts.values())
    return loss, {name: float(value.detach()) for name, value in parts.items()}


def fit_batches(
    model: FunctionEncoder,
    batches: Iterable[tuple[Any, Any]],
    *,
    n_steps: int | None = None,
    lr: float = 1e-3,
    clip_grad_norm: float | None = 1.0,
    n_examples: int | None = None,
    n_queries: int | None = None,
    seed: int = 0,
    progress: bool = True,
    log_dir: str | None = None,
) -> list[float]:
    """Trains ``model`` on a stream of batches, each (xs, ys) of shape (f, d, n)/(f, d, m).

    Use this for data that does not fit in memory. Normalisation statistics are not computed here:
    call ``model.fit_normalization`` (or ``set_normalization``) first if you want them.

    Args:
        model: the function encoder to train, in place.
        batches: an iterable of (xs, ys); training stops when it is exhausted or after ``n_steps``.
        n_steps: the number of gradient steps (None: until ``batches`` is exhausted).
        lr: Adam's learning rate.
        clip_grad_norm: gradient norm clipping, applied before the optimiser step (None: off).
        n_examples: example points per function per step (default: half of its points).
        n_queries: query points per function per step (default: the rest).
        seed: seeds the example/query split.
        progress: show a tqdm progress bar.
        log_dir: if given, write TensorBoard scalars there (``train/loss`` and its parts).

    Returns:
        The loss of every step.
    """
    if n_steps is not None:
        check_steps(n_steps)
    if not (isinstance(lr, int | float) and math.isfinite(lr) and lr > 0):
        raise ValueError(f"lr must be a finite number > 0, got {lr!r}")
    if clip_grad_norm is not None and not (math.isfinite(clip_grad_norm) and clip_grad_norm > 0):
        raise ValueError(f"clip_grad_norm must be None or a finite number > 0, got {clip_grad_norm!r}")
    parameters = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(parameters, lr=lr)
    generator = torch.Generator().manual_seed(seed)
    writer = None
    if log_dir is not None:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(log_dir)
    history: list[float] = []
    model.train()
    bar = tqdm(total=n_steps, desc="fitting function encoder", disable=not progress, leave=False)
    try:
        for step, (xs, ys) in enumerate(batches):
            if n_steps is not None and step >= n_steps:
                break
            xs_t, ys_t, _ = model.check_data(xs, ys)
            loss, parts = step_loss(model, xs_t, ys_t, n_examples, n_queries, generator)
            if not math.isfinite(loss.item()):
                raise FloatingPointError(
                    f"training loss became {loss.item()} at step {step}; lower lr or check the data"
                )
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if clip_grad_norm is not None:
                torch.nn.utils.clip_grad_norm_(parameters, clip_grad_norm)
            optimizer.step()
            history.append(loss.item())
            if writer is not None:
                writer.add_scalar("train/loss", history[-1], step)
                for name, value in parts.items():
                    writer.add_scalar(f"train/{name}", value, step)
            bar.update(1)
            bar.set_postfix(loss=f"{history[-1]:.4g}", refresh=False)
    finally:
        bar.close()
        if writer is not None:
            writer.close()
        model.eval()
    if not history:
        raise ValueError("batches yielded no data, so no training step ran; the model is untrained")
    model.trained_method = model.method
    return history


def _sample_batches(
    xs: torch.Tensor, ys: torch.Tensor, functions_per_step: int, generator: torch.Generator
) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
    while True:
        index = torch.randperm(xs.shape[0], generator=generator)[:functions_per_step]
        yield xs[index], ys[index]


def fit(
    model: FunctionEncoder,
    xs: Any,
    ys: Any,
    *,
    n_steps: int = 1000,
    functions_per_step: int = 10,
    normalize: bool = True,
    seed: int = 0,
    **kwargs: Any,
) -> list[float]:
    """Trains ``model`` on F functions sampled at D points each: xs (F, D, n), ys (F, D, m).

    Every step draws ``functions_per_step`` functions (many functions per step: one alone does not
    converge), splits their points into examples and queries, and takes one Adam step on the query MSE
    (in normalised units) with gradient clipping.

    Args:
        model: the function encoder to train, in place.
        xs: inputs (F, D, n), numpy or torch.
        ys: outputs (F, D, m).
        n_steps: gradient steps.
        functions_per_step: functions per gradient step (at most F).
        normalize: set the normalisation statistics from this data first.
        seed: seeds function sampling and the example/query split.
        **kwargs: passed to ``fit_batches`` (lr, clip_grad_norm, n_examples, n_queries, progress,
            log_dir).

    Returns:
        The loss of every step.
    """
    # Checked before the data, so that a bad step count fails before normalisation changes the model.
    check_steps(n_steps)
    xs_t, ys_t, unbatched = model.check_data(xs, ys)
    if unbatched:
        raise ValueError(
            f"fit needs several functions, xs of shape (F, D, {model.input_dim}); got {tuple(xs_t.shape[1:])}"
        )
    if functions_per_step < 1:
        raise ValueError(f"functions_per_step must be >= 1, got {functions_per_step}")
    if normalize:
        model.fit_normalization(xs_t, ys_t)
    generator = torch.Generator().manual_seed(seed)
    batches = _sample_batches(xs_t, ys_t, functions_per_step, generator)
    history = fit_batches(model, batches, n_steps=n_steps, seed=seed, **kwargs)
    # Coefficient statistics from (a subsample of) the training functions: a prior and a scale.
    functions = torch.randperm(xs_t.shape[0], generator=generator)[:1000]
    points = torch.randperm(xs_t.shape[1], generator=generator)[:1000]
    model.fit_coefficient_statistics(xs_t[functions][:, points], ys_t[functions][:, points])
    return history


@torch.no_grad()
def evaluate(
    model: FunctionEncoder,
    xs: Any,
    ys: Any,
    *,
    n_examples: int | None = None,
    method: str | None = None,
    seed: int = 0,
) -> dict[str, float]:
    """Held-out error: coefficients from ``n_examples`` points of each function, MSE on the rest.

    Args:
        model: a trained function encoder.
        xs: inputs (F, D, n) of functions not used for training.
        ys: outputs (F, D, m).
        n_examples: example points per function (default: half).
        method: coefficient method (default: the model's).
        seed: seeds the example/query split.

    Returns:
        ``mse``, in normalised output units (y/σ_y, comparable across output dimensions and with the
        paper's figures), and ``mse_raw``, in the data's own units.
    """
    xs_t, ys_t, _ = model.check_data(xs, ys)
    d = xs_t.shape[1]
    n_examples, n_queries = _split(d, n_examples, None)
    order = torch.randperm(d, generator=torch.Generator().manual_seed(seed)).to(xs_t.device)
    ex, q = order[:n_examples], order[n_examples : n_examples + n_queries]
    model.eval()
    coefficients, _ = model.encode(xs_t[:, ex], ys_t[:, ex], method)
    pred = model.decode(xs_t[:, q], coefficients)
    error = pred - ys_t[:, q]
    return {
        "mse": float(((error / model.y_scale) ** 2).mean()),
        "mse_raw": float((error**2).mean()),
    }
