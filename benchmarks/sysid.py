"""Hidden-parameter system identification on fe/HalfCheetahHiP-v0: the paper's Figure 4 and its ablations.

Usage:
    python benchmarks/sysid.py [--scale cpu|paper|tiny] [--device cpu|cuda] [--seeds 3] [--steps N]
                               [--ablation basis|examples] [--models mlp,transformer,...]
                               [--out-dir benchmarks/results] [--threads 1] [--replot RESULT.json]

Predict a transition Δobs = f(obs, action) of dynamics the model has not seen, given example transitions
of those dynamics. Every model gets the same data (one dataset from ``fe_envs.collect``: all functions
share their (state, action) inputs), the same batches (all models of a seed train in lockstep on the
same functions and points), the same number of Adam steps (lr 1e-3, gradient norm clipped to 1) and
the same seeds (initialisation and batch order; the dataset is fixed):

- ``mlp``: no example data; learns the mean transition function (``MLPRegressor``).
- ``transformer``: example (x, y) pairs embedded into the encoder side of a transformer, query x into
  the decoder side, a linear head (no positional encodings, as in the paper); limited to ``tf_examples``
  example pairs, as the paper's was by memory.
- ``fe_inner_product``: the paper's FE, c = ⟨f, g⟩ (Eq. 4), ``per_output`` layout.
- ``fe_least_squares``: c = (G + λI)⁻¹⟨f, g⟩ (the authors' later method).
- ``fe_mlp``: FE + MLP (residual): an average-function MLP plus a least-squares FE on the rest.
- ``oracle``: an MLP given the 14 true hidden ratios as extra inputs.

The MLP, the oracle and the transformer are sized to the FE's parameter count (``mlp_hidden`` and the
transformer's feed-forward width), except at ``--scale paper``, which uses the paper's widths.

Every MSE is in one unit for all models: Δobs divided by the training functions' per-dimension standard
deviation. Held-out error is measured on test functions (in distribution, never trained on) and on
fe/HalfCheetahHiP-OOD-v0 functions (every ratio outside its training range): the FE variants get
``eval_examples`` example points per function, the transformer its ``tf_examples``, and every model is
scored on the same ``eval_queries`` other points. Time per step is measured in lockstep, each step's
models in a shuffled order, so a busy machine slows all of them alike; ratios are the median over steps
of time(model) / time(mlp) at the same step.

``--ablation basis`` trains FE variants for several numbers of basis functions, ``--ablation examples``
for several numbers of example points (used for training and evaluation alike), each beside the
transformer, for ``ablation_steps`` (half the main run's, as in the paper).

Outputs, in ``--out-dir``: sysid.json, sysid.png (MSE against step: median, shaded min–max) and sysid.md
(the table); ablation_basis.json/.png and ablation_examples.json/.png. File names get ``_<scale>`` except
at ``--scale cpu``, ``_<N>steps`` with ``--steps`` and the model names with ``--models``, so that only
the default run writes the canonical files.

JSON keys (sysid.json):
    meta: date, python, platform, cpu, cpu_count, numpy, torch, torch_threads, device, scale, n_steps,
        load_average_start, load_average_end, command, wall_s, collect_s,
        git {revision, fe_envs_code_modified}
    scale: the sizes used (see ``Scale``)
    data: train_functions, test_functions, ood_functions, points_per_function, y_std
    seeds: the seeds
    models: {name: {label, parameters, config (the FE's constructor arguments, the baselines' sizes),
        test_mse, ood_mse (lists over seeds), test_mse_summary,
        ood_mse_summary ({median, min, max}), seconds_per_step, cpu_seconds_per_step (median over
        steps, per seed), time_ratio_to_mlp, cpu_time_ratio_to_mlp ({median, min, max} over seeds),
        curve: {steps, test_mse, ood_mse (seeds × steps, on the curve subset)}}}
    ratios: {fe_inner_product_to_transformer, fe_least_squares_to_transformer, fe_mlp_to_transformer}
        (median test MSE over median test MSE, and the same for OOD under ``ood``)
    paper: the paper's figures at 1000 steps, for comparison
ablation_<axis>.json: meta, scale, data, seeds, ablation_steps, axis, values, models: {name: {label,
    configs (per value), test_mse (values × seeds), summary (per value: {median, min, max})}},
    transformer: {test_mse (per seed), summary, examples, config}
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import random
import shlex
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np
import torch
from torch import nn

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _timing  # noqa: E402

from fe_envs.collect import collect  # noqa: E402
from fe_envs.encoder import FunctionEncoder  # noqa: E402
from fe_envs.encoder.baselines import MLPRegressor  # noqa: E402
from fe_envs.encoder.training import step_loss  # noqa: E402

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
ENV_ID = "fe/HalfCheetahHiP-v0"
LR, CLIP, N_IN, N_OUT, N_TASK = 1e-3, 1.0, 23, 17, 14
LABELS = {
    "mlp": "MLP",
    "transformer": "Transformer",
    "fe_inner_product": "FE (inner product)",
    "fe_least_squares": "FE (least squares)",
    "fe_mlp": "FE + MLP",
    "oracle": "Oracle",
}
# Read off the paper's Figure 4 (≈, 1000 steps) and its text (ratios), from upstream-facts.md.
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
    ),
    # Sized for two shared CPU cores (about 15 minutes on an idle machine).
    "cpu": Scale(
        n_functions=150,
        test_fraction=1 / 3,
        n_ood=50,
        n_points=2000,
        n_basis=32,
        fe_hidden=256,
        n_layers=4,
        mlp_hidden=None,
        tf_d_model=96,
        tf_heads=4,
        tf_layers=2,
        n_steps=200,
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
        ablation_steps=100,
        ablation_basis=(5, 10, 50, 100),
        ablation_examples=(50, 100, 200, 500),
    ),
    # The paper's sizes (upstream-facts.md): 100 + 100 functions, 5,000 example + 45,000 query points,
    # k = 100 per output, FE 700×4, MLP 1000×4, transformer d_model 200, 4 heads, 4 + 4 layers limited to
    # 200 examples + 200 queries; 1000 steps, ablations after 500. For a GPU (--device cuda).
    "paper": Scale(
        n_functions=200,
        test_fraction=0.5,
        n_ood=100,
        n_points=50_000,
        n_basis=100,
        fe_hidden=700,
        n_layers=4,
        mlp_hidden=1000,
        tf_d_model=200,
        tf_heads=4,
        tf_layers=4,
        n_steps=1000,
        functions_per_step=10,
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
    ),
}


# -- data -------------------------------------------------------------------------------------------------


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


def load_data(scale: Scale, device: str) -> tuple[Data, float]:
    """Collects the scale's dataset (seed 0) into tensors on ``device``; returns it and the seconds taken."""
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        raw = collect(
            ENV_ID,
            scale.n_functions,
            scale.n_points,
            os.path.join(tmp, "sysid.npz"),
            test_fraction=scale.test_fraction,
            n_ood_functions=scale.n_ood,
            seed=0,
            progress=False,
        )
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


# -- models ---------------------------------------------------------------------------------------------


class ExampleTransformer(nn.Module):
    """Predicts f(x) from example pairs: encoder over embedded (x, y) pairs, decoder from embedded query x.

    Inputs are normalised: example x (f, e, n), example y (f, e, m), query x (f, q, n) → (f, q, m).
    """

    query_chunk = 1024

    def __init__(self, d_model: int, n_heads: int, n_layers: int, dim_feedforward: int) -> None:
        super().__init__()
        self.pair_embedding = nn.Linear(N_IN + N_OUT, d_model)
        self.query_embedding = nn.Linear(N_IN, d_model)
        layer = {
            "d_model": d_model,
            "nhead": n_heads,
            "dim_feedforward": dim_feedforward,
            "dropout": 0.0,
            "batch_first": True,
            "norm_first": True,
        }
        self.encoder = nn.TransformerEncoder(
            nn.TransformerEncoderLayer(**layer),
            n_layers,
            norm=nn.LayerNorm(d_model),
            enable_nested_tensor=False,
        )
        self.decoder = nn.TransformerDecoder(
            nn.TransformerDecoderLayer(**layer), n_layers, norm=nn.LayerNorm(d_model)
        )
        self.head = nn.Linear(d_model, N_OUT)

    def forward(self, ex_x: torch.Tensor, ex_y: torch.Tensor, q_x: torch.Tensor) -> torch.Tensor:
        memory = self.encoder(self.pair_embedding(torch.cat([ex_x, ex_y], dim=-1)))
        queries = self.query_embedding(q_x)
        out = []
        for chunk in queries.split(self.query_chunk, dim=1):  # bounds the (q, q) mask's memory
            q = chunk.shape[1]
            # Each query attends only to itself in the decoder's self-attention, so a prediction does
            # not depend on which other queries share its batch (evaluation can use any number).
            mask = torch.full((q, q), float("-inf"), device=q_x.device).fill_diagonal_(0.0)
            out.append(self.decoder(chunk, memory, tgt_mask=mask))
        return self.head(torch.cat(out, dim=1))


def n_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def mlp_parameters(width: int, n_in: int, n_layers: int) -> int:
    """Parameters of an n_in → width×n_layers → m MLP."""
    return (n_in + 1) * width + (n_layers - 1) * (width + 1) * width + (width + 1) * N_OUT


def transformer_matching(target: int, scale: Scale) -> int:
    """The feed-forward width that brings the transformer closest to ``target`` parameters."""

    def count(ff: int) -> int:
        return n_parameters(ExampleTransformer(scale.tf_d_model, scale.tf_heads, scale.tf_layers, ff))

    a, b = count(8), count(16)  # parameters are linear in the feed-forward width
    return max(8, round(8 + (target - a) * 8 / (b - a)))


class Model:
    """One model under training: its module, optimiser, loss on a batch and predictions from examples.

    A batch is x (f, p, n), y (f, p, m), task (f, t) in raw units: its first ``n_slots`` points are
    example slots, of which each model uses its first ``n_examples``, and the rest are query points, of
    which it uses its first ``n_queries``.
    """

    def __init__(
        self,
        name: str,
        kind: str,
        module: nn.Module,
        data: Data,
        n_examples: int,
        eval_examples: int,
        n_queries: int,
    ) -> None:
        self.name, self.kind, self.module, self.data = name, kind, module, data
        self.n_examples, self.eval_examples, self.n_queries = n_examples, eval_examples, n_queries
        self.parameters = [p for p in module.parameters() if p.requires_grad]
        self.optimizer = torch.optim.Adam(self.parameters, lr=LR)
        self.generator = torch.Generator()
        self.config: dict[str, Any] = {}

    def _inputs(self, x: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        if self.kind != "oracle":
            return x
        return torch.cat([x, task[:, None, :].expand(*x.shape[:2], N_TASK)], dim=-1)

    def loss(self, x: torch.Tensor, y: torch.Tensor, task: torch.Tensor, n_slots: int) -> torch.Tensor:
        ex = slice(0, self.n_examples)
        q = slice(n_slots, n_slots + self.n_queries)
        x = torch.cat([x[:, ex], x[:, q]], dim=1)
        y = torch.cat([y[:, ex], y[:, q]], dim=1)
        if self.kind == "fe":
            # The encoder's own training loss (Algorithm 1): a random example/query split of these points.
            return step_loss(self.module, x, y, self.n_examples, self.n_queries, self.generator)[0]
        if self.kind == "transformer":
            e = self.n_examples
            pred = self.predict(x[:, :e], y[:, :e], x[:, e:], task)
            return torch.mean(((pred - y[:, e:]) / self.data.y_std) ** 2)
        return torch.mean(((self.module(self._inputs(x, task)) - y) / self.data.y_std) ** 2)

    def predict(
        self, ex_x: torch.Tensor, ex_y: torch.Tensor, q_x: torch.Tensor, task: torch.Tensor
    ) -> torch.Tensor:
        """Predictions (f, q, m) in raw units at q_x (f, q, n), given example data of each function."""
        if self.kind == "fe":
            coefficients, _ = self.module.encode(ex_x, ex_y)
            return self.module.decode(q_x, coefficients)
        if self.kind == "transformer":
            d = self.data
            pred = self.module((ex_x - d.x_mean) / d.x_std, ex_y / d.y_std, (q_x - d.x_mean) / d.x_std)
            return pred * d.y_std
        return self.module(self._inputs(q_x, task))


def build_model(
    name: str,
    data: Data,
    scale: Scale,
    seed: int,
    device: str,
    *,
    n_basis: int | None = None,
    n_examples: int | None = None,
) -> Model:
    """One of the ``LABELS`` models, seeded; FE variants optionally with other k or example counts.

    An FE trained on ``n_examples`` other than the scale's is evaluated on that many examples too (the
    example-points ablation); otherwise on ``eval_examples``. Baselines are sized to the main FE.
    """

    def encoder(k: int, **kwargs: Any) -> FunctionEncoder:
        return FunctionEncoder(
            N_IN,
            N_OUT,
            k,
            layout="per_output",
            hidden_size=scale.fe_hidden,
            n_layers=scale.n_layers,
            **kwargs,
        )

    fe_params = n_parameters(encoder(scale.n_basis))
    torch.manual_seed(seed)
    if name.startswith("fe_"):
        module = encoder(
            n_basis or scale.n_basis,
            residual=name == "fe_mlp",
            method="inner_product" if name == "fe_inner_product" else "least_squares",
        )
        module.set_normalization(data.x_mean, data.x_std, data.y_std)
        kind = "fe"
        eval_examples = n_examples or scale.eval_examples
        n_examples = n_examples or scale.n_examples
    elif name == "transformer":
        module = ExampleTransformer(
            scale.tf_d_model, scale.tf_heads, scale.tf_layers, transformer_matching(fe_params, scale)
        )
        kind, n_examples, eval_examples = "transformer", scale.tf_examples, scale.tf_examples
    else:
        oracle = name == "oracle"
        width = scale.mlp_hidden or min(
            range(8, 4096), key=lambda w: abs(mlp_parameters(w, N_IN, scale.n_layers) - fe_params)
        )
        module = MLPRegressor(N_IN + N_TASK * oracle, N_OUT, hidden_size=width, n_layers=scale.n_layers)
        module.x_mean.copy_(torch.cat([data.x_mean, data.task_mean]) if oracle else data.x_mean)
        module.x_std.copy_(torch.cat([data.x_std, data.task_std]) if oracle else data.x_std)
        module.y_scale.copy_(data.y_std)
        kind, n_examples, eval_examples = name, scale.n_examples, 0
    module.to(device).train()
    model = Model(
        name,
        kind,
        module,
        data,
        n_examples,
        eval_examples,
        scale.tf_queries if kind == "transformer" else scale.n_queries,
    )
    model.generator.manual_seed(seed)
    if kind == "fe":
        model.config = dict(module.config)
    elif kind == "transformer":
        model.config = {
            "d_model": scale.tf_d_model,
            "n_heads": scale.tf_heads,
            "n_layers": scale.tf_layers,
            "dim_feedforward": module.decoder.layers[0].linear1.out_features,
        }
    else:
        model.config = {
            "input_dim": module.net[0].in_features,
            "hidden_size": module.net[0].out_features,
            "n_layers": scale.n_layers,
        }
    return model


# -- training and evaluation -------------------------------------------------------------------------------


@torch.no_grad()
def evaluate(
    model: Model, split: str, scale: Scale, n_functions: int | None = None, n_queries: int | None = None
) -> float:
    """MSE (y / std units) on the split's functions: examples from a fixed pool, scored on fixed queries."""
    data = model.data
    y, task = data.y[split][:n_functions], data.task[split][:n_functions]
    order = torch.randperm(data.x.shape[0], generator=torch.Generator().manual_seed(12345)).to(data.x.device)
    ex = order[: model.eval_examples]
    q = order[scale.eval_examples : scale.eval_examples + (n_queries or scale.eval_queries)]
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


def train_lockstep(
    models: list[Model], scale: Scale, n_steps: int, seed: int, curves: bool, log: str
) -> dict[str, dict[str, Any]]:
    """Trains every model on the same batches, one step each in a shuffled order, timing each step."""
    data = models[0].data
    device = data.x.device
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    n_slots = max(m.n_examples for m in models)
    n_points = n_slots + max(m.n_queries for m in models)
    generator = torch.Generator().manual_seed(seed)
    order_rng = random.Random(seed)
    record = {m.name: {"wall": [], "cpu": [], "steps": [], "test": [], "ood": []} for m in models}
    n_train = data.y["train"].shape[0]
    for step in range(1, n_steps + 1):
        functions = torch.randperm(n_train, generator=generator)[: scale.functions_per_step].to(device)
        points = torch.randperm(data.x.shape[0], generator=generator)[:n_points].to(device)
        x = data.x[points].expand(len(functions), -1, -1)
        y, task = data.y["train"][functions][:, points], data.task["train"][functions]
        order = list(models)
        order_rng.shuffle(order)
        for model in order:
            sync()
            wall, cpu = time.perf_counter(), time.process_time()
            loss = model.loss(x, y, task, n_slots)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"{model.name}: loss {float(loss)} at step {step} (seed {seed})")
            model.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters, CLIP)
            model.optimizer.step()
            sync()
            record[model.name]["cpu"].append(time.process_time() - cpu)
            record[model.name]["wall"].append(time.perf_counter() - wall)
        if curves and (step % scale.eval_every == 0 or step == n_steps or step == 1):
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
    for model in models:
        model.module.eval()
        if model.kind == "fe":
            model.module.trained_method = model.module.method
    return record


def summary(values: list[float]) -> dict[str, float]:
    return {"median": float(np.median(values)), "min": float(np.min(values)), "max": float(np.max(values))}


def paired_ratio(times: list[float], reference: list[float]) -> float:
    return float(np.median(np.asarray(times) / np.asarray(reference)))


# -- the two experiments ---------------------------------------------------------------------------------


def run_main(
    data: Data, scale: Scale, seeds: list[int], device: str, n_steps: int, names: list[str]
) -> dict[str, Any]:
    """The comparison: every model in ``names`` (the MLP first, the reference of the time ratios)."""
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in names}
    parameters: dict[str, int] = {}
    configs: dict[str, dict[str, Any]] = {}
    for seed in seeds:
        models = [build_model(name, data, scale, seed, device) for name in names]
        parameters = {m.name: n_parameters(m.module) for m in models}
        configs = {m.name: m.config for m in models}
        record = train_lockstep(models, scale, n_steps, seed, curves=True, log=f"seed {seed}")
        for model in models:
            r = record[model.name]
            r["final"] = {split: evaluate(model, split, scale) for split in ("test", "ood")}
            r["ratio_wall"] = paired_ratio(r["wall"], record["mlp"]["wall"])
            r["ratio_cpu"] = paired_ratio(r["cpu"], record["mlp"]["cpu"])
            runs[model.name].append(r)
        print(
            f"seed {seed} final test MSE: "
            + ", ".join(f"{n} {runs[n][-1]['final']['test']:.4f}" for n in names),
            flush=True,
        )
    models_out: dict[str, Any] = {}
    for name, seed_runs in runs.items():
        test = [r["final"]["test"] for r in seed_runs]
        ood = [r["final"]["ood"] for r in seed_runs]
        models_out[name] = {
            "label": LABELS[name],
            "parameters": parameters[name],
            "config": configs[name],
            "test_mse": test,
            "ood_mse": ood,
            "test_mse_summary": summary(test),
            "ood_mse_summary": summary(ood),
            "seconds_per_step": [float(np.median(r["wall"])) for r in seed_runs],
            "cpu_seconds_per_step": [float(np.median(r["cpu"])) for r in seed_runs],
            "time_ratio_to_mlp": summary([r["ratio_wall"] for r in seed_runs]),
            "cpu_time_ratio_to_mlp": summary([r["ratio_cpu"] for r in seed_runs]),
            "curve": {
                "steps": seed_runs[0]["steps"],
                "test_mse": [r["test"] for r in seed_runs],
                "ood_mse": [r["ood"] for r in seed_runs],
            },
        }

    def ratio(name: str, split: str) -> float:
        key = f"{split}_mse_summary"
        return models_out[name][key]["median"] / models_out["transformer"][key]["median"]

    fe_names = [n for n in ("fe_inner_product", "fe_least_squares", "fe_mlp") if n in runs]
    ratios: dict[str, Any] = {}
    if "transformer" in runs:
        ratios = {f"{n}_to_transformer": ratio(n, "test") for n in fe_names}
        ratios["ood"] = {f"{n}_to_transformer": ratio(n, "ood") for n in fe_names}
    return {"models": models_out, "ratios": ratios, "paper": PAPER}


# The models each ablation trains. The paper ablated its FE (inner product) and FE + MLP after half its
# steps; at CPU scale the inner-product basis has not yet learned to use examples by then (see the main
# run's curves), so both ablations train the least-squares FE and FE + MLP.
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
                "label": LABELS[name],
                "configs": configs[name],
                "test_mse": mse[name],
                "summary": [summary(v) for v in mse[name]],
            }
            for name in names
        },
        "transformer": {
            "test_mse": transformer,
            "summary": summary(transformer),
            "examples": scale.tf_examples,
            "config": models[-1].config,
        },
    }


# -- figures and table ------------------------------------------------------------------------------------

COLOURS = {
    "mlp": "tab:gray",
    "transformer": "tab:red",
    "fe_inner_product": "tab:blue",
    "fe_least_squares": "tab:cyan",
    "fe_mlp": "tab:green",
    "oracle": "black",
}


def plot_curves(result: dict[str, Any], path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    panels = (("test_mse", "held-out functions"), ("ood_mse", "OOD functions (every ratio outside training)"))
    for ax, (split, name) in zip(axes, panels, strict=True):
        for model, r in result["models"].items():
            steps, values = r["curve"]["steps"], np.asarray(r["curve"][split])
            ax.plot(steps, np.median(values, 0), label=r["label"], color=COLOURS[model])
            ax.fill_between(steps, values.min(0), values.max(0), color=COLOURS[model], alpha=0.2, lw=0)
        ax.set_yscale("log")
        ax.set_xlabel("gradient step")
        ax.set_ylabel("MSE (Δobs / training std)")
        ax.set_title(name, fontsize=10)
        ax.grid(alpha=0.3, which="both")
    axes[1].legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _timing.save_figure(fig, path, dpi=120)
    plt.close(fig)


def plot_ablation(result: dict[str, Any], path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    values, reference = result["values"], result["transformer"]["summary"]
    for name, r in result["models"].items():
        med = [s["median"] for s in r["summary"]]
        low = [s["median"] - s["min"] for s in r["summary"]]
        high = [s["max"] - s["median"] for s in r["summary"]]
        ax.errorbar(
            values, med, yerr=[low, high], marker="o", capsize=3, label=r["label"], color=COLOURS[name]
        )
    ax.axhline(
        reference["median"],
        color=COLOURS["transformer"],
        ls="--",
        label=f"Transformer ({result['transformer']['examples']} examples)",
    )
    ax.axhspan(reference["min"], reference["max"], color=COLOURS["transformer"], alpha=0.1, lw=0)
    ax.set_xscale("log")
    ax.set_xticks(values, [str(v) for v in values])
    ax.minorticks_off()
    ax.set_xlabel("basis functions k (per output)" if result["axis"] == "basis" else "example points")
    ax.set_ylabel(f"held-out MSE after {result['ablation_steps']} steps")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    _timing.save_figure(fig, path, dpi=120)
    plt.close(fig)


def markdown(payload: dict[str, Any]) -> str:
    def cell(s: dict[str, float]) -> str:
        return f"{s['median']:.4f} [{s['min']:.4f}, {s['max']:.4f}]"

    meta, scale, m = payload["meta"], payload["scale"], payload["models"]
    lines = [
        f"System identification on {ENV_ID}, `--scale {meta['scale']}`: {payload['data']['train_functions']} "
        f"training functions, {payload['data']['test_functions']} held-out and "
        f"{payload['data']['ood_functions']} OOD functions, {payload['data']['points_per_function']} shared "
        f"points each; {meta['n_steps']} steps of {scale['functions_per_step']} functions × "
        f"({scale['n_examples']} examples + {scale['n_queries']} queries); FE k = {scale['n_basis']} per "
        f"output, {scale['fe_hidden']}×{scale['n_layers']}; evaluation with {scale['eval_examples']} "
        f"examples (transformer {scale['tf_examples']}) and {scale['eval_queries']} queries per function; "
        f"seeds {payload['seeds']}. MSE in Δobs / std units, median [min, max] over seeds.",
        "",
        "| model | parameters | held-out MSE | OOD MSE | MSE / transformer | time per step / MLP (wall) "
        "| (CPU time) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in m.values():
        to_tf = (
            f"{r['test_mse_summary']['median'] / m['transformer']['test_mse_summary']['median']:.3f}"
            if "transformer" in m
            else "–"
        )
        lines.append(
            f"| {r['label']} | {r['parameters']:,} | {cell(r['test_mse_summary'])} | "
            f"{cell(r['ood_mse_summary'])} | {to_tf} | {r['time_ratio_to_mlp']['median']:.2f} | "
            f"{r['cpu_time_ratio_to_mlp']['median']:.2f} |"
        )
    lines += [
        "",
        f"Machine: {meta.get('cpu', '?')}, {meta['torch_threads']} torch thread(s), device "
        f"{meta['device']}; wall time {meta['wall_s']:.0f} s. Command: `{meta['command']}`.",
        "",
    ]
    return "\n".join(lines)


def git_state() -> dict[str, Any]:
    """The revision the numbers came from, and whether fe_envs/'s code differed from it (None outside git)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

    def git(*args: str) -> str | None:
        try:
            return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, check=True).stdout
        except (OSError, subprocess.CalledProcessError):
            return None

    revision = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--", ":(glob)fe_envs/**/*.py")
    return {
        "revision": None if revision is None else revision.strip(),
        "fe_envs_code_modified": None if status is None else bool(status.strip()),
    }


def write_figures(payload: dict[str, Any], stem: str) -> None:
    """``stem``.png, and for the comparison ``stem``.md, from a result payload."""
    meta = payload["meta"]
    title = f"{ENV_ID}, --scale {meta['scale']}, {meta['n_steps']} steps, {len(payload['seeds'])} seeds"
    if "axis" in payload:
        plot_ablation(payload, stem + ".png", title)
        return
    plot_curves(payload, stem + ".png", title)
    with open(stem + ".md", "w") as out:
        out.write(markdown(payload))


# -- command line -----------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scale", choices=sorted(SCALES), default="cpu")
    parser.add_argument("--device", default="cpu", help="torch device, e.g. cuda")
    parser.add_argument("--seeds", type=int, default=3, help="number of seeds (0, 1, ...)")
    parser.add_argument("--steps", type=int, default=None, help="override the scale's number of steps")
    parser.add_argument(
        "--ablation",
        choices=sorted(ABLATIONS),
        default=None,
        help="run this ablation (over k or over example points) instead",
    )
    parser.add_argument(
        "--models",
        default=",".join(LABELS),
        help="comma-separated subset of the comparison's models (mlp is always included)",
    )
    parser.add_argument("--out-dir", default=RESULTS)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest on a busy CPU)")
    parser.add_argument(
        "--replot",
        metavar="JSON",
        default=None,
        help="redraw the figure (and table) of a result file, without training",
    )
    args = parser.parse_args(argv)
    if args.replot:
        with open(args.replot) as f:
            payload = json.load(f)
        write_figures(payload, args.replot[: -len(".json")])
        return payload
    names = ["mlp"] + [n for n in LABELS if n in args.models.split(",") and n != "mlp"]
    unknown = set(args.models.split(",")) - set(LABELS)
    if unknown:
        parser.error(f"unknown model(s) {sorted(unknown)}; choose from {list(LABELS)}")
    torch.set_num_threads(args.threads)
    scale = SCALES[args.scale]
    start, load_start = time.perf_counter(), os.getloadavg()[0]
    seeds = list(range(args.seeds))
    data, collect_s = load_data(scale, args.device)
    n_steps = args.steps or (scale.ablation_steps if args.ablation else scale.n_steps)
    if args.ablation:
        result = run_ablation(args.ablation, data, scale, seeds, args.device, n_steps)
    else:
        result = run_main(data, scale, seeds, args.device, n_steps, names)
    # Only the default run of a scale writes the canonical file names; variants say what they changed.
    suffix = ("" if args.scale == "cpu" else f"_{args.scale}") + (f"_{n_steps}steps" if args.steps else "")
    suffix += "" if args.ablation or names == list(LABELS) else "_" + "-".join(names)
    stem = os.path.join(args.out_dir, (f"ablation_{args.ablation}" if args.ablation else "sysid") + suffix)
    meta = {
        **_timing.machine(),
        "torch_threads": torch.get_num_threads(),
        "device": args.device,
        "scale": args.scale,
        "n_steps": n_steps,
        "load_average_start": load_start,
        "load_average_end": os.getloadavg()[0],
        "command": shlex.join(["python", "benchmarks/sysid.py", *(sys.argv[1:] if argv is None else argv)]),
        "wall_s": round(time.perf_counter() - start, 1),
        "collect_s": round(collect_s, 1),
        "git": git_state(),
    }
    payload = {
        "meta": meta,
        "scale": dataclasses.asdict(scale),
        "data": {
            "train_functions": int(data.y["train"].shape[0]),
            "test_functions": int(data.y["test"].shape[0]),
            "ood_functions": int(data.y["ood"].shape[0]),
            "points_per_function": int(data.x.shape[0]),
            "y_std": data.y_std.tolist(),
        },
        "seeds": seeds,
        **({"ablation_steps": n_steps} if args.ablation else {}),
        **result,
    }
    _timing.write_json(stem + ".json", payload)
    write_figures(payload, stem)
    print(f"wrote {stem}.json ({meta['wall_s']:.0f} s)")
    return payload


if __name__ == "__main__":
    main()
