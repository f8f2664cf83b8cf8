"""Helpers shared by the scripts here: the samples and chart a pipeline run would hand the
light fit, a pipeline run that records the local solve's inputs, and the local solve of chosen
texels against a set of references."""
import numpy as np
import pocketrefl.pipeline as PL
import pocketrefl.reconstruct.solve as S
from pocketrefl.reconstruct import locality as L


def samples_and_chart(cap):
    """Run the pipeline on the capture folder ``cap`` up to the light fit; (samples, chart)."""
    saved = {}

    def setup(samples, chart, progress):
        saved.update(samples=samples, chart=chart)
        raise SystemExit

    orig, PL.locality_setup = PL.locality_setup, setup
    try:
        PL.reconstruct(cap, None, resolution=(64, 64), progress=False, references="local",
                       clipped="bound")
    except SystemExit:
        pass
    finally:
        PL.locality_setup = orig
    return saved["samples"], saved["chart"]


def run_recording_solve(cap, res):
    """Reconstruct ``cap`` (``local+bound``, ``res``² texels) recording what the local solve was
    given: ``(result, saved, R, R_sat)``, ``saved`` holding the samples, chart, references
    (``refs``) and neighbourhoods (``nb``), ``R`` / ``R_sat`` every texel's sequence."""
    saved, parts = {}, []
    orig_setup, orig_solve = PL.locality_setup, S.solve_pixels_local

    def setup(samples, chart, progress):
        r = orig_setup(samples, chart, progress)
        saved.update(samples=samples, chart=chart, refs=r[0])
        return r

    def wrap(a, B, R, **kw):
        parts.append((np.array(R, np.float32), np.array(kw["R_sat"])))
        saved["nb"] = kw["neighbourhoods"]
        return orig_solve(a, B, R, **kw)

    PL.locality_setup, S.solve_pixels_local = setup, wrap
    try:
        r = PL.reconstruct(cap, None, resolution=(res, res), progress=False, references="local",
                           clipped="bound")
    finally:
        PL.locality_setup, S.solve_pixels_local = orig_setup, orig_solve
    R = np.concatenate([p[0] for p in parts])
    R_sat = np.concatenate([p[1] for p in parts])
    return r, saved, R, R_sat


def texel_references(rf, texels, R, R_sat, res, n_specular, exact=False):
    """The texels' a ``(n, T)`` and B ``(n, J, T)`` from ``rf`` (:class:`~pocketrefl.reconstruct.
    locality.LocalReferences`), the references a texel does not observe left out as the
    pipeline's bounded solve leaves them out (``pipeline._solve_local``: clipped frames read).
    ``exact``: rendered at each texel itself (no interpolation between columns)."""
    a = np.empty((len(texels), R.shape[1]))
    B = np.empty((len(texels), n_specular, R.shape[1]))
    for i, p in enumerate(texels):
        rr, cc = divmod(int(p), res)
        if exact:
            pts = rf.camera.texel_points(rf.resolution, [rr], [cc]).reshape(-1, 2)
            ai, Bi = rf._render(pts)
            if rf.support > 0:
                Bi[Bi.max(axis=2) < rf.support * rf.support_peaks()[None, :]] = 0.0
        else:
            ai, Bi = rf.rows(rr, rr + 1, cc, cc + 1)
        a[i], B[i] = ai[0], Bi[0]
    read = ~R_sat[texels] | S.bounded_components(R[texels], R_sat[texels])
    L.leave_out_unobserved(B, read, rf.support)
    return a, B


def solve_texels(rf, texels, R, R_sat, res, nb, n_specular, solve, exact=False):
    """The texels' references (:func:`texel_references`) solved by ``solve``
    (``solve_pixels_local``, ``clipped="bound"``) against their sequences ``R[texels]``;
    returns ``(x, sr)``, ``x`` ``(n, 3, 1 + n_specular)`` the diffuse then each chart lobe's
    weight, ``sr`` the solver's result."""
    a, B = texel_references(rf, texels, R, R_sat, res, n_specular, exact)
    sr = solve(a, B, R[texels], R_sat=R_sat[texels], neighbourhoods=nb, clipped="bound")
    x = np.zeros((len(texels), 3, n_specular + 1))
    x[:, :, 0] = sr.diffuse
    for i in range(len(texels)):
        for mbr, w in zip(sr.members[i], sr.lobe_weights[i]):
            if mbr >= 0:
                x[i, :, 1 + mbr] += sr.specular[i] * w
    return x, sr


def texels_of(picks, name):
    """The validation texels of material ``name`` in ``picks`` ((name, texel, metric) rows):
    ``(tx, pos, rows)``, ``tx`` the sorted texel indices, ``pos`` texel -> its row in ``tx``,
    ``rows`` its ``(texel, metric)`` pairs in pick order."""
    rows = [(p, met) for n, p, met in picks if n == name]
    tx = np.array(sorted({p for p, _ in rows}))
    return tx, {int(p): i for i, p in enumerate(tx)}, rows


def bounded_fit(X, y, sat, ow, max_iter=60):
    """Non-negative least squares of one channel's sequence ``y`` (T,) on the rows of ``X``
    (K, T), its clipped frames ``sat`` read as lower bounds: a prediction above a clipped value
    costs ``ow`` times its square, as the shipped kernel's overshoot weight does (reweighted
    BVLS until the set of overshooting frames is stable, at most ``max_iter`` rounds).
    Returns ``(weights, objective)``."""
    from scipy.optimize import lsq_linear

    w = np.ones(len(y))
    for _ in range(max_iter):
        sw = np.sqrt(w)
        sol = lsq_linear((X * sw[None]).T, y * sw, bounds=(0, np.inf), method="bvls").x
        pred = sol @ X
        nw = np.where(sat & (pred > y), ow, 1.0)
        if np.array_equal(nw, w):
            break
        w = nw
    r = y - pred
    return sol, np.sum(r[~sat] ** 2) + np.sum(np.where(r[sat] > 0, r[sat] ** 2, ow * r[sat] ** 2))
