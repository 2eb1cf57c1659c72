"""Coefficients from a stream of data points, in constant memory."""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from threadpoolctl import ThreadpoolController

if TYPE_CHECKING:
    from fe_envs.encoder.model import FunctionEncoder

_add = np.add.reduce  # the ufunc itself: ndarray.sum's Python wrapper costs more than a few points' sum


class StreamingCoefficients:
    """Accumulates data on one function and gives its coefficients at any time.

    After any sequence of updates, ``coefficients`` equals ``encoder.compute_coefficients`` on all points
    seen so far, without keeping them: inner product keeps the running sum Σ_i g(x_i)ᵀ f(x_i); least
    squares keeps that and the running Gram matrix Σ_i g(x_i)ᵀ g(x_i), and solves
    c = (G/d + λI)⁻¹ (b/d) when asked. Memory is O(k²) (O(m·k²) for ``per_output``) plus a buffer of at
    most ``buffer_size`` raw points: single points are buffered and pushed through the basis network in
    one batch, since a one-point forward pass costs about as much as a batch of hundreds.

    With ``forgetting`` β < 1 it is recursive least squares with a forgetting factor: the point seen t
    points ago weighs β^t, so the coefficients follow a function that changes within a stream (after a
    change the old function's weight halves every ln 2 / ln(1/β) points: 69 at β = 0.99). The sums are
    kept weighted, c = (G_β/n_β + λI)⁻¹ (b_β/n_β) with n_β = Σ β^t, and solved by Cholesky when asked:
    the same estimate as the covariance-update form of RLS, without its loss of symmetry and positive
    definiteness in float arithmetic. β = 1 is the plain stream above, exactly.

    For least squares, ``standard_errors`` holds each coefficient's standard deviation under the linear
    model, σ² diag((G_β + n_β λ I)⁻¹), with σ² the weighted residual variance of the current fit, and
    ``residual`` that fit's weighted RMS error: large when the recent points lie outside the basis's span.

    Args:
        encoder: the function encoder whose basis the coefficients are in.
        method: coefficient method (default: the encoder's).
        buffer_size: raw points held before a batched forward pass.
        forgetting: β in (0, 1], the weight ratio of a point to the one after it (1: never forget).

    Example:
        >>> import numpy as np, torch
        >>> from fe_envs.encoder import FunctionEncoder, StreamingCoefficients
        >>> _ = torch.manual_seed(0)
        >>> encoder = FunctionEncoder(1, 1, n_basis=4, hidden_size=16, n_layers=1)
        >>> xs = np.linspace(-1, 1, 10, dtype=np.float32)[:, None]
        >>> stream = StreamingCoefficients(encoder)
        >>> for x in xs:
        ...     stream.update(x[None], 3 * x[None])
        >>> np.allclose(stream.coefficients, encoder.compute_coefficients(xs, 3 * xs), atol=1e-4)
        True
    """

    def __init__(
        self,
        encoder: FunctionEncoder,
        *,
        method: str | None = None,
        buffer_size: int = 256,
        forgetting: float = 1.0,
    ) -> None:
        if buffer_size < 1:
            raise ValueError(f"buffer_size must be >= 1, got {buffer_size}")
        if not (isinstance(forgetting, int | float) and 0.0 < forgetting <= 1.0):
            raise ValueError(f"forgetting must be a number in (0, 1]; received {forgetting!r}")
        self.forgetting = float(forgetting)
        self.encoder = encoder
        self.method = encoder._method(method)
        self.buffer_size = int(buffer_size)
        n, m = self._dims = encoder.input_dim, encoder.output_dim
        self._buffer_x = np.empty((self.buffer_size, n), dtype=np.float32)
        self._buffer_y = np.empty((self.buffer_size, m), dtype=np.float32)
        self._diagonal = np.arange(encoder.n_basis)
        self._weights_version: tuple | None = None
        self._weights_of: tuple[int, np.ndarray, float] | None = None  # (d, weights, their sum)
        self.reset()

    def reset(self) -> None:
        """Forgets every point (a new function, e.g. a new episode)."""
        # A copy of the weights, retaken only when a tensor changed (trained, loaded or moved) since the
        # last: a new function per 50-step tag episode would otherwise copy the basis every episode.
        version = tuple(
            (t.data_ptr(), t._version) for t in (*self.encoder.parameters(), *self.encoder.buffers())
        )
        if version != getattr(self, "_weights_version", None):
            self._numpy_nets = _numpy_networks(self.encoder)
            self._weights_version = version
        k = self.encoder.n_basis
        lead = () if self.encoder.layout == "shared" else (self.encoder.output_dim,)
        # The sums live in numpy float64: a k × k solve there costs a fraction of torch's dispatch.
        self._b_sum = np.zeros((*lead, k))
        self._g_sum = np.zeros((*lead, k, k)) if self._needs_gram else None
        self._yy_sum = np.zeros(lead)  # Σ w |y|² (per output for per_output): the fit's residual
        self._weight = 0.0  # n_β = Σ w, the points' total weight (the count when nothing is forgotten)
        self._n_buffered = 0
        self.count = 0
        # The solve of the points so far, (c, system), and its residual sum, each made when first asked.
        self._solved: tuple | None = None
        self._rss: np.ndarray | None = None

    @property
    def _needs_gram(self) -> bool:
        return self.method == "least_squares"

    def update(self, xs: Any, ys: Any) -> None:
        """Adds points: xs (d, n) and ys (d, m), any d >= 1 (a single point is (1, n)/(1, m))."""
        xs_a = np.asarray(xs.detach().cpu() if isinstance(xs, torch.Tensor) else xs, np.float32)
        ys_a = np.asarray(ys.detach().cpu() if isinstance(ys, torch.Tensor) else ys, np.float32)
        n, m = self._dims
        if xs_a.ndim != 2 or xs_a.shape[1] != n or ys_a.ndim != 2 or ys_a.shape[1] != m:
            raise ValueError(
                f"update expects xs of shape (d, {n}) and ys of shape (d, {m}); "
                f"got {xs_a.shape} and {ys_a.shape}"
            )
        if xs_a.shape[0] != ys_a.shape[0]:
            raise ValueError(f"xs has {xs_a.shape[0]} points but ys has {ys_a.shape[0]}")
        # Summed in float64, finite float32 values cannot overflow: the sum is finite exactly when every
        # value is (a NaN or inf makes it NaN or inf), at one reduction an array, not two.
        if not math.isfinite(
            float(_add(xs_a, axis=None, dtype=np.float64)) + float(_add(ys_a, axis=None, dtype=np.float64))
        ):
            raise ValueError("update got NaN or inf in xs or ys; no points were added")
        self._solved = self._rss = None
        if xs_a.shape[0] >= self.buffer_size:
            with _single_threaded_blas():
                self._flush()
                self._accumulate(xs_a, ys_a)
            self.count += xs_a.shape[0]
            return
        if self._n_buffered + xs_a.shape[0] > self.buffer_size:
            with _single_threaded_blas():
                self._flush()
        end = self._n_buffered + xs_a.shape[0]
        self._buffer_x[self._n_buffered : end] = xs_a
        self._buffer_y[self._n_buffered : end] = ys_a
        self._n_buffered = end
        self.count += xs_a.shape[0]

    @property
    def coefficients(self) -> np.ndarray:
        """The coefficients of all points seen, shape ``encoder.coefficient_shape``."""
        with _single_threaded_blas():
            return self._solve()[0].astype(np.float32)

    @property
    def standard_errors(self) -> np.ndarray:
        """Each coefficient's standard deviation (least squares), shape ``encoder.coefficient_shape``.

        σ² diag((G_β + n_β λ I)⁻¹): the linear model's covariance at the current fit, σ² its weighted
        residual variance over n_β·m − k degrees of freedom (n_β − k per output for ``per_output``).

        Raises:
            ValueError: for the inner product, which has no such model, or with no points yet.
        """
        if not self._needs_gram:
            raise ValueError("standard_errors needs method='least_squares' (the inner product has no fit)")
        with _single_threaded_blas():
            _, system = self._solve()
            rss = self._residual()
            per_point = 1 if self.encoder.layout == "per_output" else self.encoder.output_dim
            dof = max(self._weight * per_point - self.encoder.n_basis, 1e-12)
            precision = system * self._weight  # G_β + n_β λ I
            try:  # symmetric positive definite whenever λ > 0: an inverse, not an eigendecomposition
                diagonal = np.diagonal(np.linalg.inv(precision), axis1=-2, axis2=-1)
            except np.linalg.LinAlgError:  # singular: possible only with regularization = 0
                diagonal = np.diagonal(np.linalg.pinv(precision, hermitian=True), axis1=-2, axis2=-1)
            return np.sqrt(np.maximum(rss / dof, 0.0)[..., None] * diagonal).astype(np.float32)

    @property
    def residual(self) -> float:
        """The weighted RMS error of the current fit on the points (recent ones weigh most with β < 1)."""
        if not self._needs_gram:
            raise ValueError("residual needs method='least_squares'")
        with _single_threaded_blas():
            rss = self._residual()
            return float(np.sqrt(max(float(np.sum(rss)), 0.0) / (self._weight * self.encoder.output_dim)))

    def _solve(self) -> tuple[np.ndarray, np.ndarray | None]:
        """(c, the normalised system G_β/n_β + λI; None for the inner product), solved once for the points
        so far: coefficients, standard_errors and residual after the same updates share one solve.
        Callers must not modify the arrays."""
        if self._solved is None:
            self._solved = self._solve_now()
        return self._solved

    def _residual(self) -> np.ndarray:
        """The current fit's residual sum (``_residual_sum`` of ``_solve``'s c), computed once for it."""
        if self._rss is None:
            self._rss = self._residual_sum(self._solve()[0])
        return self._rss

    def _solve_now(self) -> tuple[np.ndarray, np.ndarray | None]:
        self._flush()
        if self.count == 0:
            raise ValueError("no points seen yet: call update first (or use a prior)")
        b = self._b_sum / self._weight
        if not self._needs_gram:
            return b, None
        # c = (G + λI)⁻¹ b with the running (weighted) means G = Σ w gᵀg / n_β and b = Σ w gᵀy / n_β.
        system = self._g_sum / self._weight
        system[..., self._diagonal, self._diagonal] += self.encoder.config["regularization"]
        try:
            c = np.linalg.solve(system, b[..., None])[..., 0]
        except np.linalg.LinAlgError:  # singular: possible only with regularization = 0
            c = (np.linalg.pinv(system) @ b[..., None])[..., 0]
        return c, system

    def _residual_sum(self, c: np.ndarray) -> np.ndarray:
        """Σ w |y − g c|² = Σ w |y|² − 2 cᵀ b_sum + cᵀ G_sum c (per output for ``per_output``)."""
        fitted = np.einsum("...k,...kj,...j->...", c, self._g_sum, c)
        return self._yy_sum - 2 * np.einsum("...k,...k->...", c, self._b_sum) + fitted

    def _flush(self) -> None:
        if self._n_buffered:
            n = self._n_buffered
            self._n_buffered = 0
            self._accumulate(self._buffer_x[:n], self._buffer_y[:n])

    def _accumulate(self, xs: np.ndarray, ys: np.ndarray) -> None:
        d = len(xs)
        weights = None
        if self.forgetting < 1.0:
            # The batch's points in order: the last weighs 1, the one before β, ...; older sums decay by β^d.
            weights, total = self._batch_weights(d)
            decay = self.forgetting**d
            self._b_sum *= decay
            self._yy_sum *= decay
            if self._g_sum is not None:
                self._g_sum *= decay
            self._weight = self._weight * decay + total
        else:
            self._weight += d
        if self._numpy_nets is None:
            b, gram, yy = self._sums_torch(xs, ys, weights)
        else:
            b, gram, yy = self._sums_numpy(xs, ys, weights)
        self._b_sum += b
        self._yy_sum += yy
        if gram is not None:
            self._g_sum += gram

    def _batch_weights(self, d: int) -> tuple[np.ndarray, float]:
        """(β^(d-1), ..., β, 1) as float32 and their float64 sum, kept for the last batch size (an online
        wrapper flushes batches of one size, so they are computed once, not at every flush)."""
        if self._weights_of is None or self._weights_of[0] != d:
            weights = self.forgetting ** np.arange(d - 1, -1, -1, dtype=np.float64)
            self._weights_of = (d, weights.astype(np.float32), float(weights.sum()))
        return self._weights_of[1], self._weights_of[2]

    def _sums_numpy(self, xs: np.ndarray, ys: np.ndarray, weights: np.ndarray | None) -> tuple:
        # The torch path's maths in numpy: for the tens of points an online wrapper pushes at a time,
        # torch's per-operation dispatch costs more than the arithmetic. It also keeps a forked worker
        # (an async vector env) out of torch's thread pool.
        encoder, (basis_net, average_net, x_mean, x_std, y_scale) = self.encoder, self._numpy_nets
        xs_n = (xs - x_mean) / x_std
        ys_n = ys / y_scale
        if average_net is not None:
            ys_n = ys_n - _run_numpy(average_net, xs_n, encoder.config["activation"])
        g = _run_numpy(basis_net, xs_n, encoder.config["activation"]).reshape(
            len(xs), encoder.output_dim, encoder.n_basis
        )
        return self._sums(g, ys_n, weights)

    @torch.no_grad()
    def _sums_torch(self, xs: np.ndarray, ys: np.ndarray, weights: np.ndarray | None) -> tuple:
        encoder = self.encoder
        xs_t = torch.from_numpy(np.ascontiguousarray(xs, dtype=np.float32)).to(encoder.device)
        ys_t = torch.from_numpy(np.ascontiguousarray(ys, dtype=np.float32)).to(encoder.device)
        xs_n = encoder.normalize_x(xs_t)
        ys_n = ys_t / encoder.y_scale - encoder.average(xs_n)
        return self._sums(encoder.basis(xs_n).cpu().numpy(), ys_n.cpu().numpy(), weights)

    def _sums(
        self, g: np.ndarray, ys_n: np.ndarray, weights: np.ndarray | None = None
    ) -> tuple[Any, Any, Any]:
        """Σ w gᵀy, Σ w gᵀg and Σ w |y|² of g (d, m, k) and ys_n (d, m) (w = 1 when ``weights`` is None),
        in numpy (a batch from the torch path arrives converted).

        Sums, not means (so batches of any size add up exactly), as plain matrix products: a batch's
        sums are formed in float32 and accumulated in float64.
        """
        w = weights  # float32 (the batch's sums are formed in float32)
        need_fit = self._g_sum is not None  # the Gram matrix and Σ w |y|² serve least squares only
        if self.encoder.layout == "shared":
            flat = g.reshape(-1, g.shape[-1])  # (d·m, k)
            y = ys_n.reshape(-1)
            w_flat = None if w is None else np.repeat(w, g.shape[1])
            weighted = flat if w_flat is None else flat * w_flat[:, None]
            b = weighted.T @ y
            gram = weighted.T @ flat if need_fit else None
            yy = ((y * y).sum() if w_flat is None else (w_flat * y * y).sum()) if need_fit else 0.0
        else:
            per_output = g.transpose(1, 2, 0)  # (m, k, d)
            weighted = per_output if w is None else per_output * w
            b = (weighted @ ys_n.T[..., None])[..., 0]  # (m, k)
            gram = weighted @ per_output.swapaxes(1, 2) if need_fit else None
            squares = ys_n * ys_n if w is None else w[:, None] * ys_n * ys_n
            yy = squares.sum(axis=0) if need_fit else 0.0
        return b, gram, yy


@functools.cache
def _blas_libraries() -> tuple[Any, ...]:
    # Found once (milliseconds); numpy's BLAS is loaded by then, since this module imports numpy.
    return tuple(ThreadpoolController().select(user_api="blas").lib_controllers)


class _SingleThreadedBlas:
    """BLAS (and LAPACK) on one thread for a block, then as it was.

    Products and solves this small gain nothing from threads, and where cores are shared (several env
    workers, a training process) threaded BLAS was 60x slower here (25 points through the shipped
    cheetah basis: 30 ms against 0.5 ms on one thread). Set directly rather than with
    ``threadpoolctl.threadpool_limits``, which costs 40 µs a call; nothing is set where every library
    is on one thread already (``OMP_NUM_THREADS=1``, or inside another such block). A class rather than
    ``contextlib.contextmanager``: its generator cost more than the block it guards, several times
    per re-solve. Not reentrant per instance: use one per block (``_single_threaded_blas()``).
    """

    __slots__ = ("_before",)

    def __enter__(self) -> None:
        libraries = _blas_libraries()
        before = [library.num_threads for library in libraries]
        if any(threads != 1 for threads in before):
            for library in libraries:
                library.set_num_threads(1)
            self._before = before
        else:
            self._before = None

    def __exit__(self, *exc: object) -> None:
        if self._before is not None:
            for library, threads in zip(_blas_libraries(), self._before, strict=True):
                library.set_num_threads(threads)


def _single_threaded_blas() -> _SingleThreadedBlas:
    """A block with BLAS on one thread (see ``_SingleThreadedBlas``)."""
    return _SingleThreadedBlas()


def _numpy_networks(encoder: FunctionEncoder) -> tuple | None:
    """Numpy copies of the encoder's weights and statistics, or None where the numpy path cannot run."""
    if encoder.config["activation"] not in _NUMPY_ACTIVATIONS:
        return None

    def view(tensor: torch.Tensor) -> np.ndarray:
        return tensor.detach().cpu().numpy()

    def layers(net: torch.nn.Sequential | None) -> list[tuple[np.ndarray, np.ndarray]] | None:
        if net is None:
            return None
        # Weights as contiguous (in, out): BLAS on the transposed (out, in) view was 100x slower here
        # (OpenBLAS, 5 points, a busy machine).
        return [
            (np.ascontiguousarray(view(m.weight).T), view(m.bias).copy())
            for m in net
            if isinstance(m, torch.nn.Linear)
        ]

    return (
        layers(encoder.basis_net),
        layers(encoder.average_net),
        view(encoder.x_mean).copy(),
        view(encoder.x_std).copy(),
        view(encoder.y_scale).copy(),
    )


def _elu(h: np.ndarray) -> np.ndarray:
    return np.where(h > 0, h, np.expm1(np.minimum(h, 0)))


def _silu(h: np.ndarray) -> np.ndarray:
    return h / (1 + np.exp(-h))


_NUMPY_ACTIVATIONS = {"relu": lambda h: np.maximum(h, 0, out=h), "tanh": np.tanh, "elu": _elu, "silu": _silu}


def _run_numpy(layers: list[tuple[np.ndarray, np.ndarray]], h: np.ndarray, activation: str) -> np.ndarray:
    """The MLP ``mlp`` builds (Linear, activation, ..., Linear), evaluated in numpy float32."""
    act = _NUMPY_ACTIVATIONS[activation]
    for i, (weight_t, bias) in enumerate(layers):
        h = h @ weight_t
        h += bias
        if i < len(layers) - 1:
            h = act(h)
    return h
