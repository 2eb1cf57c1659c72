"""Coefficient solvers: from basis evaluations and function values to coefficients.

Shape letters: f functions, d data points, m output dimensions, k basis functions.
Basis evaluations ``g`` have shape (f, d, m, k): basis function k evaluated at point d, output dim m.

Two coefficient layouts:
- ``"shared"``: each basis function is vector-valued (R^n → R^m) with one coefficient, c has shape (f, k)
  and f̂(x) = Σ_k c_k g_k(x). Inner products sum over the output dimensions.
- ``"per_output"``: each output dimension has its own k scalar basis functions and coefficients, c has
  shape (f, m, k) and f̂_j(x) = Σ_k c_jk g_jk(x) (the layout of the paper's Half-Cheetah experiment).

The inner product of two functions is the Monte Carlo mean over the example points,
⟨u, v⟩ ≈ (1/d) Σ_i u(x_i)·v(x_i): the volume V of the paper's Eq. 4 is dropped, which is the same as
defining the inner product with a 1/V factor.
"""

from __future__ import annotations

import torch

LAYOUTS = ("shared", "per_output")
METHODS = ("least_squares", "inner_product")


def inner_product_sums(g: torch.Tensor, ys: torch.Tensor, layout: str) -> torch.Tensor:
    """Σ_i f(x_i)·g_k(x_i) over the d points: (f, k) for ``shared``, (f, m, k) for ``per_output``."""
    if layout == "shared":
        return torch.einsum("fdm,fdmk->fk", ys, g)
    return torch.einsum("fdm,fdmk->fmk", ys, g)


def gram_sums(g: torch.Tensor, layout: str) -> torch.Tensor:
    """Σ_i g_k(x_i)·g_l(x_i) over the d points: (f, k, k) for ``shared``, (f, m, k, k) for ``per_output``."""
    if layout == "shared":
        return torch.einsum("fdmk,fdml->fkl", g, g)
    return torch.einsum("fdmk,fdml->fmkl", g, g)


def inner_products(g: torch.Tensor, ys: torch.Tensor, layout: str) -> torch.Tensor:
    """⟨f, g_k⟩ for every basis function: (f, k) for ``shared``, (f, m, k) for ``per_output``."""
    return inner_product_sums(g, ys, layout) / g.shape[1]


def gram(g: torch.Tensor, layout: str) -> torch.Tensor:
    """Gram matrix G_kl = ⟨g_k, g_l⟩: (f, k, k) for ``shared``, (f, m, k, k) for ``per_output``."""
    return gram_sums(g, layout) / g.shape[1]


def solve_regularised(gram_matrix: torch.Tensor, b: torch.Tensor, regularization: float) -> torch.Tensor:
    """c = (G + λI)⁻¹ b, batched over every leading dimension of G (…, k, k) and b (…, k)."""
    # Values beyond about 1e19 square past float32's 3.4e38; the solvers then fail inside LAPACK.
    if not (bool(torch.isfinite(gram_matrix).all()) and bool(torch.isfinite(b).all())):
        raise ValueError(
            "the Gram matrix or the inner products <f, g_k> overflowed to inf or NaN: the basis outputs "
            "or the function values are too large for float32 (squares of values above ~1e19 overflow); "
            "rescale the data, or set the encoder's normalisation from data of this size"
        )
    k = gram_matrix.shape[-1]
    eye = torch.eye(k, dtype=gram_matrix.dtype, device=gram_matrix.device)
    # Cholesky is the fast path (G + λI is symmetric positive definite for λ > 0); the pseudo-inverse
    # covers λ = 0 with a singular G, where Cholesky fails: the minimum-norm solution, as the streaming
    # solver's. Not torch.linalg.lstsq: its CPU default (gelsy) gave answers that changed from call to
    # call on singular systems (torch 2.13), and CUDA's only driver (gels) assumes full rank.
    system = gram_matrix + regularization * eye
    factor, info = torch.linalg.cholesky_ex(system)
    if bool((info == 0).all()):
        return torch.cholesky_solve(b.unsqueeze(-1), factor).squeeze(-1)
    return (torch.linalg.pinv(system, hermitian=True) @ b.unsqueeze(-1)).squeeze(-1)


def coefficients(
    g: torch.Tensor, ys: torch.Tensor, *, method: str, layout: str, regularization: float
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Coefficients of the functions sampled in ``ys`` (f, d, m) in the basis ``g`` (f, d, m, k).

    ``inner_product`` is the paper's Eq. 4, c_k = ⟨f, g_k⟩, exact only for an orthonormal basis.
    ``least_squares`` minimises Σ_i |f(x_i) − f̂(x_i)|² + λ|c|², c = (G + λI)⁻¹ ⟨f, g⟩, exact for any basis.

    Returns:
        The coefficients, and the Gram matrix (None for ``inner_product``) for regularising training.
    """
    b = inner_products(g, ys, layout)
    if method == "inner_product":
        return b, None
    gram_matrix = gram(g, layout)
    return solve_regularised(gram_matrix, b, regularization), gram_matrix


def combine(g: torch.Tensor, coefficients: torch.Tensor, layout: str) -> torch.Tensor:
    """f̂(x) = Σ_k c_k g_k(x) (Eq. 5): basis (f, d, m, k) and coefficients → predictions (f, d, m)."""
    if layout == "shared":
        return torch.einsum("fdmk,fk->fdm", g, coefficients)
    return torch.einsum("fdmk,fmk->fdm", g, coefficients)
