"""Adapted dynamic time warping of Ren et al. 2011 (method.md section 5, Eqs. 8-10, Appendix).

A reference sequence p (length n, the one warped *to*) and a source q (length m, warped *from*)
are matched by a minimal monotone path from (1, 1) to (n, m) through the n x m grid. The
matching signals are the normalized sequences r-hat in [0, 1] (Eq. 7), produced by
:mod:`pocketrefl.calibrate`; the warp is then applied to the *calibrated* source (Eq. 10) and
resampled onto the reference's frame grid.

Exact rules (the paper's appendix, made precise; ``tests/naive/dtw_naive.py`` is the slow
reference version):

* **Local cost** (Eq. 9 / 20) of the step s that enters cell (i, j)::

      D_s(i, j) = (p_i^3 - q_j^3)^2 + lam * max(C_ins, C_del)

  with the counters *of that candidate step*: insertion (from (i-1, j), the reference advances
  alone) uses C_ins = C_ins[i-1, j] + 1, C_del = 0; deletion (from (i, j-1), the source advances
  alone) uses C_del = C_del[i, j-1] + 1, C_ins = 0; match (from (i-1, j-1)) uses 0, 0.
* **Choice**: E[i, j] = min over the allowed steps of E[predecessor] + D_s(i, j); ties go to
  match, then insertion, then deletion. The chosen step's counters are stored at (i, j), so
  C_ins / C_del count the sustained run of insertions / deletions on the best path into (i, j).
* **Match-only rule**: where the source q_j > tau * max(q), only the match step is allowed and
  both counters are 0 (the appendix's ``p[j] > tau`` read as the source value, as its text says).
* E[0, 0] = 0, E[i, 0] = E[0, j] = inf; the path is back-traced from (n, m) to (1, 1).
* **Band** (optional): a cell is allowed only if |i - j| <= max(band, |n - m|) (Sakoe-Chiba; the
  floor |n - m| keeps the corner reachable). ``band=None`` is the full search.
* **lam** defaults to 1% of the mean intensity of the normalized reference p:
  ``lam = 0.01 * mean(p)``; the same lam for every source aligned to that reference.

Indices returned by this module are 0-based (the paper's are 1-based).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from pocketrefl._shared.errors import InputError, ShapeError
from pocketrefl._shared.gpu import resolve_device
from pocketrefl._shared.validation import finite

from . import _kernels

__all__ = ["AlignResult", "default_lambda", "dtw_path", "warp_to_reference", "align_batch"]

#: Default fraction of the reference's mean intensity used as lam (method.md section 5).
LAMBDA_FRACTION = 0.01
#: Pixels per kernel call on the CPU when :func:`align_batch` reports progress.
CHUNK = 4096


@dataclass(frozen=True)
class AlignResult:
    """Sources warped onto the reference's frame grid (Eq. 10 of Ren et al. 2011).

    Attributes
    ----------
    warped
        (P, n, C) float32: the calibrated sources q-hat(t) = q(w_{q<-p}(t)), averaged where
        several source samples match one reference index.
    flags
        (P, n) bool: a warped sample is flagged if any source sample averaged into it was flagged
        (e.g. saturated); reconstruction drops flagged samples.
    positions
        (P, n) float32: w_{q<-p}(t), the mean 0-based source index matched to reference index t
        (the temporal distortion of Eq. 18 is sum_t (positions[t] - t)^2).
    cost
        (P,) float64: total path cost E[n, m].
    relaxed
        (P,) bool: True where no path obeys the match-only rule (tau) and the pixel was aligned
        without it.
    """

    warped: NDArray[np.float32]
    flags: NDArray[np.bool_]
    positions: NDArray[np.float32]
    cost: NDArray[np.float64]
    relaxed: NDArray[np.bool_]


def _signal(x: ArrayLike, name: str, ndim: int, expected: str) -> NDArray[np.floating]:
    a = np.asarray(x)
    if a.dtype not in (np.float32, np.float64):
        if a.dtype == np.bool_ or not np.issubdtype(a.dtype, np.number):
            raise InputError(f"{name} must be a real-valued array", field=name, value=a.dtype)
        if np.issubdtype(a.dtype, np.complexfloating):
            raise InputError(f"{name} must be real, not complex", field=name, value=a.dtype)
        a = a.astype(np.float64)
    if a.ndim != ndim:
        raise ShapeError(name, expected, a.shape)
    if a.size == 0:
        raise InputError(
            f"{name} is empty", field=name, value=a.shape, hint="Sequences need >= 1 frame"
        )
    a = np.ascontiguousarray(a)
    _check_finite(a, name)
    return a


def _check_finite(a: NDArray[np.floating], name: str) -> None:
    # a: C-contiguous float32 / float64; one parallel pass, no temporary (count_nonfinite);
    # the shared check raises (and words the error) only when something is off
    if _kernels.count_nonfinite(a.reshape(-1)):
        finite(a, name)


def _options(
    reference: NDArray[np.floating], m: int, lam: float | None, tau: float | None, band: int | None
) -> tuple[float, bool, float, int]:
    n = reference.shape[0]
    if lam is None:
        lam = default_lambda(reference)
    lam_f = _as_float(lam)
    if not np.isfinite(lam_f) or lam_f < 0:
        raise InputError(
            "lam (the scaling penalty of Eq. 9) must be finite and >= 0",
            field="lam",
            value=lam,
            hint="Leave it None for 1% of the reference's mean intensity",
        )
    tau_f = np.inf if tau is None else _as_float(tau)
    if np.isposinf(tau_f):
        use_tau, tau_f = False, 0.0
    else:
        if not np.isfinite(tau_f) or tau_f < 0:
            raise InputError(
                "tau (the match-only threshold, a fraction of the source maximum) must be a "
                "finite number >= 0, or None to disable the rule",
                field="tau",
                value=tau,
            )
        use_tau = True
    if band is None:
        width = max(n, m)
    else:
        if isinstance(band, bool) or not isinstance(band, int | np.integer) or band < 0:
            raise InputError(
                "band (half-width in frames) must be an integer >= 0 or None",
                field="band",
                value=band,
            )
        width = min(max(int(band), abs(n - m)), max(n, m))
    return lam_f, use_tau, tau_f, width


def _as_float(x: object) -> float:
    try:
        return float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return float("nan")  # reported by the caller's range check, with the value


def default_lambda(reference: ArrayLike) -> float:
    """Default scaling-penalty weight lam: 1% of the normalized reference's mean intensity.

    Parameters
    ----------
    reference
        (n,) the normalized reference p (Eq. 7 of Ren et al. 2011), values in [0, 1].

    Returns
    -------
    float
        ``0.01 * mean(p)`` (method.md section 5: "lam = 1% of the sequence's mean intensity").
    """
    p = np.asarray(reference, dtype=np.float64)
    return LAMBDA_FRACTION * float(np.mean(p))


def dtw_path(
    reference: ArrayLike,
    source: ArrayLike,
    *,
    lam: float | None = None,
    tau: float | None = 0.5,
    band: int | None = None,
) -> tuple[NDArray[np.int64], NDArray[np.int64], float]:
    """Adapted DTW path between a reference and a source (Eqs. 8-9 and Appendix, Ren et al. 2011).

    Parameters
    ----------
    reference
        (n,) normalized reference sequence p (Eq. 7), the one warped *to*; values in [0, 1].
    source
        (m,) normalized source sequence q (Eq. 7), the one warped *from*; values in [0, 1].
    lam
        Weight lam of the sustained insertion / deletion penalty (Eq. 9). Default
        ``0.01 * mean(reference)`` (:func:`default_lambda`).
    tau
        Match-only threshold tau as a fraction of ``max(source)`` (Appendix): where
        ``q_j > tau * max(q)`` only the diagonal step is allowed. ``None`` (or ``inf``)
        disables the rule.
    band
        Sakoe-Chiba half-width in frames: only cells with ``|i - j| <= max(band, |n - m|)`` are
        searched. ``None`` (default) is the paper's full search.

    Returns
    -------
    path_ref, path_src
        (h,) int64 0-based warp functions w_p, w_q: the path visits cells
        (path_ref[k], path_src[k]), from (0, 0) to (n - 1, m - 1), each step (1, 1), (1, 0) or
        (0, 1).
    total_cost
        E[n, m], the sum of the local costs D along the path (Eq. 8).

    Raises
    ------
    InputError
        NaN / inf / empty input, bad options, or no path obeying the match-only rule
        (:func:`align_batch` relaxes the rule instead).
    ShapeError
        If either sequence is not 1-D.
    """
    p = _signal(reference, "reference", 1, "(n,)")
    q = _signal(source, "source", 1, "(m,)")
    n, m = p.shape[0], q.shape[0]
    lam_f, use_tau, tau_f, width = _options(p, m, lam, tau, band)
    p64 = p.astype(np.float64)
    p3 = np.ascontiguousarray(p64 * p64 * p64)
    path_i = np.empty(n + m, np.int64)
    path_j = np.empty(n + m, np.int64)
    cost, h = _kernels.dtw_pair(p3, q, use_tau, tau_f, lam_f, width, path_i, path_j)
    if h < 0:
        raise InputError(
            "no warping path obeys the match-only rule: too many source samples exceed "
            f"tau * max(source) = {tau_f * float(np.max(q)):.6g} for a reference of {n} frames "
            f"and a source of {m}",
            field="tau",
            value=tau,
            hint="Raise tau, pass tau=None, or use align_batch (which relaxes the rule per pixel)",
        )
    return path_i[:h].copy(), path_j[:h].copy(), float(cost)


def _check_path(path_ref: ArrayLike, path_src: ArrayLike, n: int, m: int):
    pi = np.asarray(path_ref)
    pj = np.asarray(path_src)
    for name, a in (("path_ref", pi), ("path_src", pj)):
        if a.ndim != 1:
            raise ShapeError(name, "(h,)", a.shape)
        if a.size == 0:
            raise InputError(f"{name} is empty", field=name)
        if not np.issubdtype(a.dtype, np.integer):
            raise InputError(f"{name} must hold integer indices", field=name, value=a.dtype)
    if pi.shape != pj.shape:
        raise ShapeError("path_src", f"({pi.shape[0]},) like path_ref", pj.shape)
    pi = pi.astype(np.int64)
    pj = pj.astype(np.int64)
    if pi[0] != 0 or pj[0] != 0 or pi[-1] != n - 1 or pj[-1] != m - 1:
        raise InputError(
            f"the path must run from (0, 0) to (n - 1, m - 1) = ({n - 1}, {m - 1})",
            field="path",
            value=((int(pi[0]), int(pj[0])), (int(pi[-1]), int(pj[-1]))),
        )
    di, dj = np.diff(pi), np.diff(pj)
    ok = ((di == 0) | (di == 1)) & ((dj == 0) | (dj == 1)) & ((di + dj) > 0)
    if not np.all(ok):
        k = int(np.argmin(ok))
        raise InputError(
            "path steps must be (1, 1), (1, 0) or (0, 1)",
            field=f"path[{k}:{k + 2}]",
            value=((int(pi[k]), int(pj[k])), (int(pi[k + 1]), int(pj[k + 1]))),
        )
    return np.ascontiguousarray(pi), np.ascontiguousarray(pj)


def warp_to_reference(
    path_ref: ArrayLike,
    path_src: ArrayLike,
    calibrated: ArrayLike,
    n: int,
    flags: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64]]:
    """Apply a warp to a calibrated source, on the reference's frame grid (Eq. 10).

    q-hat(t) = q(w_{q<-p}(t)) with w_{q<-p} = w_q o w_p^{-1}: for every reference index t the
    source samples matched to it by the path are averaged; a source sample matched to several
    reference indices is repeated.

    Parameters
    ----------
    path_ref, path_src
        (h,) 0-based warp functions w_p, w_q from :func:`dtw_path`.
    calibrated
        (m,) or (m, C) calibrated source r-bar (Eq. 5; linear, not normalized).
    n
        Length of the reference (the output's frame count).
    flags
        (m,) bool, optional: source samples to flag (e.g. saturated). Default none.

    Returns
    -------
    warped
        (n,) or (n, C) float64 warped calibrated source.
    warped_flags
        (n,) bool: True where any source sample averaged into t was flagged.
    positions
        (n,) float64: w_{q<-p}(t), the mean source index matched to t.
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise InputError("n (the reference length) must be an integer >= 1", field="n", value=n)
    x = np.asarray(calibrated)
    squeeze = x.ndim == 1
    x = _signal(x[:, None] if squeeze else x, "calibrated", 2, "(m,) or (m, C)")
    m = x.shape[0]
    pi, pj = _check_path(path_ref, path_src, int(n), m)
    f = _flags(flags, (m,), "flags", "(m,)")
    out = np.empty((int(n), x.shape[1]))
    out_flags = np.empty(int(n), np.bool_)
    pos = np.empty(int(n))
    acc = np.empty((out.shape[0], x.shape[1] + 2))
    _kernels.warp_apply(pi, pj, pi.shape[0], x, f, out, out_flags, pos, acc)
    return (out[:, 0] if squeeze else out), out_flags, pos


def _flags(flags: ArrayLike | None, shape: tuple[int, ...], name: str, expected: str):
    if flags is None:
        return np.zeros(shape, np.bool_)
    f = np.asarray(flags)
    if f.dtype != np.bool_:
        raise InputError(f"{name} must be a boolean array", field=name, value=f.dtype)
    if f.shape != shape:
        raise ShapeError(name, f"{expected} = {shape}", f.shape)
    return np.ascontiguousarray(f)


def _batch_inputs(reference, sources, calibrated, flags):
    """Validated (p, q, x (P, m, C), flags, squeeze) of a batch alignment."""
    p = _signal(reference, "reference", 1, "(n,)")
    q = _signal(sources, "sources", 2, "(P, m)")
    P, m = q.shape
    x = np.asarray(calibrated)
    squeeze = x.ndim == 2
    x = _signal(x[:, :, None] if squeeze else x, "calibrated", 3, "(P, m) or (P, m, C)")
    if x.shape[:2] != (P, m):
        raise ShapeError("calibrated", f"(P, m[, C]) = ({P}, {m}[, C]) like sources", x.shape)
    return p, q, x, _flags(flags, (P, m), "flags", "(P, m)"), squeeze


def _cubed(p: NDArray[np.floating]) -> NDArray[np.float64]:
    """p³ of the reference (the cost of Eq. 9 compares cubes), float64, contiguous."""
    p64 = p.astype(np.float64)
    return np.ascontiguousarray(p64 * p64 * p64)


def _batch_outputs(P: int, n: int, C: int):
    """Empty (warped, flags, positions, cost, relaxed) arrays of an :class:`AlignResult`."""
    return (
        np.empty((P, n, C), np.float32),
        np.empty((P, n), np.bool_),
        np.empty((P, n), np.float32),
        np.empty(P),
        np.zeros(P, np.bool_),
    )


def align_batch(
    reference: ArrayLike,
    sources: ArrayLike,
    calibrated: ArrayLike,
    *,
    flags: ArrayLike | None = None,
    lam: float | None = None,
    tau: float | None = 0.5,
    band: int | None = None,
    device: str = "cpu",
    progress: Callable[[int], None] | None = None,
) -> AlignResult:
    """Align many sources to one reference and warp their calibrated values (Eqs. 8-10).

    Runs in parallel over pixels (numba ``prange``), 64 pixels per thread in lock-step;
    scratch memory is per thread (about ``65 * n * m`` bytes, ~53 MB at 900 x 900), never
    proportional to P * n * m. On the GPU (``device``) one thread per pixel runs the same
    kernels (:mod:`pocketrefl.align._cuda`), in batches sized to the free device memory.

    Parameters
    ----------
    reference
        (n,) normalized reference p (Eq. 7), e.g. the chart's specular tile with the highest
        unsaturated peak (method.md section 5, "canonical reference").
    sources
        (P, m) normalized matching signals q of the P pixels (Eq. 7; saturated runs replaced by
        their Gaussian fit, method.md section 4).
    calibrated
        (P, m) or (P, m, C) calibrated sequences r-bar (Eq. 5) the warp is applied to.
    flags
        (P, m) bool, optional: source samples to carry through the warp (e.g. saturated).
    lam, tau, band
        As in :func:`dtw_path`; lam defaults to ``0.01 * mean(reference)``.
    device
        ``"cpu"``, ``"gpu"`` or ``"auto"`` (:data:`pocketrefl._shared.gpu.DEVICES`). The GPU's
        results are the CPU's up to its fused multiply-adds' rounding: the same paths but at
        near-ties of the cost (:mod:`pocketrefl._shared.gpu`).
    progress
        Optional callback, called with the number of pixels done after each chunk (the CPU
        runs :data:`CHUNK` pixels at a time when it is given; the GPU reports each batch).

    Returns
    -------
    AlignResult
        warped (P, n, C) float32 (C = 1 kept if ``calibrated`` was (P, m): then (P, n)),
        flags (P, n), positions (P, n), cost (P,), relaxed (P,).
    """
    target = resolve_device(device)
    p, q, x, f, squeeze = _batch_inputs(reference, sources, calibrated, flags)
    P, m = q.shape
    n = p.shape[0]
    lam_f, use_tau, tau_f, width = _options(p, m, lam, tau, band)
    p3 = _cubed(p)
    warped, out_flags, pos, cost, relaxed = _batch_outputs(P, n, x.shape[2])
    args = (p3, q, use_tau, tau_f, lam_f, width, x, f, warped, out_flags, pos, cost, relaxed)
    if target == "gpu":
        from ._cuda import align_batch_gpu

        align_batch_gpu(*args, progress=progress)
    else:
        step = P if progress is None else CHUNK
        for a in range(0, P, step):
            b = min(a + step, P)
            s = slice(a, b)
            # One share of whole lane groups per thread (numba's prange schedule is static).
            nchunks = max(1, min(numba.get_num_threads(), -(-(b - a) // _kernels.LANES)))
            _kernels.align_batch_kernel(
                p3, q[s], use_tau, tau_f, lam_f, width, x[s], f[s],
                warped[s], out_flags[s], pos[s], cost[s], relaxed[s], nchunks,
            )  # fmt: skip
            if progress is not None:
                progress(b - a)
    return AlignResult(
        warped=warped[:, :, 0] if squeeze else warped,
        flags=out_flags,
        positions=pos,
        cost=cost,
        relaxed=relaxed,
    )
