"""The function encoder: learned basis functions and the coefficients of a function in them."""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Iterator
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import nn

from fe_envs.encoder import _checks, solvers

if TYPE_CHECKING:
    from fe_envs.encoder.fixed_inputs import FixedInputs
    from fe_envs.encoder.persistence import EncodedFunction

# The most values an intermediate tensor holds when computing without gradients (16 MiB of float32):
# coefficients of 10⁶ Half-Cheetah transitions then peak near the data's size instead of at the full
# (f, d, m, k) basis output (8.7 GB for the per_output encoder).
CHUNK_ELEMENTS = 1 << 22

ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "gelu": nn.GELU, "silu": nn.SiLU, "elu": nn.ELU}


def mlp(input_dim: int, output_dim: int, hidden_size: int, n_layers: int, activation: str) -> nn.Sequential:
    """An MLP with ``n_layers`` hidden layers of ``hidden_size`` units."""
    layers: list[nn.Module] = []
    width = input_dim
    for _ in range(n_layers):
        layers += [nn.Linear(width, hidden_size), ACTIVATIONS[activation]()]
        width = hidden_size
    layers.append(nn.Linear(width, output_dim))
    return nn.Sequential(*layers)


class FunctionEncoder(nn.Module):
    """Basis functions g_1..g_k learned from data, and the coefficients of any function in their span.

    A function f: R^n → R^m is represented by coefficients c computed from example data
    {(x_i, f(x_i))}; its prediction is f̂(x) = Σ_k c_k g_k(x) (the paper's Eq. 5). Computing c is a
    linear operator on f for fixed example inputs: c(a·f1 + b·f2) = a·c(f1) + b·c(f2).

    Shape letters: f functions, d data points, n input dim, m output dim, k basis functions.
    Example data is (d, n)/(d, m) for one function or (f, d, n)/(f, d, m) for a batch. Methods accept
    numpy arrays or tensors and answer in the same kind (numpy arrays are computed without gradients).

    Normalisation: inputs are standardised, x' = (x − μ_x)/σ_x; outputs are only scaled, y' = y/σ_y, so
    that the encoder stays a linear operator on functions (a nonzero mean function is what the residual
    variant's average network is for). The statistics are buffers: they travel with ``state_dict`` and
    ``save``. ``fit`` sets them from the training data unless told not to. Coefficients live in the
    normalised output space.

    What the encoder encodes (the env family and ids it was trained for, the function and its dims) is
    ``encodes``, an ``EncodedFunction`` or None (unknown); ``save`` records it and the wrappers check it.
    ``fe-envs train-encoder`` sets it; set it yourself for an encoder you train.

    Args:
        input_dim: n, the dimension of a function's input.
        output_dim: m, the dimension of a function's output.
        n_basis: k, the number of basis functions (per output dimension for ``per_output``).
        method: how coefficients are computed, ``"least_squares"`` (c = (G + λI)⁻¹ b, exact for any
            basis) or ``"inner_product"`` (c = b, the paper's Eq. 4, exact for an orthonormal basis).
        layout: ``"shared"``, one coefficient per vector-valued basis function, coefficients (k,); or
            ``"per_output"``, k scalar basis functions and coefficients per output dimension,
            coefficients (m, k) (the paper's Half-Cheetah and Pac-Man layout).
        residual: the "FE + MLP" variant: an average-function network f̄ is trained by regression on all
            data and the basis represents f − f̄ (the paper's best system-identification model).
        hidden_size: width of the basis network's hidden layers.
        n_layers: number of hidden layers of the basis network.
        activation: one of ``relu``, ``tanh``, ``gelu``, ``silu``, ``elu``.
        average_hidden_size: width of the average network (defaults to ``hidden_size``).
        average_n_layers: hidden layers of the average network (defaults to ``n_layers``).
        regularization: λ of the least-squares solve.
        gram_penalty: weight of the penalty Σ_k (G_kk − 1)² that keeps basis norms near 1 when training
            with least squares (a least-squares basis is otherwise free to grow or shrink). The authors'
            library uses 1.0 on a loss in raw output units; on our normalised loss 1.0 swamps the fit
            (40× higher held-out MSE on quadratics, 7% on Half-Cheetah, in benchmarks/encoder_speed.py
            and our tests), so the default is 1e-3.

    Example:
        >>> import numpy as np
        >>> from fe_envs.encoder import FunctionEncoder
        >>> torch_seed = __import__("torch").manual_seed(0)
        >>> encoder = FunctionEncoder(1, 1, n_basis=8, hidden_size=32, n_layers=2)
        >>> xs = np.linspace(-1, 1, 50, dtype=np.float32)[:, None]
        >>> encoder.compute_coefficients(xs, 2 * xs).shape
        (8,)
        >>> encoder.predict_from_examples(xs, 2 * xs, xs[:5]).shape
        (5, 1)
    """

    def __init__(
        self,
        input_dim: int,
        output_dim: int,
        n_basis: int = 100,
        *,
        method: str = "least_squares",
        layout: str = "shared",
        residual: bool = False,
        hidden_size: int = 256,
        n_layers: int = 4,
        activation: str = "relu",
        average_hidden_size: int | None = None,
        average_n_layers: int | None = None,
        regularization: float = 1e-3,
        gram_penalty: float = 1e-3,
    ) -> None:
        super().__init__()
        for name, value in (
            ("input_dim", input_dim),
            ("output_dim", output_dim),
            ("n_basis", n_basis),
            ("hidden_size", hidden_size),
        ):
            if not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not isinstance(n_layers, int | np.integer) or n_layers < 0:
            raise ValueError(f"n_layers must be a non-negative integer, got {n_layers!r}")
        if method not in solvers.METHODS:
            raise ValueError(f"method must be one of {solvers.METHODS}, got {method!r}")
        if layout not in solvers.LAYOUTS:
            raise ValueError(f"layout must be one of {solvers.LAYOUTS}, got {layout!r}")
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {tuple(ACTIVATIONS)}, got {activation!r}")
        for name, value in (
            ("average_hidden_size", average_hidden_size),
            ("average_n_layers", average_n_layers),
        ):
            low = 1 if name == "average_hidden_size" else 0
            if value is not None and (not isinstance(value, int | np.integer) or value < low):
                raise ValueError(f"{name} must be None or an integer >= {low}, got {value!r}")
        for name, value in (("regularization", regularization), ("gram_penalty", gram_penalty)):
            if not (isinstance(value, int | float | np.number) and np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        self.config: dict[str, Any] = {
            "input_dim": int(input_dim),
            "output_dim": int(output_dim),
            "n_basis": int(n_basis),
            "method": method,
            "layout": layout,
            "residual": bool(residual),
            "hidden_size": int(hidden_size),
            "n_layers": int(n_layers),
            "activation": activation,
            "average_hidden_size": int(average_hidden_size or hidden_size),
            "average_n_layers": int(n_layers if average_n_layers is None else average_n_layers),
            "regularization": float(regularization),
            "gram_penalty": float(gram_penalty),
        }
        # The method the basis was trained with, None until `fit` runs. An inner-product basis is
        # (near) orthonormal; a least-squares basis is not, so inner products of it are meaningless.
        self.trained_method: str | None = None
        self.encodes: EncodedFunction | None = None
        self.basis_net = mlp(input_dim, output_dim * n_basis, hidden_size, n_layers, activation)
        self.average_net = (
            mlp(
                input_dim,
                output_dim,
                self.config["average_hidden_size"],
                self.config["average_n_layers"],
                activation,
            )
            if residual
            else None
        )
        self.register_buffer("x_mean", torch.zeros(input_dim))
        self.register_buffer("x_std", torch.ones(input_dim))
        self.register_buffer("y_scale", torch.ones(output_dim))
        # Statistics of the training functions' coefficients: a prior for a function not seen yet, and
        # the scale for normalised coefficients (set by `fit` or `fit_coefficient_statistics`).
        shape = (n_basis,) if layout == "shared" else (output_dim, n_basis)
        self.register_buffer("coefficient_mean", torch.zeros(shape))
        self.register_buffer("coefficient_std", torch.ones(shape))

    # -- properties -----------------------------------------------------------------------------

    @property
    def input_dim(self) -> int:
        """n, the input dimension."""
        return self.config["input_dim"]

    @property
    def output_dim(self) -> int:
        """m, the output dimension."""
        return self.config["output_dim"]

    @property
    def n_basis(self) -> int:
        """k, the number of basis functions."""
        return self.config["n_basis"]

    @property
    def method(self) -> str:
        """The default coefficient method."""
        return self.config["method"]

    @property
    def layout(self) -> str:
        """``shared`` or ``per_output``."""
        return self.config["layout"]

    @property
    def residual(self) -> bool:
        """Whether this is the residual FE + MLP variant."""
        return self.config["residual"]

    @property
    def coefficient_shape(self) -> tuple[int, ...]:
        """Shape of one function's coefficients: (k,) for ``shared``, (m, k) for ``per_output``."""
        if self.layout == "shared":
            return (self.n_basis,)
        return (self.output_dim, self.n_basis)

    @property
    def device(self) -> torch.device:
        """The device the parameters live on."""
        return self.x_mean.device

    # -- normalisation --------------------------------------------------------------------------

    def set_normalization(
        self,
        x_mean: Any | None = None,
        x_std: Any | None = None,
        y_scale: Any | None = None,
    ) -> None:
        """Sets the normalisation statistics (any left as None keep their value)."""
        for name, value, dim in (
            ("x_mean", x_mean, self.input_dim),
            ("x_std", x_std, self.input_dim),
            ("y_scale", y_scale, self.output_dim),
        ):
            if value is None:
                continue
            tensor = self._tensor(value, name)
            if tensor.shape != (dim,):
                raise ValueError(f"{name} must have shape ({dim},), got {tuple(tensor.shape)}")
            _checks.check_finite(tensor, name)
            if name != "x_mean" and bool((tensor <= 0).any()):
                raise ValueError(f"{name} must be positive everywhere, got {tensor.tolist()}")
            getattr(self, name).copy_(tensor)

    def fit_normalization(self, xs: Any, ys: Any) -> None:
        """Sets the statistics from data: per-dimension mean/std of inputs, std of outputs."""
        xs, ys, _ = self.check_data(xs, ys)
        flat_x, flat_y = xs.reshape(-1, self.input_dim), ys.reshape(-1, self.output_dim)
        # A constant dimension has std 0; leave it unscaled rather than divide by zero.
        x_std, y_std = flat_x.std(0, correction=0), flat_y.std(0, correction=0)
        self.set_normalization(
            flat_x.mean(0),
            torch.where(x_std > 1e-8, x_std, torch.ones_like(x_std)),
            torch.where(y_std > 1e-8, y_std, torch.ones_like(y_std)),
        )

    @torch.no_grad()
    def fit_coefficient_statistics(self, xs: Any, ys: Any) -> None:
        """Sets ``coefficient_mean``/``coefficient_std`` from functions xs (F, D, n), ys (F, D, m)."""
        coefficients = self.compute_coefficients(self._tensor(xs, "xs"), self._tensor(ys, "ys"))
        if coefficients.dim() == len(self.coefficient_shape):
            raise ValueError(
                f"coefficient statistics need several functions, got xs of shape {tuple(xs.shape)}"
            )
        std = coefficients.std(0, correction=0)
        self.coefficient_mean.copy_(coefficients.mean(0))
        self.coefficient_std.copy_(torch.where(std > 1e-8, std, torch.ones_like(std)))

    # -- the maths, on normalised tensors -------------------------------------------------------

    def basis(self, xs: torch.Tensor) -> torch.Tensor:
        """g(x) at normalised inputs (…, n) → (…, m, k), in normalised output units."""
        out = self.basis_net(xs)
        return out.reshape(*xs.shape[:-1], self.output_dim, self.n_basis)

    def average(self, xs: torch.Tensor) -> torch.Tensor:
        """f̄(x) at normalised inputs (…, n) → (…, m); zero unless ``residual``."""
        if self.average_net is None:
            return torch.zeros(*xs.shape[:-1], self.output_dim, device=xs.device, dtype=xs.dtype)
        return self.average_net(xs)

    def normalize_x(self, xs: torch.Tensor) -> torch.Tensor:
        """x' = (x − μ_x)/σ_x."""
        return (xs - self.x_mean) / self.x_std

    def encode(
        self, xs: torch.Tensor, ys: torch.Tensor, method: str | None = None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Coefficients (f, *coefficient_shape) and the Gram matrix from raw tensors (f, d, n)/(f, d, m).

        The differentiable core used by training; public callers want ``compute_coefficients``. Without
        gradients the points go through the networks in chunks of at most ``CHUNK_ELEMENTS`` values per
        intermediate tensor (see ``_blocks``), so memory stays near the data's own size.
        """
        method = self._method(method)
        if torch.is_grad_enabled():
            return self._encode_block(xs, ys, method)
        f, d, _ = xs.shape
        blocks = list(self._blocks(f, d))
        if blocks[0][1] == slice(0, d):  # whole functions per block: the one-shot maths, block by block
            parts = [self._encode_block(xs[fs], ys[fs], method) for fs, _ in blocks]
            gram_matrix = None if method == "inner_product" else torch.cat([p[1] for p in parts])
            return torch.cat([p[0] for p in parts]), gram_matrix
        # More points than a block holds: sums over blocks of points, b = Σ_i g(x_i)ᵀ y_i and
        # G = Σ_i g(x_i)ᵀ g(x_i), accumulated in float64, then c = (G/d + λI)⁻¹ (b/d) as in one shot.
        lead = (f, *self.coefficient_shape)
        b_sum = torch.zeros(lead, dtype=torch.float64, device=xs.device)
        g_sum = torch.zeros((*lead, self.n_basis), dtype=torch.float64, device=xs.device)
        for fs, ds in blocks:
            g, ys_n = self._normalized(xs[fs, ds], ys[fs, ds])
            b_sum[fs] += solvers.inner_product_sums(g, ys_n, self.layout).double()
            if method == "least_squares":
                g_sum[fs] += solvers.gram_sums(g, self.layout).double()
        b = (b_sum / d).to(xs.dtype)
        if method == "inner_product":
            return b, None
        gram_matrix = (g_sum / d).to(xs.dtype)
        return solvers.solve_regularised(gram_matrix, b, self.config["regularization"]), gram_matrix

    def decode(self, xs: torch.Tensor, coefficients: torch.Tensor) -> torch.Tensor:
        """Predictions (f, d, m) in raw output units at raw inputs (f, d, n); chunked without gradients."""
        if torch.is_grad_enabled():
            return self._decode_block(xs, coefficients)
        out = torch.empty(*xs.shape[:-1], self.output_dim, dtype=xs.dtype, device=xs.device)
        for fs, ds in self._blocks(*xs.shape[:2]):
            out[fs, ds] = self._decode_block(xs[fs, ds], coefficients[fs])
        return out

    def _normalized(self, xs: torch.Tensor, ys: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The basis g(x') (f, d, m, k) and the normalised targets y/σ_y − f̄(x') (f, d, m)."""
        xs_n = self.normalize_x(xs)
        return self.basis(xs_n), ys / self.y_scale - self.average(xs_n)

    def _encode_block(
        self, xs: torch.Tensor, ys: torch.Tensor, method: str
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        g, ys_n = self._normalized(xs, ys)
        return solvers.coefficients(
            g, ys_n, method=method, layout=self.layout, regularization=self.config["regularization"]
        )

    def _decode_block(self, xs: torch.Tensor, coefficients: torch.Tensor) -> torch.Tensor:
        xs_n = self.normalize_x(xs)
        ys_n = self.average(xs_n) + solvers.combine(self.basis(xs_n), coefficients, self.layout)
        return ys_n * self.y_scale

    def _blocks(self, f: int, d: int) -> Iterator[tuple[slice, slice]]:
        """(functions, points) slices covering f functions of d points, in blocks of bounded size.

        Each block's widest intermediate (the basis output, m·k values per point, or a hidden layer) holds
        at most ``CHUNK_ELEMENTS`` values: whole functions per block when one fits, else one function in
        chunks of points.
        """
        c = self.config
        width = max(
            c["input_dim"], c["output_dim"] * c["n_basis"], c["hidden_size"], c["average_hidden_size"]
        )
        rows = max(1, CHUNK_ELEMENTS // width)
        if d <= rows:
            group = rows // d
            for start in range(0, f, group):
                yield slice(start, start + group), slice(0, d)
            return
        for function in range(f):
            for start in range(0, d, rows):
                yield slice(function, function + 1), slice(start, start + rows)

    def forward(self, example_xs: Any, example_ys: Any, xs: Any) -> Any:
        """Same as ``predict_from_examples``."""
        return self.predict_from_examples(example_xs, example_ys, xs)

    # -- public API -----------------------------------------------------------------------------

    def compute_coefficients(self, xs: Any, ys: Any, *, method: str | None = None) -> Any:
        """The coefficients of the function(s) sampled in the example data.

        Args:
            xs: example inputs, (d, n) or (f, d, n).
            ys: example outputs, (d, m) or (f, d, m), the function(s) evaluated at ``xs``.
            method: overrides the constructor's method for this call.

        Returns:
            Coefficients of shape ``coefficient_shape``, with a leading f if the data was batched.

        Raises:
            ValueError: on wrong shapes, mismatched point counts, zero points or non-finite values, data
                so large that it overflows float32 inside the encoder, or ``inner_product`` asked of a
                basis trained with least squares.

        Without gradients (numpy input, or under ``torch.no_grad``) the points are processed in chunks
        (see ``encode``): a million points take memory near their own size, not the full basis output.
        """
        xs_t, ys_t, unbatched = self.check_data(xs, ys)
        with torch.set_grad_enabled(torch.is_grad_enabled() and isinstance(xs, torch.Tensor)):
            coefficients, _ = self.encode(xs_t, ys_t, method)
        self._check_overflow(coefficients, "coefficients", xs_t, ys_t)
        return self._answer(coefficients[0] if unbatched else coefficients, like=xs)

    def fixed_inputs(self, xs: Any) -> FixedInputs:
        """The basis at inputs ``xs`` (d, n), computed once: ``.coefficients(ys)`` then gives the
        coefficients of any function sampled there (as ``compute_coefficients(xs, ys)``) for the price of
        one product. For examples that come at the same inputs every time; see
        ``fe_envs.encoder.fixed_inputs``. Valid while the encoder's weights do not change."""
        from fe_envs.encoder.fixed_inputs import FixedInputs

        return FixedInputs(self, xs)

    def predict(self, xs: Any, coefficients: Any) -> Any:
        """f̂ at ``xs`` for the given coefficients.

        Args:
            xs: inputs, (d, n) with coefficients ``coefficient_shape``, or (f, d, n) with (f, …).
            coefficients: as returned by ``compute_coefficients``.

        Returns:
            Predictions (d, m) or (f, d, m).
        """
        xs_t = self._tensor(xs, "xs")
        _checks.check_points(xs_t, "xs", self.input_dim)
        _checks.check_finite(xs_t, "xs")
        c = self._tensor(coefficients, "coefficients")
        expected = ((xs_t.shape[0],) if xs_t.dim() == 3 else ()) + self.coefficient_shape
        if tuple(c.shape) != expected:
            raise ValueError(
                f"coefficients for xs of shape {tuple(xs_t.shape)} must have shape {expected}, "
                f"got {tuple(c.shape)}"
            )
        _checks.check_finite(c, "coefficients")
        unbatched = xs_t.dim() == 2
        with torch.set_grad_enabled(torch.is_grad_enabled() and isinstance(xs, torch.Tensor)):
            if unbatched:
                out = self.decode(xs_t.unsqueeze(0), c.unsqueeze(0))[0]
            else:
                out = self.decode(xs_t, c)
        self._check_overflow(out, "predictions", xs_t)
        return self._answer(out, like=xs)

    def predict_from_examples(
        self, example_xs: Any, example_ys: Any, xs: Any, *, method: str | None = None
    ) -> Any:
        """Coefficients from example data, then predictions at ``xs`` (same batching as the examples)."""
        coefficients = self.compute_coefficients(example_xs, example_ys, method=method)
        if isinstance(xs, np.ndarray) and isinstance(coefficients, torch.Tensor):
            coefficients = coefficients.detach().cpu().numpy()
        return self.predict(xs, coefficients)

    def fit(self, xs: Any, ys: Any, **kwargs: Any) -> list[float]:
        """Trains the basis by Algorithm 1. See ``fe_envs.encoder.training.fit`` for the arguments."""
        from fe_envs.encoder.training import fit

        return fit(self, xs, ys, **kwargs)

    def fit_batches(self, batches: Iterable[tuple[Any, Any]], **kwargs: Any) -> list[float]:
        """Trains from an iterable of (xs, ys) batches. See ``fe_envs.encoder.training.fit_batches``."""
        from fe_envs.encoder.training import fit_batches

        return fit_batches(self, batches, **kwargs)

    def evaluate(self, xs: Any, ys: Any, **kwargs: Any) -> dict[str, float]:
        """Held-out MSE. See ``fe_envs.encoder.training.evaluate``."""
        from fe_envs.encoder.training import evaluate

        return evaluate(self, xs, ys, **kwargs)

    @torch.no_grad()
    def orthonormality_gap(self, xs: Any) -> float:
        """Mean squared difference between the Gram matrix at ``xs`` (d, n) and the identity.

        The paper's appendix measure of how close the learned basis is to orthonormal (0 is exactly
        orthonormal under the empirical inner product at ``xs``).
        """
        xs_t = self._tensor(xs, "xs")
        _checks.check_points(xs_t, "xs", self.input_dim, ranks=(2,))
        _checks.check_finite(xs_t, "xs")
        g = self.basis(self.normalize_x(xs_t)).unsqueeze(0)
        gram_matrix = solvers.gram(g, self.layout)
        eye = torch.eye(self.n_basis, device=gram_matrix.device)
        return float(((gram_matrix - eye) ** 2).mean())

    @torch.no_grad()
    def orthonormalize_(self, xs: Any, ridge: float = 1e-2) -> None:
        """Makes the basis (near) orthonormal under the empirical inner product at ``xs`` (d, n), in place.

        The basis network's last layer is linear, g(x) = W h(x) + b, so replacing W, b by T W, T b with
        T = (G + ρ λ_max I)^(-1/2), G the Gram matrix at ``xs`` and λ_max its largest eigenvalue, gives
        Gram matrix G (G + ρ λ_max I)⁻¹ there: I on the directions the basis spans well, below I on the
        nearly dependent ones (a random ReLU basis has many), which full whitening would amplify into
        sampling noise. Applied to a freshly initialised encoder with ``xs`` drawn from the training
        inputs, it starts inner-product training (c = b, exact only for an orthonormal basis) near where
        least squares starts, instead of at the small-basis saddle where the inner-product loss plateaus.

        Args:
            xs: inputs (d, n), d >= k, drawn from the measure the inner product is taken under.
            ridge: ρ, relative to the Gram matrix's largest eigenvalue (0: exact whitening). On the
                Half-Cheetah benchmark 0 gives a held-out MSE of 46 after one step and 1e-2 of 0.82.

        Raises:
            ValueError: if ``xs`` has fewer points than basis functions, or ``ridge`` is negative.
        """
        xs_t = self._tensor(xs, "xs")
        _checks.check_points(xs_t, "xs", self.input_dim, ranks=(2,))
        _checks.check_finite(xs_t, "xs")
        if xs_t.shape[0] < self.n_basis:
            raise ValueError(
                f"orthonormalising {self.n_basis} basis functions needs at least {self.n_basis} points, "
                f"got xs of shape {tuple(xs_t.shape)}"
            )
        if not (isinstance(ridge, int | float) and math.isfinite(ridge) and ridge >= 0):
            raise ValueError(f"ridge must be a finite number >= 0, got {ridge!r}")
        gram_matrix = solvers.gram(self.basis(self.normalize_x(xs_t)).unsqueeze(0), self.layout)[0].double()
        values, vectors = torch.linalg.eigh(gram_matrix)
        shifted = values.clamp_min(0) + ridge * values[..., -1:] + 1e-12
        transform = vectors @ torch.diag_embed(shifted.rsqrt()) @ vectors.transpose(-1, -2)
        last = self.basis_net[-1]
        weight = last.weight.double().reshape(self.output_dim, self.n_basis, -1)
        bias = last.bias.double().reshape(self.output_dim, self.n_basis)
        # shared: one transform T (k, k) for every output row; per_output: one per output, (m, k, k).
        pattern = "ab,mbh->mah" if self.layout == "shared" else "mab,mbh->mah"
        last.weight.copy_(torch.einsum(pattern, transform, weight).reshape_as(last.weight))
        last.bias.copy_(torch.einsum(pattern.replace("h", ""), transform, bias).reshape_as(last.bias))

    def save(self, path: str | os.PathLike[str]) -> None:
        """Writes weights, configuration and normalisation statistics to one file."""
        from fe_envs.encoder.persistence import save

        save(self, path)

    @classmethod
    def load(cls, path: str | os.PathLike[str], map_location: str = "cpu") -> FunctionEncoder:
        """Reads a file written by ``save``. Only tensors and plain data are unpickled."""
        from fe_envs.encoder.persistence import load

        return load(cls, path, map_location)

    def extra_repr(self) -> str:
        c = self.config
        return (
            f"n={c['input_dim']}, m={c['output_dim']}, k={c['n_basis']}, method={c['method']}, "
            f"layout={c['layout']}, residual={c['residual']}"
        )

    # -- helpers --------------------------------------------------------------------------------

    def _method(self, method: str | None) -> str:
        method = method or self.method
        if method not in solvers.METHODS:
            raise ValueError(f"method must be one of {solvers.METHODS}, got {method!r}")
        if method == "inner_product" and self.trained_method == "least_squares":
            raise ValueError(
                "inner_product coefficients were asked of a basis trained with least_squares; such a "
                "basis is not orthonormal, so its inner products are not coefficients. Use "
                "method='least_squares', or train with method='inner_product'."
            )
        return method

    def _check_overflow(
        self, result: torch.Tensor, name: str, xs: torch.Tensor, ys: torch.Tensor | None = None
    ) -> None:
        # Finite inputs can still overflow float32 inside the networks (inputs near 1e38 do).
        if bool(torch.isfinite(result).all()):
            return
        largest = f"largest |x'| {float(self.normalize_x(xs).abs().max()):.3g}"
        if ys is not None:
            largest += f", largest |y/σ_y| {float((ys / self.y_scale).abs().max()):.3g}"
        raise ValueError(
            f"{name} overflowed to inf or NaN: the data is too large for float32 inside the encoder "
            f"({largest}); rescale the data, or set the normalisation from data of this size"
        )

    def _tensor(self, value: Any, name: str) -> torch.Tensor:
        return _checks.as_tensor(value, name, device=self.device, dtype=self.x_mean.dtype)

    def check_data(self, xs: Any, ys: Any) -> tuple[torch.Tensor, torch.Tensor, bool]:
        """Checks a dataset against this encoder and returns it as tensors on its device and dtype.

        Args:
            xs: inputs, (d, n) for one function or (f, d, n) for several, numpy or torch.
            ys: outputs at those inputs, (d, m) or (f, d, m).

        Returns:
            ``(xs, ys, unbatched)``: tensors of shape (f, d, n) and (f, d, m) (f = 1 added for a single
            function), and whether the input was a single function.

        Raises:
            ValueError: on dims other than the encoder's n and m, mismatched shapes, or non-finite values.
        """
        xs_t, ys_t = self._tensor(xs, "xs"), self._tensor(ys, "ys")
        _checks.check_points(xs_t, "xs", self.input_dim)
        _checks.check_points(ys_t, "ys", self.output_dim)
        _checks.check_pair(xs_t, ys_t)
        _checks.check_finite(xs_t, "xs")
        _checks.check_finite(ys_t, "ys")
        unbatched = xs_t.dim() == 2
        if unbatched:
            xs_t, ys_t = xs_t.unsqueeze(0), ys_t.unsqueeze(0)
        return xs_t, ys_t, unbatched

    @staticmethod
    def _answer(tensor: torch.Tensor, like: Any) -> Any:
        if isinstance(like, torch.Tensor):
            return tensor
        return tensor.detach().cpu().numpy()
