"""The pixels' projections on the basis, q = [a, b_1..b_J]^T r (``_kernels.project_pixel``).

The reference is the definition written out in Python: each frame's product added in order
within runs of ``PROJECT_BLOCK`` frames, the runs' sums added in order. The kernel must give it
bit for bit (the same float64 operations in the same order), whatever the number of frames
(a partial last run, fewer frames than one run) and of basis columns; and agree with a
differently ordered sum (``np.einsum``) to rounding.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pocketrefl.reconstruct import _kernels


def project_naive(XT: np.ndarray, r: np.ndarray) -> np.ndarray:
    """q[j, c] = sum_t XT[t, j] r[t, c], in runs of PROJECT_BLOCK frames, in Python floats."""
    T, J1 = XT.shape
    B = _kernels.PROJECT_BLOCK
    q = np.zeros((J1, 3))
    for j in range(J1):
        for c in range(3):
            total = 0.0
            for t0 in range(0, T, B):
                run = 0.0
                for t in range(t0, min(T, t0 + B)):
                    run += float(XT[t, j]) * float(r[t, c])
                total += run
            q[j, c] = total
    return q


@settings(max_examples=30, deadline=None)
@given(
    T=st.integers(1, 3 * _kernels.PROJECT_BLOCK + 5),
    J1=st.integers(1, 30),
    seed=st.integers(0, 2**31 - 1),
)
def test_projection_is_the_blocked_sum_bit_for_bit(T, J1, seed):
    rng = np.random.default_rng(seed)
    XT = rng.standard_normal((T, J1))
    r = rng.random((T, 3)) * 10.0 ** rng.uniform(-6, 2)
    q = np.empty((J1, 3))
    _kernels.project_pixel(XT, r, q)
    np.testing.assert_array_equal(q, project_naive(XT, r))


def test_chunk_is_the_pixel_kernel_and_agrees_with_einsum():
    rng = np.random.default_rng(3)
    P, T, J1 = 37, 900, 24
    XT = rng.random((T, J1))
    Rc = rng.random((P, T, 3))
    Q = np.empty((P, J1, 3))
    _kernels.project_chunk(XT, Rc, Q)
    for p in (0, 17, P - 1):
        q = np.empty((J1, 3))
        _kernels.project_pixel(XT, Rc[p], q)
        np.testing.assert_array_equal(Q[p], q)
    expect = np.einsum("tj,ptc->pjc", XT, Rc)
    # 900 positive terms summed in runs of 32: relative error a few 1e-15
    np.testing.assert_allclose(Q, expect, rtol=1e-13, atol=0)
