"""Coefficients of many functions sampled at the same inputs, for the price of one matrix product each.

The coefficients of a function sampled at inputs x_1..x_d are c = (G + λI)⁻¹ b with b_k = ⟨f, g_k⟩ and
G the Gram matrix of the basis at those inputs (least squares; c = b for inner products). Everything but b
depends on the inputs alone. Where an environment gives its examples at the same inputs at every reset
(``fe/TagPO-v2``'s ``example_inputs="fixed"``, Ms. Pac-Man's grid), the basis, the average function and
the factor of G + λI can be computed once: a reset then costs b = gᵀy/d and one small solve, instead of
the networks at every input. For tag's 10,000 examples with the 256-function encoder that is
milliseconds instead of about 0.3 s; the price is memory, the basis at the inputs (d·m·k floats: 51 MB
there).

`FixedInputs` is that computation for one set of inputs; `ExampleCoefficients` is what the wrappers use:
plain encodings, or, for an env that declares its example inputs fixed (`declares_fixed_inputs`), a
`FixedInputs` kept from reset to reset. A `FixedInputs` stops matching any inputs once the encoder's
weights or statistics change in place (an optimiser step, ``load_state_dict``), and is then rebuilt.
"""

from __future__ import annotations

import weakref
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from fe_envs.encoder import _checks, solvers

if TYPE_CHECKING:
    from fe_envs.encoder.model import FunctionEncoder

_PROJECT = {"shared": "fdm,dmk->fk", "per_output": "fdm,dmk->fmk"}
_SHARED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
"""encoder -> the `FixedInputs` built for it in this process (at most `_SHARED_PER_ENCODER`), most recent
last: the wrappers of one agent's envs (training and evaluation, each with its own wrapper) share one
basis instead of holding one copy each (51 MB for tag's 10,000 examples)."""
_SHARED_PER_ENCODER = 4


class FixedInputs:
    """The basis of ``encoder`` at fixed inputs ``xs`` (d, n), ready to give any function's coefficients.

    ``FixedInputs(encoder, xs).coefficients(ys)`` equals ``encoder.compute_coefficients(xs, ys)`` to
    float32 rounding, for ``ys`` of shape (d, m) or (f, d, m).

    Raises:
        ValueError: if ``xs`` is not (d, n) finite inputs of the encoder's n.
    """

    def __init__(self, encoder: FunctionEncoder, xs: Any) -> None:
        self.encoder = encoder
        self.method = encoder._method(None)
        self.layout = encoder.layout
        xs_t = encoder._tensor(xs, "xs")
        _checks.check_points(xs_t, "xs", encoder.input_dim)
        _checks.check_finite(xs_t, "xs")
        if xs_t.dim() != 2:
            raise ValueError(
                f"FixedInputs needs one set of inputs, xs of shape (d, n); got {tuple(xs_t.shape)}"
            )
        self.xs = xs_t.clone()
        self._version = _weights_version(encoder)
        d = xs_t.shape[0]
        with torch.no_grad():
            basis, average = [], []
            gram_sum = torch.zeros(
                (*encoder.coefficient_shape, encoder.n_basis), dtype=torch.float64, device=xs_t.device
            )
            self._rows = [rows for _, rows in encoder._blocks(1, d)]  # the blocks of points, kept for b
            for rows in self._rows:
                xs_n = encoder.normalize_x(xs_t[rows])
                g = encoder.basis(xs_n)
                basis.append(g)
                average.append(encoder.average(xs_n))
                if self.method == "least_squares":
                    gram_sum += solvers.gram_sums(g[None].double(), self.layout)[0]
            self.basis = torch.cat(basis)  # (d, m, k)
            self.average = torch.cat(average)  # (d, m)
            encoder._check_overflow(self.basis, "the basis at xs", xs_t)
            self._factor: torch.Tensor | None = None
            self._inverse: torch.Tensor | None = None
            if self.method == "least_squares":
                self._prepare_solve(gram_sum / d, encoder.config["regularization"])

    def _prepare_solve(self, gram_matrix: torch.Tensor, regularization: float) -> None:
        # As solvers.solve_regularised (Cholesky, or the pseudo-inverse where G + λI is singular, λ = 0),
        # in float64: G + λI of a trained basis is ill-conditioned (tag's: about 3e4), and float64 sums and
        # solves keep the coefficients nearer the exact least-squares ones than the float32 path.
        eye = torch.eye(gram_matrix.shape[-1], dtype=gram_matrix.dtype, device=gram_matrix.device)
        system = gram_matrix + regularization * eye
        # With λ = 0 a singular G can still pass Cholesky in float64 (eigenvalues of 1e-18 count as
        # positive), so it goes to the pseudo-inverse outright; with λ > 0, G + λI is positive definite.
        if regularization > 0:
            factor, info = torch.linalg.cholesky_ex(system)
            if bool((info == 0).all()):
                self._factor = factor
                return
        self._inverse = torch.linalg.pinv(system, hermitian=True)

    @property
    def n_points(self) -> int:
        return int(self.xs.shape[0])

    def matches(self, xs: Any) -> bool:
        """Whether ``xs`` are these inputs: (d, n), or (f, d, n) with every function at these inputs."""
        if _weights_version(self.encoder) != self._version:
            return False  # the basis changed since it was computed here
        shape = tuple(xs.shape)
        if shape[-2:] != tuple(self.xs.shape) or len(shape) not in (2, 3):
            return False
        if isinstance(xs, torch.Tensor):
            return bool((xs.to(self.xs.device, self.xs.dtype) == self.xs).all())
        return bool((np.asarray(xs, dtype=np.float32) == self.xs.cpu().numpy()).all())

    def coefficients(self, ys: Any) -> Any:
        """Coefficients of the function(s) whose values at the inputs are ``ys`` (d, m) or (f, d, m):
        numpy in, numpy out; a tensor in, a tensor out (on the encoder's device).

        Raises:
            ValueError: on a shape other than (d, m) / (f, d, m) for these d inputs, or non-finite values.
        """
        encoder = self.encoder
        ys_t = encoder._tensor(ys, "ys")
        _checks.check_points(ys_t, "ys", encoder.output_dim)
        _checks.check_finite(ys_t, "ys")
        if ys_t.shape[-2] != self.n_points:
            raise ValueError(
                f"ys must hold the values at the {self.n_points} fixed inputs, shape ({self.n_points}, "
                f"{encoder.output_dim}) or (f, {self.n_points}, {encoder.output_dim}); "
                f"got {tuple(ys_t.shape)}"
            )
        unbatched = ys_t.dim() == 2
        ys_t = ys_t[None] if unbatched else ys_t
        with torch.no_grad():
            ys_n = ys_t / encoder.y_scale - self.average
            # b = gᵀy / d: float32 products per block, summed in float64 (as encode does for many points).
            b = sum(
                torch.einsum(_PROJECT[self.layout], ys_n[:, rows], self.basis[rows]).double()
                for rows in self._rows
            )
            b = b / self.n_points
            if self._factor is not None:
                b = torch.cholesky_solve(b.unsqueeze(-1), self._factor).squeeze(-1)
            elif self._inverse is not None:
                b = (self._inverse @ b.unsqueeze(-1)).squeeze(-1)
            c = b.to(ys_t.dtype)
        encoder._check_overflow(c, "coefficients", self.xs, ys_t)
        return encoder._answer(c[0] if unbatched else c, like=ys)


class ExampleCoefficients:
    """The coefficients of each reset's examples, as the wrappers compute them.

    With ``fixed_inputs=False`` (the default) every call is ``encoder.compute_coefficients(xs, ys)``. With
    ``fixed_inputs=True``, for an environment that gives its examples at the same inputs at every reset
    (it says so: ``example_inputs == "fixed"``), every call goes through a `FixedInputs` at the call's
    inputs, built on the first call and kept while the inputs (and the encoder's weights) stay the same:
    the first reset costs about one plain encoding, every later one a product. Either way a call's result
    depends on its data alone, never on what came before, so ``reset(seed=s)`` twice gives the same
    observation to the last bit.
    """

    def __init__(self, encoder: FunctionEncoder, fixed_inputs: bool = False) -> None:
        self.encoder = encoder
        self.fixed_inputs = bool(fixed_inputs)
        self.fixed: FixedInputs | None = None

    def coefficients(self, xs: Any, ys: Any) -> Any:
        if not self.fixed_inputs:
            return self.encoder.compute_coefficients(xs, ys)
        if self.fixed is None or not self.fixed.matches(xs):
            one = xs[0] if xs.ndim == 3 else xs
            self.fixed = shared_fixed_inputs(self.encoder, one)
            if not self.fixed.matches(xs):  # a batch whose functions are at different inputs: one by one
                rows = [FixedInputs(self.encoder, x).coefficients(y) for x, y in zip(xs, ys, strict=True)]
                return torch.stack(rows) if isinstance(rows[0], torch.Tensor) else np.stack(rows)
        return self.fixed.coefficients(ys)


def shared_fixed_inputs(encoder: FunctionEncoder, xs: Any) -> FixedInputs:
    """A `FixedInputs` of ``encoder`` at ``xs``: one built before in this process if it matches (the same
    inputs and weights), else a new one, kept for the next caller. The same inputs give the same bits
    either way (the computation depends on the inputs and weights alone)."""
    built = _SHARED.setdefault(encoder, [])
    for fixed in built:
        if fixed.matches(xs):
            return fixed
    fixed = FixedInputs(encoder, xs)
    built.append(fixed)
    del built[:-_SHARED_PER_ENCODER]
    return fixed


def declares_fixed_inputs(env: Any) -> bool:
    """Whether ``env`` (an env or a vector env, wrapped or not) gives its examples at the same inputs at
    every reset: its ``example_inputs`` attribute is ``"fixed"`` (``fe/TagPO-*``'s option)."""
    if hasattr(env, "get_attr") and hasattr(env, "num_envs"):
        try:
            values = env.get_attr("example_inputs")
        except AttributeError:
            return False
        return all(value == "fixed" for value in values)
    return getattr(getattr(env, "unwrapped", env), "example_inputs", None) == "fixed"


def _weights_version(encoder: FunctionEncoder) -> tuple[int, ...]:
    """The in-place modification counters of every weight and statistic: any change moves one."""
    return tuple(t._version for t in (*encoder.parameters(), *encoder.buffers()))


def _equal(a: Any, b: Any) -> bool:
    if tuple(a.shape) != tuple(b.shape) or isinstance(a, torch.Tensor) != isinstance(b, torch.Tensor):
        return False
    return bool((a == b).all())
