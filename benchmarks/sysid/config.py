"""The sizes of each scale, the shared constants, and the one dataset every model of a run trains on."""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np
import torch

from fe_envs.atomic import atomic_path
from fe_envs.collect import collect

ENV_ID = "fe/HalfCheetahHiP-v0"
LR, CLIP, N_IN, N_OUT, N_TASK = 1e-3, 1.0, 23, 17, 14
LABELS = {
    "mlp": "MLP",
    "transformer": "Transformer",
    "fe_inner_product": "FE (inner product)",
    "fe_inner_product_ortho": "FE (inner product, orthonormal init)",
    "fe_least_squares": "FE (least squares)",
    "fe_mlp": "FE + MLP",
    "oracle": "Oracle",
}
# Read off the paper's Figure 4 (≈, 1000 steps) and its text (ratios).
PAPER = {
    "test_mse": {
        "mlp": 0.235,
        "transformer": 0.11,
        "fe_inner_product": 0.09,
        "oracle": 0.08,
        "fe_mlp": 0.068,
    },
    "fe_to_transformer": 1 - 0.197,
    "fe_mlp_to_transformer": 1 - 0.375,
    "time_ratio_to_mlp": {"fe_inner_product": 1.05, "fe_mlp": 1.75, "transformer": 2.94},
    "ablation_500_steps": {"k5": 0.15, "k10": 0.133, "k100": 0.116, "transformer": 0.135},
    "units": "next state (absolute) normalised by the state's std; ours is Δobs / std(Δobs), a harder unit",
}


@dataclasses.dataclass(frozen=True)
class Scale:
    """Sizes of one run. Widths of None are matched to the FE's parameter count."""

    n_functions: int  # collected in distribution, split into train and test by test_fraction
    test_fraction: float
    n_ood: int
    n_points: int  # shared (state, action) inputs per function
    n_basis: int
    fe_hidden: int
    n_layers: int
    mlp_hidden: int | None
    tf_d_model: int
    tf_heads: int
    tf_layers: int  # encoder layers = decoder layers
    n_steps: int
    functions_per_step: int
    n_examples: int  # per function per step
    n_queries: int
    tf_examples: int
    tf_queries: int
    eval_examples: int
    eval_queries: int
    eval_every: int
    curve_functions: int
    curve_queries: int
    eval_chunk: int  # functions per forward pass when evaluating
    ablation_steps: int
    ablation_basis: tuple[int, ...]
    ablation_examples: tuple[int, ...]
    rollout_horizon: int
    rollout_functions: int  # test functions rolled out
    rollout_starts: int  # start states per function
    # Where the evaluation's query block starts in its fixed order of the inputs (None: after the first
    # eval_examples). Examples past it are taken after the block, so a budget that evaluates on more
    # examples keeps the same query points as one that evaluates on fewer.
    eval_query_start: int | None = None
    stop_when_converged: bool = (
        False  # end the run at the first curve step past n_steps / 3 where all converged
    )
    mlp_examples: int | None = None  # the MLP's example (and at most query) points per step; None: n_examples
    checkpoint_every: int = 0  # steps between resumable checkpoints of a seed's lockstep run (0: none)


# The equal-data control of a budget: these FEs train on the transformer's examples and queries per step
# (200 + 200 at --scale cpu) and are evaluated as the other FEs.
CONTROLS = {"fe_inner_product_equal": "fe_inner_product", "fe_least_squares_equal": "fe_least_squares"}
# Every model's label: the comparison's (LABELS, the default --models) and the controls.
ALL_LABELS = {
    **LABELS,
    "fe_inner_product_equal": "FE (inner product), trained on the transformer's examples",
    "fe_least_squares_equal": "FE (least squares), trained on the transformer's examples",
}

# Data per gradient step, applied over a scale's sizes (``--budget``). ``equal_data`` is the scale as it
# is (at --scale cpu: 10 functions x (200 examples + 200 queries), every model alike). ``paper_data``
# gives the FE the paper's 5,000 examples per function (training and evaluation) and keeps the
# transformer at the paper's 200 (its memory limit there); the queries and functions per step are what
# one seed affords in about an hour of one shared core (docs/sysid.md); the run goes on until every
# model's curve gains under 5 % over its last fifth, or 3,000 steps, with resumable checkpoints.
BUDGETS: dict[str, dict[str, dict[str, object]]] = {
    "equal_data": {},  # every scale as it is
    "paper_data": {
        "cpu": {
            "n_examples": 5000,
            "n_queries": 1000,
            "functions_per_step": 10,
            "mlp_examples": 1000,
            "eval_examples": 5000,
            "eval_query_start": 1000,  # the cpu scale's query block: both budgets score the same points
            "n_steps": 3000,
            "eval_every": 50,
            "stop_when_converged": True,
            "checkpoint_every": 50,
        },
        # The same path at test size.
        "tiny": {
            "n_examples": 80,
            "n_queries": 20,
            "functions_per_step": 6,
            "mlp_examples": 40,
            "eval_examples": 150,
            "eval_query_start": 100,
            "n_steps": 12,
            "eval_every": 2,
            "stop_when_converged": True,
            "checkpoint_every": 3,
        },
    },
}


def budget_scale(scale_name: str, budget: str) -> Scale:
    """The scale's sizes with the budget's data per step; raises if the budget has no entry for it."""
    if budget != "equal_data" and scale_name not in BUDGETS[budget]:
        raise ValueError(
            f"budget {budget!r} is defined for --scale {sorted(BUDGETS[budget])}, not {scale_name!r}"
        )
    return dataclasses.replace(SCALES[scale_name], **BUDGETS[budget].get(scale_name, {}))


# The models a budget trains when --models is not given.
BUDGET_MODELS = {
    "equal_data": list(LABELS),
    "paper_data": ["mlp", "transformer", "fe_inner_product", "fe_least_squares", *CONTROLS],
}


SCALES = {
    "tiny": Scale(
        n_functions=12,
        test_fraction=1 / 3,
        n_ood=4,
        n_points=300,
        n_basis=4,
        fe_hidden=16,
        n_layers=2,
        mlp_hidden=None,
        tf_d_model=16,
        tf_heads=2,
        tf_layers=1,
        n_steps=4,
        functions_per_step=4,
        n_examples=40,
        n_queries=40,
        tf_examples=20,
        tf_queries=20,
        eval_examples=100,
        eval_queries=100,
        eval_every=2,
        curve_functions=3,
        curve_queries=50,
        eval_chunk=4,
        ablation_steps=3,
        ablation_basis=(2, 4),
        ablation_examples=(20, 40),
        rollout_horizon=5,
        rollout_functions=2,
        rollout_starts=2,
    ),
    # Sized for two shared CPU cores (about 15 minutes on an idle machine). 20,000 shared inputs: with
    # 2,000 (the first cpu scale) every FE fitted its inputs and lost its lead at states off them (docs/
    # results.md); a step's cost does not depend on the count, only collection does (about 2 min).
    "cpu": Scale(
        n_functions=150,
        test_fraction=1 / 3,
        n_ood=50,
        n_points=20_000,
        n_basis=32,
        fe_hidden=256,
        n_layers=4,
        mlp_hidden=None,
        tf_d_model=96,
        tf_heads=4,
        tf_layers=2,
        n_steps=1000,
        functions_per_step=10,
        n_examples=200,
        n_queries=200,
        tf_examples=200,
        tf_queries=200,
        eval_examples=1000,
        eval_queries=1000,
        eval_every=20,
        curve_functions=8,
        curve_queries=500,
        eval_chunk=10,
        ablation_steps=500,  # half the main run's, as the paper ablated (500 of 1,000)
        ablation_basis=(5, 10, 50, 100),
        ablation_examples=(50, 100, 200, 500),
        rollout_horizon=100,
        rollout_functions=20,
        rollout_starts=10,
    ),
    # The paper's sizes: 100 + 100 functions on 200,000 shared inputs, every training function in each
    # step with 5,000 example + 45,000 query points, k = 100 per output, FE 700×4, MLP 1000×4, transformer
    # d_model 200, 4 heads, 4 + 4 layers limited to 200 examples + 200 queries (the oracle too: its inputs
    # differ per function, so it cannot share them, and 100 × 50,000 points of a 1000×4 MLP exceed a GPU's
    # memory); 1000 steps, ablations after 500. For a GPU: python -m benchmarks.sysid --scale paper
    # --device cuda (docs/sysid.md).
    "paper": Scale(
        n_functions=200,
        test_fraction=0.5,
        n_ood=100,
        n_points=200_000,
        n_basis=100,
        fe_hidden=700,
        n_layers=4,
        mlp_hidden=1000,
        tf_d_model=200,
        tf_heads=4,
        tf_layers=4,
        n_steps=1000,
        functions_per_step=100,
        n_examples=5000,
        n_queries=45_000,
        tf_examples=200,
        tf_queries=200,
        eval_examples=5000,
        eval_queries=45_000,
        eval_every=50,
        curve_functions=10,
        curve_queries=5000,
        eval_chunk=1,
        ablation_steps=500,
        ablation_basis=(5, 10, 50, 100, 200),
        ablation_examples=(50, 100, 500, 1000, 5000),
        rollout_horizon=100,
        rollout_functions=50,
        rollout_starts=10,
    ),
}


@dataclasses.dataclass
class Data:
    """Shared inputs x (D, n); outputs y (F, D, m) and tasks (F, t) per split; training statistics."""

    x: torch.Tensor
    y: dict[str, torch.Tensor]
    task: dict[str, torch.Tensor]
    x_mean: torch.Tensor
    x_std: torch.Tensor
    y_std: torch.Tensor
    task_mean: torch.Tensor
    task_std: torch.Tensor


DATASET_KEYS = ("x", "y", "task", "y_ood", "task_ood", "is_test")


def load_data(scale: Scale, device: str, cache_dir: str | None = None) -> tuple[Data, float]:
    """Collects the scale's dataset (seed 0) into tensors on ``device``; returns it and the seconds taken.

    With ``cache_dir`` the collected arrays are kept there (one file per functions, split and inputs) and
    read back by later runs: a resumed or ``--partial`` run does not collect again.
    """
    start = time.perf_counter()
    name = f"{scale.n_functions}f_test{scale.test_fraction:.3f}_{scale.n_ood}ood_{scale.n_points}points"
    path = os.path.join(cache_dir, f"dataset_{name}.npz") if cache_dir else None
    if path is not None and os.path.exists(path):
        with np.load(path) as saved:
            raw = {k: saved[k] for k in DATASET_KEYS}
    else:
        raw = collect(
            ENV_ID,
            scale.n_functions,
            scale.n_points,
            None,
            test_fraction=scale.test_fraction,
            n_ood_functions=scale.n_ood,
            seed=0,
            progress=False,
        )
        if path is not None:
            os.makedirs(cache_dir, exist_ok=True)
            with atomic_path(path, suffix=".npz") as tmp:
                np.savez(tmp, **{k: raw[k] for k in DATASET_KEYS})
    collect_s = time.perf_counter() - start
    t = {
        k: torch.as_tensor(v, device=device)
        for k, v in raw.items()
        if k in ("x", "y", "task", "y_ood", "task_ood", "is_test")
    }
    train = ~t["is_test"]
    y = {"train": t["y"][train], "test": t["y"][~train], "ood": t["y_ood"]}
    task = {"train": t["task"][train], "test": t["task"][~train], "ood": t["task_ood"]}

    def std(v: torch.Tensor) -> torch.Tensor:
        s = v.std(0, correction=0)
        return torch.where(s > 1e-8, s, torch.ones_like(s))  # a constant dimension is left unscaled

    flat_y = y["train"].reshape(-1, N_OUT)
    data = Data(
        t["x"], y, task, t["x"].mean(0), std(t["x"]), std(flat_y), task["train"].mean(0), std(task["train"])
    )
    return data, collect_s


def evaluation_order(data: Data) -> torch.Tensor:
    """The fixed order of the shared inputs from which every evaluation takes its examples and queries."""
    return torch.randperm(data.x.shape[0], generator=torch.Generator().manual_seed(12345)).to(data.x.device)


def query_start(scale: Scale) -> int:
    return scale.eval_examples if scale.eval_query_start is None else scale.eval_query_start


def evaluation_examples(data: Data, scale: Scale, n_examples: int) -> torch.Tensor:
    """Indices of ``n_examples`` evaluation examples: the order's head, then past the query block.

    The first ``query_start`` of the order come first and the points after the ``eval_queries`` query
    points next, so every count up to ``max_evaluation_examples`` scores the same queries.
    """
    order, start = evaluation_order(data), query_start(scale)
    if n_examples > max_evaluation_examples(data, scale):
        raise ValueError(
            f"{n_examples} evaluation examples asked, but only {max_evaluation_examples(data, scale)} of the "
            f"{data.x.shape[0]} inputs lie outside the {scale.eval_queries} evaluation queries"
        )
    return torch.cat([order[: min(n_examples, start)], order[start + scale.eval_queries :]])[:n_examples]


def max_evaluation_examples(data: Data, scale: Scale) -> int:
    return data.x.shape[0] - scale.eval_queries
