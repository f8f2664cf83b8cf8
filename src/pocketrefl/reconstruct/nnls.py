"""Non-negative least squares (Lawson-Hanson) for the reconstruction (Eqs. 14 and 16).

The solver works in *Gram form*: it only needs ``G = A^T A``, ``h = A^T y`` and ``y^T y``, which is
what makes the per-pixel reconstruction cheap (one chart Gram matrix, one GEMM of projections;
see :mod:`pocketrefl.reconstruct.solve`). A dense entry point :func:`nnls` mirrors
``scipy.optimize.nnls``.

Notes
-----
Forming ``A^T A`` squares the condition number; for the reconstruction's small systems
(k + 1 <= 13 columns of smooth lobes) that is harmless. Columns whose part orthogonal to the
current passive set is below 1e-6 of their norm are treated as dependent and never enter the
passive set together (so rank-deficient problems return *a* minimiser; the fitted values ``A u``
and the residual are unique, the weights need not be).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pocketrefl._shared.errors import InputError, ShapeError
from pocketrefl._shared.gpu import resolve_device
from pocketrefl._shared.validation import finite

from . import _kernels

__all__ = ["nnls", "nnls_gram", "nnls_gram_batch"]


def _scratch(n: int) -> tuple[NDArray[np.float64], ...]:
    return (
        np.empty((n, n)),
        np.empty(n),
        np.empty(n),
        np.empty(n),
        np.empty(n, dtype=np.int64),
        np.empty(n, dtype=np.int64),
    )


def nnls_gram(
    G: ArrayLike, h: ArrayLike, yty: float | None = None
) -> tuple[NDArray[np.float64], float]:
    """Solve ``min_{u >= 0} ||y - A u||^2`` from its normal equations (Lawson-Hanson).

    Parameters
    ----------
    G : array_like, shape (n, n)
        Gram matrix ``A^T A`` (symmetric positive semi-definite).
    h : array_like, shape (n,)
        ``A^T y``.
    yty : float, optional
        ``y^T y``; needed for the residual. If omitted the returned residual is
        ``||y - A u||^2 - ||y||^2 = -2 h.u + u.G u`` (the objective up to a constant).

    Returns
    -------
    u : ndarray, shape (n,)
        Non-negative minimiser.
    residual_sq : float
        ``||y - A u||^2`` (clipped at 0 when ``yty`` is given).
    """
    Ga = np.ascontiguousarray(np.asarray(G, dtype=np.float64))
    ha = np.ascontiguousarray(np.asarray(h, dtype=np.float64))
    if Ga.ndim != 2 or Ga.shape[0] != Ga.shape[1]:
        raise ShapeError("G", "(n, n)", Ga.shape)
    n = Ga.shape[0]
    if ha.shape != (n,):
        raise ShapeError("h", f"({n},)", ha.shape)
    finite(Ga, "G")
    finite(ha, "h")
    if yty is None:
        # y.y >= max_j h_j^2 / G_jj (Cauchy-Schwarz): a stand-in for the tolerance scale
        d = np.diag(Ga)
        pos = d > 0
        proxy = float(np.max(ha[pos] ** 2 / d[pos], initial=0.0))
        x = np.empty(n)
        _kernels.nnls_gram_core(Ga, ha, proxy, x, *_scratch(n))
        return x, float(x @ Ga @ x - 2.0 * ha @ x)
    yty = float(yty)
    if not np.isfinite(yty) or yty < 0:
        raise InputError("yty = y.y must be finite and non-negative", field="yty", value=yty)
    x = np.empty(n)
    res = _kernels.nnls_gram_core(Ga, ha, yty, x, *_scratch(n))
    return x, float(res)


def nnls_gram_batch(
    G: ArrayLike, h: ArrayLike, yty: ArrayLike, *, device: str = "cpu"
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Batched :func:`nnls_gram` (parallel over problems).

    Parameters
    ----------
    G : array_like, shape (N, n, n)
    h : array_like, shape (N, n)
    yty : array_like, shape (N,)
    device : str
        ``"cpu"``, ``"gpu"`` or ``"auto"`` (:data:`pocketrefl._shared.gpu.DEVICES`): on the GPU
        one thread per problem runs the same solver (:mod:`pocketrefl.reconstruct._cuda`); its
        results are the CPU's up to the rounding of its fused multiply-adds.

    Returns
    -------
    u : ndarray, shape (N, n)
    residual_sq : ndarray, shape (N,)
    """
    Ga = np.ascontiguousarray(np.asarray(G, dtype=np.float64))
    if Ga.ndim != 3 or Ga.shape[1] != Ga.shape[2]:
        raise ShapeError("G", "(N, n, n)", Ga.shape)
    N, n = Ga.shape[:2]
    ha = np.ascontiguousarray(np.asarray(h, dtype=np.float64))
    if ha.shape != (N, n):
        raise ShapeError("h", f"({N}, {n})", ha.shape)
    ya = np.ascontiguousarray(np.asarray(yty, dtype=np.float64))
    if ya.shape != (N,):
        raise ShapeError("yty", f"({N},)", ya.shape)
    finite(Ga, "G")
    finite(ha, "h")
    finite(ya, "yty")
    x = np.empty((N, n))
    res = np.empty(N)
    if resolve_device(device) == "gpu":
        from ._cuda import nnls_gram_batch_gpu

        nnls_gram_batch_gpu(Ga, ha, ya, x, res)
    else:
        _kernels.nnls_gram_batch(Ga, ha, ya, x, res)
    return x, res


def nnls(A: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.float64], float]:
    """Dense NNLS ``min_{u >= 0} ||y - A u||``, like ``scipy.optimize.nnls``.

    Forms ``A^T A`` and ``A^T y`` and calls the Gram-form Lawson-Hanson solver.

    Parameters
    ----------
    A : array_like, shape (m, n)
    y : array_like, shape (m,)

    Returns
    -------
    u : ndarray, shape (n,)
        Non-negative minimiser.
    rnorm : float
        ``||y - A u||`` (2-norm, not squared, as scipy returns it).
    """
    Aa = np.asarray(A, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    if Aa.ndim != 2:
        raise ShapeError("A", "(m, n)", Aa.shape)
    if ya.shape != (Aa.shape[0],):
        raise ShapeError("y", f"({Aa.shape[0]},)", ya.shape)
    finite(Aa, "A")
    finite(ya, "y")
    G = np.ascontiguousarray(Aa.T @ Aa)
    h = np.ascontiguousarray(Aa.T @ ya)
    x, res = nnls_gram(G, h, float(ya @ ya))
    # recompute the residual directly (better than the Gram-form expression)
    rnorm = float(np.linalg.norm(ya - Aa @ x))
    return x, rnorm
