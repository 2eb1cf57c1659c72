"""The models of the comparison, sized alike; a ``Model`` holds a module, its optimiser and its loss."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from benchmarks._sizing import matched_mlp_width, n_parameters
from benchmarks.sysid.config import CONTROLS, LR, N_IN, N_OUT, N_TASK, Data, Scale
from fe_envs.encoder import FunctionEncoder, solvers
from fe_envs.encoder.baselines import ExampleTransformer, MLPRegressor
from fe_envs.encoder.training import step_loss


def shared_step_loss(
    module: FunctionEncoder, x: torch.Tensor, y: torch.Tensor, n_examples: int, generator: torch.Generator
) -> torch.Tensor:
    """``step_loss`` for functions that share their inputs x (d, n), y (f, d, m): the basis runs once.

    The same random example/query split as ``step_loss`` (the same draw from ``generator``), the same
    losses: prediction MSE, the average network's regression loss (residual) and the Gram penalty
    (least squares). With shared inputs the Gram matrix G = ⟨g_k, g_l⟩ is one (m, k, k) for all f.
    """
    if module.layout != "per_output":
        raise ValueError(f"shared_step_loss takes the per_output layout, got {module.layout!r}")
    d = x.shape[0]
    order = torch.randperm(d, generator=generator)[:d].to(x.device)
    x_n, y_n = module.normalize_x(x[order]), y[:, order] / module.y_scale
    parts = []
    mean = module.average(x_n)  # (d, m)
    if module.residual:
        parts.append(torch.mean((mean - y_n) ** 2))
        mean = mean.detach()
    target_ex, target_q = (y_n - mean).split([n_examples, d - n_examples], dim=1)
    g_ex, g_q = module.basis(x_n).split([n_examples, d - n_examples], dim=0)  # (d, m, k)
    b = torch.einsum("fdm,dmk->fmk", target_ex, g_ex) / n_examples  # c = ⟨f, g⟩ (Eq. 4)
    if module.method == "inner_product":
        coefficients = b
    else:
        gram_matrix = torch.einsum("dmk,dml->mkl", g_ex, g_ex) / n_examples
        # c = (G + λI)⁻¹ ⟨f, g⟩, one G for every function: the functions are right-hand sides.
        coefficients = solvers.solve_regularised(
            gram_matrix.expand(b.shape[0], -1, -1, -1), b, module.config["regularization"]
        )
        if module.config["gram_penalty"] > 0:
            diagonal = torch.diagonal(gram_matrix, dim1=-2, dim2=-1)
            parts.append(module.config["gram_penalty"] * torch.mean((diagonal - 1.0) ** 2))
    prediction = torch.einsum("dmk,fmk->fdm", g_q, coefficients)  # f̂ = Σ_k c_k g_k (Eq. 5)
    return torch.mean((prediction - target_q) ** 2) + sum(parts)


def shared_coefficients(module: FunctionEncoder, ex_x: torch.Tensor, ex_y: torch.Tensor) -> torch.Tensor:
    """``encode`` of functions sharing their examples ex_x (e, n), ex_y (f, e, m): coefficients (f, m, k).

    Every example goes through the networks once instead of once per function.
    """
    x_n = module.normalize_x(ex_x)
    g = module.basis(x_n)  # (e, m, k)
    target = ex_y / module.y_scale - module.average(x_n)
    b = torch.einsum("fdm,dmk->fmk", target, g) / g.shape[0]  # c = ⟨f, g⟩ (Eq. 4)
    if module.method == "inner_product":
        return b
    gram_matrix = torch.einsum("dmk,dml->mkl", g, g) / g.shape[0]
    # c = (G + λI)⁻¹ ⟨f, g⟩ with one G for every function.
    return solvers.solve_regularised(
        gram_matrix.expand(b.shape[0], -1, -1, -1), b, module.config["regularization"]
    )


def shared_decode(module: FunctionEncoder, q_x: torch.Tensor, coefficients: torch.Tensor) -> torch.Tensor:
    """``decode`` at queries q_x (q, n) shared by the functions: predictions (f, q, m) in raw units."""
    q_n = module.normalize_x(q_x)
    prediction = module.average(q_n) + torch.einsum("dmk,fmk->fdm", module.basis(q_n), coefficients)
    return prediction * module.y_scale


def transformer(scale: Scale, dim_feedforward: int) -> ExampleTransformer:
    """The scale's transformer from (state, action) to Δobs."""
    return ExampleTransformer(
        N_IN,
        N_OUT,
        d_model=scale.tf_d_model,
        n_heads=scale.tf_heads,
        n_layers=scale.tf_layers,
        dim_feedforward=dim_feedforward,
    )


def transformer_matching(target: int, scale: Scale) -> int:
    """The feed-forward width that brings the transformer closest to ``target`` parameters."""

    def count(ff: int) -> int:
        return n_parameters(transformer(scale, ff))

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
        # The batches of the comparison share their inputs across functions (x expanded, stride 0): the
        # FE and the MLP then put each point through their networks once, not once per function, which
        # makes the paper's 5,000 examples per function affordable on a CPU. Same maths, same loss.
        shared = x.stride(0) == 0
        x = torch.cat([x[:, ex], x[:, q]], dim=1)
        y = torch.cat([y[:, ex], y[:, q]], dim=1)
        if self.kind == "fe":
            if shared:
                return shared_step_loss(self.module, x[0], y, self.n_examples, self.generator)
            # The encoder's own training loss (Algorithm 1): a random example/query split of these points.
            return step_loss(self.module, x, y, self.n_examples, self.n_queries, self.generator)[0]
        if self.kind == "transformer":
            e = self.n_examples
            pred = self.predict(x[:, :e], y[:, :e], x[:, e:], task)
            return torch.mean(((pred - y[:, e:]) / self.data.y_std) ** 2)
        if shared and self.kind == "mlp":
            return torch.mean(((self.module(x[0]) - y) / self.data.y_std) ** 2)
        return torch.mean(((self.module(self._inputs(x, task)) - y) / self.data.y_std) ** 2)

    def predict(
        self, ex_x: torch.Tensor, ex_y: torch.Tensor, q_x: torch.Tensor, task: torch.Tensor
    ) -> torch.Tensor:
        """Predictions (f, q, m) in raw units at q_x (f, q, n), given example data of each function."""
        if self.kind == "fe":
            # Examples or queries shared by the functions (expanded, stride 0) go through the networks once.
            if ex_x.stride(0) == 0 and self.module.layout == "per_output":
                coefficients = shared_coefficients(self.module, ex_x[0], ex_y)
            else:
                coefficients, _ = self.module.encode(ex_x, ex_y)
            if q_x.stride(0) == 0 and self.module.layout == "per_output":
                return shared_decode(self.module, q_x[0], coefficients)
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
    n_queries = scale.tf_queries if name == "transformer" else scale.n_queries
    if name in CONTROLS:
        # The equal-data control: trained on the transformer's data per step, evaluated as the FE it twins.
        model = build_model(CONTROLS[name], data, scale, seed, device, n_basis=n_basis)
        model.name, model.n_examples, model.n_queries = name, scale.tf_examples, scale.tf_queries
        return model
    if name.startswith("fe_"):
        module = encoder(
            n_basis or scale.n_basis,
            residual=name == "fe_mlp",
            method="inner_product" if name.startswith("fe_inner_product") else "least_squares",
        )
        module.set_normalization(data.x_mean, data.x_std, data.y_std)
        if name == "fe_inner_product_ortho":
            # Orthonormal under the sampling measure of training: the shared inputs the batches draw from.
            module.orthonormalize_(data.x[:5000])
        kind = "fe"
        eval_examples = n_examples or scale.eval_examples
        n_examples = n_examples or scale.n_examples
    elif name == "transformer":
        module = transformer(scale, transformer_matching(fe_params, scale))
        kind, n_examples, eval_examples = "transformer", scale.tf_examples, scale.tf_examples
    else:
        oracle = name == "oracle"
        width = scale.mlp_hidden or matched_mlp_width(fe_params, N_IN, N_OUT, scale.n_layers)
        module = MLPRegressor(N_IN + N_TASK * oracle, N_OUT, hidden_size=width, n_layers=scale.n_layers)
        module.x_mean.copy_(torch.cat([data.x_mean, data.task_mean]) if oracle else data.x_mean)
        module.x_std.copy_(torch.cat([data.x_std, data.task_std]) if oracle else data.x_std)
        module.y_scale.copy_(data.y_std)
        kind, n_examples, eval_examples = name, scale.n_examples, 0
        if oracle:
            # Its inputs (x, task) differ per function, so no point is shared: the transformer's points.
            n_examples, n_queries = scale.tf_examples, scale.tf_queries
        elif scale.mlp_examples is not None:
            n_examples, n_queries = scale.mlp_examples, min(scale.mlp_examples, scale.n_queries)
    module.to(device).train()
    model = Model(
        name,
        kind,
        module,
        data,
        n_examples,
        eval_examples,
        n_queries,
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
