"""Lawson-Hanson NNLS in Gram form vs ``scipy.optimize.nnls`` (the reference)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

from pocketrefl import InputError
from pocketrefl._shared.errors import ShapeError
from pocketrefl.reconstruct.nnls import nnls, nnls_gram, nnls_gram_batch

KINDS = ["generic", "rank_deficient", "ill_conditioned", "duplicate", "zero_solution", "tall"]


def make_problem(seed: int, m: int, n: int, kind: str) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(m, n))
    if kind == "rank_deficient":
        r = int(rng.integers(1, n + 1))
        A = rng.normal(size=(m, r)) @ rng.normal(size=(r, n))
    elif kind == "ill_conditioned":
        # condition number up to ~1e4: singular values log-spaced
        U, _ = np.linalg.qr(rng.normal(size=(max(m, n), max(m, n))))
        V, _ = np.linalg.qr(rng.normal(size=(n, n)))
        sv = np.logspace(0, -4, min(m, n))
        A = (U[:m, : min(m, n)] * sv) @ V[: min(m, n)]
        A *= 10.0 ** rng.uniform(-3, 3)
    elif kind == "duplicate":
        A[:, -1] = A[:, 0] * rng.uniform(0.5, 2.0)
    elif kind == "tall":
        A = np.abs(A) + 0.1 * rng.random((m, n))  # similar positive columns, like lobes
    y = rng.normal(size=m) * 10.0 ** rng.uniform(-2, 2)
    if kind == "zero_solution":
        # non-negative A, y in the negative cone: A^T y <= 0, so u = 0 is optimal (KKT)
        A = np.abs(A)
        y = -A @ rng.uniform(0.0, 1.0, n) - rng.uniform(0.0, 1.0, m)
    return A, y


def check_kkt(A, y, x, tol=1e-7):
    """Optimality of x for min ||y - A x||, x >= 0: x >= 0, w = A^T(y - Ax) <= 0, w_i x_i = 0."""
    assert np.all(x >= 0)
    w = A.T @ (y - A @ x)
    scale = np.linalg.norm(A, axis=0) * max(np.linalg.norm(y), np.linalg.norm(A @ x), 1e-300)
    assert np.all(w <= tol * scale + 1e-300), (w, scale)
    active = x > 0
    np.testing.assert_array_less(np.abs(w[active]), tol * scale[active] + 1e-300)


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    m=st.integers(1, 40),
    n=st.integers(1, 13),
    kind=st.sampled_from(KINDS),
)
def test_nnls_matches_scipy(seed, m, n, kind):
    A, y = make_problem(seed, m, n, kind)
    x, rnorm = nnls(A, y)
    xs, rs = scipy.optimize.nnls(A, y)
    ynorm = max(np.linalg.norm(y), 1e-300)
    # the fitted values A u (hence the residual) are unique even when u is not. The Gram form
    # squares the condition number (κ² ε ≈ 1e8 · 2.2e-16 for κ = 1e4), and an underdetermined
    # ill-conditioned system (m < n) has a singular Gram matrix on its passive sets: allow 1e-6
    # there; the reconstruction's systems (m ≈ 2700 ≫ n ≤ 13, κ ≲ 1e2) are far from this.
    tol = 1e-6 if kind == "ill_conditioned" and m < n else 1e-7
    assert abs(rnorm - rs) <= tol * ynorm
    np.testing.assert_allclose(A @ x, A @ xs, atol=1e-6 * ynorm)
    assert np.all(x >= 0)
    if kind == "zero_solution":
        np.testing.assert_array_equal(x, 0.0)
    if kind in ("generic", "tall") and m >= n + 2:
        # full column rank (almost surely) and well conditioned: unique minimiser
        if np.linalg.cond(A) < 1e3:
            np.testing.assert_allclose(x, xs, atol=1e-8 * (1 + np.abs(xs).max()))
            check_kkt(A, y, x)


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 13))
def test_gram_form_residual_and_objective(seed, n):
    A, y = make_problem(seed, 3 * n + 5, n, "generic")
    G, h, yty = A.T @ A, A.T @ y, float(y @ y)
    x, res2 = nnls_gram(G, h, yty)
    assert res2 == pytest.approx(np.sum((y - A @ x) ** 2), rel=1e-9, abs=1e-12 * yty)
    # without yty: the objective up to the constant ||y||^2
    x2, obj = nnls_gram(G, h)
    np.testing.assert_allclose(x2, x, rtol=1e-9, atol=1e-12)
    assert obj == pytest.approx(res2 - yty, rel=1e-8, abs=1e-10 * yty)


def test_batch_matches_single():
    rng = np.random.default_rng(1)
    N, n = 50, 9
    As = rng.normal(size=(N, 30, n))
    ys = rng.normal(size=(N, 30))
    G = np.einsum("pmi,pmj->pij", As, As)
    h = np.einsum("pmi,pm->pi", As, ys)
    yty = np.einsum("pm,pm->p", ys, ys)
    X, res = nnls_gram_batch(G, h, yty)
    for p in range(N):
        x, r = nnls_gram(G[p], h[p], yty[p])
        np.testing.assert_array_equal(X[p], x)
        assert res[p] == r
        xs, rs = scipy.optimize.nnls(As[p], ys[p])
        np.testing.assert_allclose(x, xs, atol=1e-9)


def test_degenerate_inputs():
    # zero matrix, zero right-hand side, zero column
    x, r = nnls(np.zeros((5, 3)), np.ones(5))
    np.testing.assert_array_equal(x, 0.0)
    assert r == pytest.approx(np.sqrt(5))
    x, r = nnls(np.ones((5, 3)), np.zeros(5))
    np.testing.assert_array_equal(x, 0.0)
    assert r == 0.0
    A = np.array([[1.0, 0.0, 2.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    y = np.array([1.0, 2.0, 3.0])
    x, r = nnls(A, y)
    xs, rs = scipy.optimize.nnls(A, y)
    np.testing.assert_allclose(x, xs, atol=1e-12)
    # exactly representable solution
    A = np.eye(4)[:, :3] + 0.1
    u = np.array([1.0, 0.0, 2.0])
    x, r = nnls(A, A @ u)
    np.testing.assert_allclose(x, u, atol=1e-12)
    assert r < 1e-12


def test_errors():
    with pytest.raises(ShapeError, match=r"\(n, n\)"):
        nnls_gram(np.ones((2, 3)), np.ones(2), 1.0)
    with pytest.raises(ShapeError):
        nnls_gram(np.eye(2), np.ones(3), 1.0)
    with pytest.raises(InputError, match="non-finite"):
        nnls(np.full((3, 2), np.nan), np.ones(3))
    with pytest.raises(InputError, match="yty"):
        nnls_gram(np.eye(2), np.ones(2), -1.0)
    with pytest.raises(ShapeError):
        nnls(np.ones((3, 2)), np.ones(4))
    with pytest.raises(ShapeError):
        nnls_gram_batch(np.ones((2, 3, 3)), np.ones((2, 3)), np.ones(3))


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 9),
    st.integers(0, 2**32 - 1),
    st.sampled_from(["random", "collinear", "zero column"]),
)
def test_ls_lower_bound_never_exceeds_the_nnls_residual(n, seed, kind):
    """``ls_lower_bound`` (the pruning bound of solve_pixels_kernel) is at most the NNLS
    residual (scipy's, and the Gram-form kernel's), equals the unconstrained least-squares
    residual less its margin where the columns are independent, and is 0 where they are not."""
    from pocketrefl.reconstruct._kernels import PRUNE_MARGIN, ls_lower_bound

    rng = np.random.default_rng(seed)
    A = rng.normal(size=(30, n)) * rng.uniform(0.1, 10.0, n)
    if kind == "collinear" and n > 1:
        A[:, -1] = 2.0 * A[:, 0]
    if kind == "zero column":
        A[:, rng.integers(n)] = 0.0
    y = rng.normal(size=30)
    G, h, yty = A.T @ A, A.T @ y, float(y @ y)
    lb = ls_lower_bound(G, h, yty, np.empty((n, n)), np.empty(n))
    _, r_scipy = scipy.optimize.nnls(A, y)
    _, r_gram = nnls_gram(G, h, yty)
    assert 0.0 <= lb <= r_scipy**2 * (1 + 1e-12) and lb <= r_gram
    degenerate = (kind == "collinear" and n > 1) or kind == "zero column"
    if degenerate:
        assert lb == 0.0
    else:
        ls = np.linalg.lstsq(A, y, rcond=None)[0]
        r_ls = float(np.sum((y - A @ ls) ** 2))
        np.testing.assert_allclose(lb, max(r_ls - PRUNE_MARGIN * yty, 0.0), atol=1e-9 * yty)
