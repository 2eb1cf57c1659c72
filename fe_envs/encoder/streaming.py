"""Coefficients from a stream of data points, in constant memory."""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from threadpoolctl import ThreadpoolController

if TYPE_CHECKING:
    from fe_envs.encoder.model import FunctionEncoder


class StreamingCoefficients:
    """Accumulates data on one function and gives its coefficients at any time.

    After any sequence of updates, ``coefficients`` equals ``encoder.compute_coefficients`` on all points
    seen so far, without keeping them: inner product keeps the running sum Σ_i g(x_i)ᵀ f(x_i); least
    squares keeps that and the running Gram matrix Σ_i g(x_i)ᵀ g(x_i), and solves
    c = (G/d + λI)⁻¹ (b/d) when asked. Memory is O(k²) (O(m·k²) for ``per_output``) plus a buffer of at
    most ``buffer_size`` raw points: single points are buffered and pushed through the basis network in
    one batch, since a one-point forward pass costs about as much as a batch of hundreds.

    Args:
        encoder: the function encoder whose basis the coefficients are in.
        method: coefficient method (default: the encoder's).
        buffer_size: raw points held before a batched forward pass.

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
    ) -> None:
        if buffer_size < 1:
            raise ValueError(f"buffer_size must be >= 1, got {buffer_size}")
        self.encoder = encoder
        self.method = encoder._method(method)
        self.buffer_size = int(buffer_size)
        n, m = encoder.input_dim, encoder.output_dim
        self._buffer_x = np.empty((self.buffer_size, n), dtype=np.float32)
        self._buffer_y = np.empty((self.buffer_size, m), dtype=np.float32)
        self._diagonal = np.arange(encoder.n_basis)
        self._weights_version: tuple | None = None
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
        self._n_buffered = 0
        self.count = 0

    @property
    def _needs_gram(self) -> bool:
        return self.method == "least_squares"

    def update(self, xs: Any, ys: Any) -> None:
        """Adds points: xs (d, n) and ys (d, m), any d >= 1 (a single point is (1, n)/(1, m))."""
        xs_a = np.asarray(xs.detach().cpu() if isinstance(xs, torch.Tensor) else xs, np.float32)
        ys_a = np.asarray(ys.detach().cpu() if isinstance(ys, torch.Tensor) else ys, np.float32)
        n, m = self.encoder.input_dim, self.encoder.output_dim
        if xs_a.ndim != 2 or xs_a.shape[1] != n or ys_a.ndim != 2 or ys_a.shape[1] != m:
            raise ValueError(
                f"update expects xs of shape (d, {n}) and ys of shape (d, {m}); "
                f"got {xs_a.shape} and {ys_a.shape}"
            )
        if xs_a.shape[0] != ys_a.shape[0]:
            raise ValueError(f"xs has {xs_a.shape[0]} points but ys has {ys_a.shape[0]}")
        if not (np.isfinite(xs_a).all() and np.isfinite(ys_a).all()):
            raise ValueError("update got NaN or inf in xs or ys; no points were added")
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
            self._flush()
            if self.count == 0:
                raise ValueError("no points seen yet: call update first (or use a prior)")
            b = self._b_sum / self.count
            if not self._needs_gram:
                return b.astype(np.float32)
            # c = (G + λI)⁻¹ b with the running means G = Σ gᵀg / d and b = Σ gᵀy / d.
            system = self._g_sum / self.count
            system[..., self._diagonal, self._diagonal] += self.encoder.config["regularization"]
            try:
                c = np.linalg.solve(system, b[..., None])[..., 0]
            except np.linalg.LinAlgError:  # singular: possible only with regularization = 0
                c = (np.linalg.pinv(system) @ b[..., None])[..., 0]
            return c.astype(np.float32)

    def _flush(self) -> None:
        if self._n_buffered:
            n = self._n_buffered
            self._n_buffered = 0
            self._accumulate(self._buffer_x[:n], self._buffer_y[:n])

    def _accumulate(self, xs: np.ndarray, ys: np.ndarray) -> None:
        if self._numpy_nets is None:
            b, gram = self._sums_torch(xs, ys)
        else:
            b, gram = self._sums_numpy(xs, ys)
        self._b_sum += b
        if gram is not None:
            self._g_sum += gram

    def _sums_numpy(self, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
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
        return self._sums(g, ys_n, np)

    @torch.no_grad()
    def _sums_torch(self, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        encoder = self.encoder
        xs_t = torch.from_numpy(np.ascontiguousarray(xs, dtype=np.float32)).to(encoder.device)
        ys_t = torch.from_numpy(np.ascontiguousarray(ys, dtype=np.float32)).to(encoder.device)
        xs_n = encoder.normalize_x(xs_t)
        ys_n = ys_t / encoder.y_scale - encoder.average(xs_n)
        b, gram = self._sums(encoder.basis(xs_n), ys_n, torch)
        return b.cpu().numpy(), None if gram is None else gram.cpu().numpy()

    def _sums(self, g: Any, ys_n: Any, xp: Any) -> tuple[Any, Any]:
        """Σ gᵀy and Σ gᵀg of g (d, m, k) and ys_n (d, m), in numpy or torch (``xp``).

        Sums, not means (so batches of any size add up exactly), as plain matrix products: a batch's
        sums are formed in float32 and accumulated in float64.
        """
        if self.encoder.layout == "shared":
            flat = g.reshape(-1, g.shape[-1])  # (d·m, k)
            b = flat.T @ ys_n.reshape(-1)
            gram = flat.T @ flat if self._g_sum is not None else None
        else:
            per_output = g.transpose(1, 2, 0) if xp is np else g.permute(1, 2, 0)  # (m, k, d)
            b = (per_output @ ys_n.T[..., None])[..., 0]  # (m, k)
            gram = per_output @ per_output.swapaxes(1, 2) if self._g_sum is not None else None
        return b, gram


@functools.cache
def _blas_libraries() -> tuple[Any, ...]:
    # Found once (milliseconds); numpy's BLAS is loaded by then, since this module imports numpy.
    return tuple(ThreadpoolController().select(user_api="blas").lib_controllers)


@contextlib.contextmanager
def _single_threaded_blas() -> Iterator[None]:
    """BLAS (and LAPACK) on one thread for a block, then as it was.

    Products and solves this small gain nothing from threads, and where cores are shared (several env
    workers, a training process) threaded BLAS was 60x slower here (25 points through the shipped
    cheetah basis: 30 ms against 0.5 ms on one thread). Set directly rather than with
    ``threadpoolctl.threadpool_limits``, which costs 40 µs a call.
    """
    libraries = _blas_libraries()
    before = [library.num_threads for library in libraries]
    for library in libraries:
        library.set_num_threads(1)
    try:
        yield
    finally:
        for library, threads in zip(libraries, before, strict=True):
            library.set_num_threads(threads)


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
