"""Choosing a chart's reference lobes from a database (method.md §3, Eq. 4).

Given the normalized specular lobes {b_m} of a database, pick representatives Y so that every
member is reconstructed well by local linear embedding over Y:

1. a k-nearest-neighbour graph of the members under the lobe distance E of Eq. 4;
2. the first two picks: the pair with the greatest **geodesic** (graph shortest-path) distance;
3. farthest-point picks under the geodesic distance until ``farthest`` members are picked;
4. then, one at a time, the member with the greatest **reconstruction error** until every
   member's error is under ``threshold`` (or ``max_picks`` is reached);
5. optionally (:func:`replace_redundant`, ``design_chart(replace=...)``), a fixed number of
   tiles: the most redundant pick (one of the two closest picks) gives its place to the member
   of a wider pool with the greatest error, while that lowers the pool's largest error;
6. optionally (:func:`swap_in_capture`, ``design_chart(capture_swaps=...)``), swaps judged in
   the capture's own terms: the errors over the (light, view) pairs the simulator's default
   capture observes (:func:`capture_pairs`) instead of the whole hemisphere; each round makes
   the one swap of a pick for a pool member that lowers the mean error most, while it lowers
   the largest error.

The reconstruction error of member m (the local linear model of Eq. 3, as the reconstruction
solves it, Eq. 14): its K nearest picks F(m) under E, non-negative weights u by Lawson–Hanson,

    err(m) = min_{u ≥ 0} ‖b_m − Σ_{j ∈ F(m)} u_j b_j‖_E / ‖b_m‖_E

with ‖f‖_E² = ∫∫ (n·i)² f² dω_i dω_o / ∫∫ (n·i)² dω_i dω_o, the norm whose distance is E (Eq. 4).
The weights are not forced to sum to one: the reconstruction estimates the specular scale s
(Eq. 14), so a lobe counts as reconstructed when some non-negative mixture matches its shape.

Everything works on the Gram matrix g_mn = ⟨b_m, b_n⟩_E of the lobes sampled on the Eq. 4 pair
quadrature (:func:`pocketrefl.brdf.metrics.quadrature`): distances E_mn² = g_mm + g_nn − 2 g_mn,
and each NNLS is a (K × K) problem in Gram form (:func:`pocketrefl.reconstruct.nnls`). The
paper does not give the graph's k nor the number of farthest-point picks; the defaults (8, 8)
are ours. A complete graph (``graph_k=None``) makes the geodesic distance the direct distance E
(E is a metric: no path is shorter than the direct edge).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, shortest_path

from .._shared.errors import InputError
from .._shared.progress import progress_bar
from ..brdf.database import Material, load_database
from ..brdf.metrics import quadrature
from ..brdf.split import split
from ..reconstruct.nnls import nnls_gram, nnls_gram_batch

__all__ = [
    "Design",
    "lobe_gram",
    "distances_from_gram",
    "knn_graph",
    "geodesic_distances",
    "geodesic_pair",
    "reconstruction_errors",
    "select_representatives",
    "replace_redundant",
    "capture_pairs",
    "swap_in_capture",
    "read_members",
    "design_chart",
    "THRESHOLDS",
]


#: From this many members on, the NNLS problems go to the parallel batch solver.
_BATCH = 64


@dataclass(frozen=True)
class Design:
    """The outcome of :func:`select_representatives`.

    Attributes
    ----------
    picks
        Member indices in the order they were picked.
    phases
        Per pick: ``"geodesic-pair"``, ``"farthest"`` or ``"max-error"``.
    max_error
        (len(picks),): the largest member error with the first n + 1 picks.
    errors
        (N,): every member's reconstruction error with all the picks (0 for a pick).
    threshold, k, graph_k, farthest
        The settings of the run.
    """

    picks: list[int]
    phases: list[str]
    max_error: NDArray[np.float64]
    errors: NDArray[np.float64]
    threshold: float
    k: int
    graph_k: int | None
    farthest: int

    @property
    def converged(self) -> bool:
        """Whether every member's error is under the threshold."""
        return bool(self.max_error[-1] < self.threshold)

    def count_at(self, threshold: float) -> int | None:
        """Number of picks the design needs for ``threshold``; ``None`` if this run never got there.

        The pick order does not depend on the threshold (it only decides when to stop), so a run
        at one threshold answers for every threshold its trace reaches; never fewer than the
        farthest-point picks.
        """
        first = min(self.farthest, len(self.picks))
        for n in range(first, len(self.picks) + 1):
            if self.max_error[n - 1] < threshold:
                return n
        return None


def lobe_gram(
    lobes: Sequence[Any],
    *,
    resolution: Any = "default",
    directions: tuple[ArrayLike, ArrayLike] | None = None,
    progress: bool = False,
):
    """Gram matrix of lobes under the Eq. 4 inner product.

    Parameters
    ----------
    lobes
        N callables b(wi (P, 3), wo (P, 3)) -> (P,) in 1/sr (e.g. ``split(brdf).lobe``).
    resolution
        Pair quadrature of :func:`pocketrefl.brdf.metrics.quadrature`.
    directions
        (wi, wo), (P, 3) unit vectors: these pairs instead of the quadrature, each of weight
        w_p = 1 (e.g. :func:`capture_pairs`: the inner product over what a capture observes).
    progress
        Show a progress bar over the lobes.

    Returns
    -------
    ndarray, shape (N, N)
        g_mn = Σ_p w_p (n·i_p)² b_m b_n / Σ_p w_p (n·i_p)², so that
        E(b_m, b_n)² = g_mm + g_nn − 2 g_mn.
    """
    if directions is None:
        q = quadrature(resolution)
        wi, wo, wq = q.wi, q.wo, q.weights
    else:
        wi, wo = (np.asarray(v, dtype=np.float64).reshape(-1, 3) for v in directions)
        if wi.shape != wo.shape or not len(wi):
            raise InputError(
                f"directions must be two (P, 3) arrays of one shape, got {wi.shape}, {wo.shape}",
                field="directions",
            )
        wq = np.ones(len(wi))
    wc = wq * np.clip(wi[:, 2], 0.0, None) ** 2
    w = np.sqrt(wc / np.sum(wc))
    rows = np.empty((len(lobes), len(w)))
    with progress_bar(progress) as bar:
        task = bar.add_task("lobes on the Eq. 4 quadrature", total=len(lobes))
        for m, b in enumerate(lobes):
            v = np.asarray(b(wi, wo), dtype=np.float64).reshape(-1)
            if v.shape != w.shape or not np.all(np.isfinite(v)):
                raise InputError(
                    f"lobe {m} gave {v.shape} values or non-finite ones on the quadrature",
                    field=f"lobes[{m}]",
                )
            rows[m] = v * w
            bar.advance(task)
    return rows @ rows.T


def distances_from_gram(gram: ArrayLike) -> NDArray[np.float64]:
    """Pairwise E (Eq. 4) from a Gram matrix: sqrt(max(g_mm + g_nn − 2 g_mn, 0)), zero diagonal."""
    g = np.asarray(gram, dtype=np.float64)
    d = np.diag(g)
    D = np.sqrt(np.maximum(d[:, None] + d[None, :] - 2.0 * g, 0.0))
    np.fill_diagonal(D, 0.0)
    return D


def knn_graph(D: ArrayLike, k: int) -> csr_matrix:
    """Symmetric k-nearest-neighbour graph of a distance matrix, made connected.

    Edge (m, n) with weight D_mn when n is among m's k nearest or m among n's. If that graph
    falls apart, its components are joined by the shortest edges between them (Kruskal's rule
    over components), so every geodesic distance is finite.
    """
    D = np.asarray(D, dtype=np.float64)
    N = len(D)
    k = min(int(k), N - 1)
    if k < 1:
        raise InputError("the k-nearest-neighbour graph needs k >= 1", field="graph_k", value=k)
    adj = np.zeros((N, N), dtype=bool)
    order = np.argsort(D + np.diag(np.full(N, np.inf)), axis=1, kind="stable")[:, :k]
    adj[np.repeat(np.arange(N), k), order.ravel()] = True
    adj |= adj.T
    while True:
        n_comp, labels = connected_components(csr_matrix(adj), directed=False)
        if n_comp == 1:
            break
        cross = np.where(labels[:, None] != labels[None, :], D, np.inf)
        i, j = np.unravel_index(np.argmin(cross), cross.shape)
        adj[i, j] = adj[j, i] = True
    # a zero distance is a real edge: store it as a tiny positive weight (csr drops zeros)
    w = np.where(adj, np.maximum(D, np.finfo(float).tiny), 0.0)
    return csr_matrix(w)


def geodesic_distances(D: ArrayLike, graph_k: int | None) -> NDArray[np.float64]:
    """Shortest-path distances over :func:`knn_graph` (Dijkstra); ``None``: D itself."""
    D = np.asarray(D, dtype=np.float64)
    if graph_k is None:
        return D.copy()
    G = shortest_path(knn_graph(D, graph_k), method="D", directed=False)
    np.fill_diagonal(G, 0.0)
    return G


def geodesic_pair(G: ArrayLike) -> tuple[int, int]:
    """The pair (i < j) with the greatest distance in G (the first such pair in row order)."""
    G = np.asarray(G, dtype=np.float64)
    i, j = np.unravel_index(np.argmax(np.triu(G, 1)), G.shape)
    return int(min(i, j)), int(max(i, j))


def reconstruction_errors(
    gram: ArrayLike, picks: Sequence[int], *, k: int = 8, D: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Every member's relative local-linear reconstruction error over ``picks`` (module doc).

    Parameters
    ----------
    gram
        (N, N) Gram matrix (:func:`lobe_gram`).
    picks
        Indices of the representatives.
    k
        Neighbourhood size K (k = 8 in the paper, Eq. 3).
    D
        (N, N) distances; default from ``gram``.

    Returns
    -------
    ndarray, shape (N,)
        err(m); 0 for a member whose lobe is zero (nothing to reconstruct).
    """
    g = np.ascontiguousarray(np.asarray(gram, dtype=np.float64))
    D = distances_from_gram(g) if D is None else np.asarray(D, dtype=np.float64)
    p = np.asarray(picks, dtype=np.int64)
    if p.size == 0:
        return np.ones(len(g))
    kk = min(int(k), p.size)
    near = p[np.argsort(D[:, p], axis=1, kind="stable")[:, :kk]]  # (N, kk)
    Gs = np.ascontiguousarray(g[near[:, :, None], near[:, None, :]])
    hs = np.ascontiguousarray(g[near, np.arange(len(g))[:, None]])
    yy = np.ascontiguousarray(np.diag(g))
    if len(g) >= _BATCH:
        _, res = nnls_gram_batch(Gs, hs, yy)
    else:  # a few problems: a loop is faster than starting the parallel batch
        res = np.array([nnls_gram(Gs[m], hs[m], yy[m])[1] for m in range(len(g))])
    out = np.zeros(len(g))
    pos = yy > 0
    out[pos] = np.sqrt(np.maximum(res[pos], 0.0) / yy[pos])
    out[p] = 0.0
    return out


def _check(threshold: float, k: int, graph_k: int | None, farthest: int, max_picks: int | None):
    if not (np.isfinite(threshold) and threshold >= 0):
        raise InputError("the threshold must be >= 0", field="threshold", value=threshold)
    if int(k) < 1:
        raise InputError("k must be >= 1", field="k", value=k)
    if graph_k is not None and int(graph_k) < 1:
        raise InputError("graph_k must be >= 1 (or None)", field="graph_k", value=graph_k)
    if int(farthest) < 2:
        raise InputError(
            "farthest counts the picks before the error-driven ones; it must be >= 2",
            field="farthest",
            value=farthest,
        )
    if max_picks is not None and int(max_picks) < 2:
        raise InputError("max_picks must be >= 2", field="max_picks", value=max_picks)


def select_representatives(
    gram: ArrayLike,
    *,
    threshold: float = 0.05,
    k: int = 8,
    graph_k: int | None = 8,
    farthest: int = 8,
    max_picks: int | None = None,
) -> Design:
    """Pick representatives as method.md §3 does (module docstring).

    Parameters
    ----------
    gram
        (N, N) Gram matrix of the members' lobes (:func:`lobe_gram`), N >= 2.
    threshold
        Stop when every member's reconstruction error is under it (the paper: ~5%).
    k
        Neighbourhood size K of the local reconstruction (Eq. 3; 8 in the paper).
    graph_k
        k of the nearest-neighbour graph for the geodesic distance; ``None``: the complete graph
        (direct Eq. 4 distances).
    farthest
        Number of picks (the geodesic pair included) made by farthest-point sampling before the
        error-driven ones.
    max_picks
        Stop after this many picks even if some error is still over the threshold.

    Returns
    -------
    Design
        Picks, their phases, the maximum error after each pick and the final errors.
    """
    g = np.asarray(gram, dtype=np.float64)
    if g.ndim != 2 or g.shape[0] != g.shape[1] or len(g) < 2 or not np.all(np.isfinite(g)):
        raise InputError("gram must be a finite (N, N) matrix with N >= 2", field="gram")
    _check(threshold, k, graph_k, farthest, max_picks)
    N = len(g)
    limit = N if max_picks is None else min(int(max_picks), N)
    D = distances_from_gram(g)
    G = geodesic_distances(D, graph_k)
    picks = list(geodesic_pair(G))
    phases = ["geodesic-pair", "geodesic-pair"]
    trace = [float(np.max(reconstruction_errors(g, picks[:n], k=k, D=D))) for n in (1, 2)]
    while len(picks) < min(int(farthest), limit):
        free = np.setdiff1d(np.arange(N), picks)
        picks.append(int(free[np.argmax(np.min(G[np.ix_(free, picks)], axis=1))]))
        phases.append("farthest")
        trace.append(float(np.max(reconstruction_errors(g, picks, k=k, D=D))))
    errors = reconstruction_errors(g, picks, k=k, D=D)
    while len(picks) < limit and 0 < np.max(errors) >= threshold:
        picks.append(int(np.argmax(errors)))
        phases.append("max-error")
        errors = reconstruction_errors(g, picks, k=k, D=D)
        trace.append(float(np.max(errors)))
    return Design(
        picks, phases, np.array(trace), errors, float(threshold), int(k), graph_k, int(farthest)
    )


def _distinct_picks(picks: Sequence[int], n: int) -> list[int]:
    out = [int(p) for p in picks]
    if len(set(out)) != len(out) or not all(0 <= p < n for p in out):
        raise InputError("picks must be distinct indices into gram", field="picks", value=out)
    return out


def replace_redundant(
    gram: ArrayLike, picks: Sequence[int], *, k: int = 8, rounds: int = 1
) -> tuple[list[int], list[tuple[int, int, float, float]]]:
    """Swap redundant picks for the worst-reconstructed members (design step 5).

    Each round takes the two picks closest under E (Eq. 4), drops the one whose absence leaves
    the smaller mean error, and puts in its place (same position in ``picks``, so the chart's
    layout keeps every other tile where it was) the member with the greatest error without it;
    the swap is kept only if the largest error over all members falls, else the rounds stop.
    The members are those of ``gram``: pass the pool the newcomers may come from (a chart
    designed among strong specular tiles can take a near-mirror dielectric here, whose
    Fresnel-limited specular albedo kept it out of the first phases).

    Parameters
    ----------
    gram
        (N, N) Gram matrix of the pool's lobes (:func:`lobe_gram`); ``picks`` index into it.
    picks
        The design's picks.
    k
        Neighbourhood size of the reconstruction error.
    rounds
        Most swaps.

    Returns
    -------
    picks, swaps
        The new picks, and per swap (dropped, added, largest error before, after).
    """
    g = np.asarray(gram, dtype=np.float64)
    D = distances_from_gram(g)
    picks = _distinct_picks(picks, len(g))
    errors = reconstruction_errors(g, picks, k=k, D=D)
    swaps: list[tuple[int, int, float, float]] = []
    for _ in range(int(rounds)):
        if len(picks) < 2 or len(picks) >= len(g):
            break
        Dp = D[np.ix_(picks, picks)] + np.diag(np.full(len(picks), np.inf))
        a, b = np.unravel_index(int(np.argmin(Dp)), Dp.shape)
        options = []
        for slot in sorted((int(a), int(b))):
            rest = picks[:slot] + picks[slot + 1 :]
            e = reconstruction_errors(g, rest, k=k, D=D)
            options.append((float(np.mean(e)), slot, e))
        _, slot, e = min(options, key=lambda o: (o[0], o[1]))
        new = int(np.argmax(e))
        trial = picks[:slot] + [new] + picks[slot + 1 :]
        e_trial = reconstruction_errors(g, trial, k=k, D=D)
        if not np.max(e_trial) < np.max(errors):
            break
        swaps.append((picks[slot], new, float(np.max(errors)), float(np.max(e_trial))))
        picks, errors = trial, e_trial
    return picks, swaps


def capture_pairs(
    chart_size_mm: Sequence[float],
    *,
    target_mm: Sequence[float] = (100.0, 100.0),
    points: int = 5,
    frames: int = 300,
    samples: int = 9,
    seed: int = 0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The (light, view) pairs the simulator's default capture observes on a target.

    The default scene (docs/conventions.md): a ``target_mm`` target beside a chart of
    ``chart_size_mm`` (:func:`~pocketrefl.simulate.scene.group_x_center`), the
    default camera (:data:`~pocketrefl.simulate.camera.DEFAULT_EYE_MM` from the group's
    centre), the default hand-carried sweep (:func:`~pocketrefl.simulate.light.hand_path`,
    ``frames`` lit frames, seeded with ``seed``). At the centres of ``points`` × ``points``
    cells of the target, each lit frame contributes ``samples`` directions towards evenly
    spaced points of the tube with the view towards the camera, as the validation's observed
    pairs (:class:`~pocketrefl.validate.groundtruth.ObservedGeometry`).

    Returns
    -------
    wi, wo
        (points² · frames · samples, 3) unit vectors in the plane's frame (z: the normal).
    """
    from ..simulate.camera import DEFAULT_EYE_MM
    from ..simulate.light import hand_path
    from ..simulate.scene import group_x_center
    from ..validate.groundtruth import ObservedGeometry

    if int(points) < 1 or int(frames) < 1 or int(samples) < 1:
        raise InputError(
            "capture_pairs needs points, frames and samples >= 1",
            field="points, frames, samples",
            value=[points, frames, samples],
        )
    xc = group_x_center(float(chart_size_mm[0]))
    path = hand_path(int(frames), x_center=xc, seed=int(seed))
    ends = path.endpoints()[path.on]
    size = np.asarray(target_mm, dtype=np.float64)
    geometry = ObservedGeometry(np.array([xc, *DEFAULT_EYE_MM]), ends[:, 0], ends[:, 1], size)
    cells = (np.arange(int(points)) + 0.5) / int(points)
    pairs = [
        geometry.at((size[0] * cx, size[1] * cy), samples=int(samples))
        for cy in cells
        for cx in cells
    ]
    return np.concatenate([p[0] for p in pairs]), np.concatenate([p[1] for p in pairs])


def swap_in_capture(
    gram: ArrayLike,
    picks: Sequence[int],
    candidates: Sequence[int],
    *,
    k: int = 8,
    rounds: int = 1,
) -> tuple[list[int], list[tuple[int, int, float, float, float, float]]]:
    """Swap picks for candidates where that lowers the errors most (design step 6).

    Each round tries every pick against every candidate not yet picked, in place (the chart's
    layout keeps every other tile where it was), and takes the swap with the smallest mean
    error over all members of ``gram``; it is kept only if the largest error falls, else the
    rounds stop. With the Gram matrix over :func:`capture_pairs` this judges a chart by what a
    capture sees of its lobes: a near mirror's highlight is a narrow streak in the observed
    pairs that no combination of broader lobes matches, while over the whole hemisphere the
    same difference is a small share of the norm.

    Parameters
    ----------
    gram
        (N, N) Gram matrix of all members (:func:`lobe_gram`); the errors are over all of them.
    picks
        The design's picks (indices into ``gram``).
    candidates
        Members that may take a tile.
    k
        Neighbourhood size of the reconstruction error.
    rounds
        Most swaps.

    Returns
    -------
    picks, swaps
        The new picks, and per swap (dropped, added, mean error before, after, largest error
        before, after).
    """
    g = np.asarray(gram, dtype=np.float64)
    D = distances_from_gram(g)
    picks = _distinct_picks(picks, len(g))
    pool = sorted({int(c) for c in candidates})
    if not all(0 <= c < len(g) for c in pool):
        raise InputError("candidates must index into gram", field="candidates", value=pool)
    errors = reconstruction_errors(g, picks, k=k, D=D)
    swaps: list[tuple[int, int, float, float, float, float]] = []
    for _ in range(int(rounds)):
        best: tuple[float, int, int, NDArray[np.float64]] | None = None
        for slot in range(len(picks)):
            for c in pool:
                if c in picks:
                    continue
                trial = picks[:slot] + [c] + picks[slot + 1 :]
                e = reconstruction_errors(g, trial, k=k, D=D)
                mean = float(np.mean(e))
                if best is None or mean < best[0]:
                    best = (mean, slot, c, e)
        if best is None or not np.max(best[3]) < np.max(errors):
            break
        mean, slot, c, e = best
        swaps.append(
            (picks[slot], c, float(np.mean(errors)), mean, float(np.max(errors)), float(np.max(e)))
        )
        picks = picks[:slot] + [c] + picks[slot + 1 :]
        errors = e
    return picks, swaps


# ---- from a database to a chart ---------------------------------------------------------------

#: Thresholds of the count-vs-threshold table of a design report.
THRESHOLDS = (0.02, 0.03, 0.04, 0.05, 0.06, 0.08, 0.1, 0.12, 0.15, 0.2)

#: :func:`design_chart` settings of the shipped default chart (``tools/make_default_chart.py``,
#: from the database's measured materials): direct Eq. 4 distances, 12 farthest points, then
#: maximum error up to 23 references, among tiles with a usable specular part (mean s >= 0.008),
#: then one replacement (step 5) whose newcomer may be a near-mirror dielectric (mean s >=
#: 0.004: a dielectric's specular albedo is its ~4 % Fresnel reflectance, so the 0.008 floor
#: kept out every lobe sharper than chrome's, and those were the chart's worst-reconstructed),
#: then one swap judged over the pairs the default capture observes (step 6: a second near
#: mirror, specular-black-phenolic, takes ss440's tile).
DEFAULT_CHART_SETTINGS: dict[str, Any] = {
    "threshold": 0.0,
    "max_tiles": 23,
    "k": 8,
    "graph_k": None,
    "farthest": 12,
    "resolution": "coarse",
    "min_specular": 0.008,
    "min_ratio": 0.05,
    "replace": 1,
    "replace_min_specular": 0.004,
    "capture_swaps": 1,
}


def read_members(
    database: str | os.PathLike[str] | None = None,
    *,
    category: str | Sequence[str] | None = None,
    measured: bool | None = None,
) -> list[Material]:
    """The materials to design from: the shipped database, a database JSON or a MERL folder.

    Parameters
    ----------
    database
        ``None`` (the shipped database), a ``pocketrefl-database/1`` JSON file, or a folder of
        MERL ``.binary`` files (one material per file, named after it, category ``"merl"``).
    category
        Keep only these categories (a domain-specialized chart, e.g. ``"metal"``).
    measured
        ``True``: only fits to measurements; ``False``: only authored entries.
    """
    if database is not None and Path(database).is_dir():
        files = sorted(Path(database).glob("*.binary"))
        if not files:
            raise InputError(
                "the folder holds no MERL .binary file",
                file=database,
                hint="Pass a database JSON, a folder of MERL files, or nothing for the shipped one",
            )
        if category is not None and set([category] if isinstance(category, str) else category) != {
            "merl"
        }:
            raise InputError(
                "a folder of MERL files has no categories",
                file=database,
                field="category",
                value=category,
                hint="Leave --category out, or put the materials in a database JSON",
            )
        return [
            Material(
                f.stem,
                "merl",
                True,
                f"MERL-layout file {f.name}",
                {"model": "measured", "file": str(f.resolve()), "layout": "merl"},
            )
            for f in files
        ]
    mats = load_database(database, category=category, measured=measured)
    if len(mats) < 2:
        raise InputError(
            f"a design needs at least 2 materials, the selection has {len(mats)}",
            file=database,
            field="category",
            value=category,
        )
    return mats


def _tile_descriptor(m: Material, base: Path | None) -> dict[str, Any]:
    d = dict(m.descriptor)
    if d.get("model") == "measured" and base is not None:
        d["file"] = Path(os.path.relpath(Path(d["file"]).resolve(), base.resolve())).as_posix()
    return d


def design_chart(
    materials: Sequence[Material],
    *,
    threshold: float = 0.05,
    max_tiles: int | None = None,
    k: int = 8,
    graph_k: int | None = 8,
    farthest: int = 8,
    resolution: Any = "default",
    min_specular: float = 0.0,
    min_ratio: float = 0.0,
    replace: int = 0,
    replace_min_specular: float | None = None,
    capture_swaps: int = 0,
    thresholds: Sequence[float] = THRESHOLDS,
    name: str = "designed",
    window_mm: Sequence[float] = (100.0, 100.0),
    base: Path | None = None,
    progress: bool = False,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Select the representatives of ``materials`` and lay them out as a chart (§3).

    Parameters
    ----------
    materials
        The database (:func:`read_members`).
    threshold, k, graph_k, farthest
        As :func:`select_representatives`.
    max_tiles
        At most this many specular references (the chart has one more tile, the Lambertian).
    resolution
        Quadrature of the Eq. 4 distances.
    min_specular, min_ratio
        Materials whose mean specular albedo s is under ``min_specular``, or whose share
        s / (s + d) is under ``min_ratio``, are too faint to serve as a tile: they are left out
        of the design (their errors are still reported).
    replace, replace_min_specular
        Rounds of :func:`replace_redundant` after the picks (0: none), its newcomers drawn from
        the materials with mean s of at least ``replace_min_specular`` (default
        ``min_specular``) and a share of at least ``min_ratio``.
    capture_swaps
        Rounds of :func:`swap_in_capture` after that (0: none): the errors over the pairs the
        default capture observes (:func:`capture_pairs`, for this chart's size), over all
        ``materials``, the newcomers from the same pool as ``replace``'s.
    thresholds
        Thresholds of the report's count table.
    name, window_mm
        The chart's name; the target card's window (W, H).
    base
        Folder the chart file will live in (measured tiles' file paths are made relative to it).
    progress
        Show a progress bar.

    Returns
    -------
    chart, report
        A ``pocketrefl-chart/1`` document (tiles, markers, target card, ``design``) and a
        ``pocketrefl-chart-design/1`` report (every material's error, the count per threshold).
    """
    from .layout import chart_markers, chart_size, grid_cells, lambertian_cell, target_card

    splits = [split(m.brdf()) for m in materials]
    s = np.array([sp.s.mean() for sp in splits])
    d = np.array([sp.d.mean() for sp in splits])
    ratio = np.divide(s, s + d, out=np.zeros_like(s), where=(s + d) > 0)

    def usable(lo: float) -> NDArray[np.int64]:  # materials strong enough for a tile
        return np.flatnonzero((s >= lo) & (ratio >= min_ratio) & (s > 0))

    eligible = usable(min_specular)
    if len(eligible) < 2:
        raise InputError(
            f"only {len(eligible)} material(s) have a specular part strong enough for a tile",
            field="min_specular",
            value=[min_specular, min_ratio],
            hint="Lower --min-specular / --min-specular-ratio or widen the selection",
        )
    gram = lobe_gram([sp.lobe for sp in splits], resolution=resolution, progress=progress)
    sub = gram[np.ix_(eligible, eligible)]
    run = select_representatives(
        sub, threshold=min([threshold, *thresholds]), k=k, graph_k=graph_k, farthest=farthest
    )
    n = run.count_at(threshold) or len(run.picks)
    if max_tiles is not None:
        n = min(n, int(max_tiles))
    picks = [int(eligible[i]) for i in run.picks[:n]]
    phases = list(run.phases[:n])
    swaps: list[dict[str, Any]] = []
    replace_lo = min_specular if replace_min_specular is None else float(replace_min_specular)
    if replace:
        pool = np.union1d(usable(replace_lo), picks)
        at = {int(m): i for i, m in enumerate(pool)}
        cur = [at[p] for p in picks]
        _, done = replace_redundant(gram[np.ix_(pool, pool)], cur, k=k, rounds=replace)
        for out_, in_, before, after in done:
            slot = cur.index(out_)  # the swaps are in place: the newcomer takes that tile
            cur[slot] = in_
            phases[slot] = "replace"
            swaps.append(
                {
                    "out": materials[int(pool[out_])].name,
                    "in": materials[int(pool[in_])].name,
                    "max_error_before": before,
                    "max_error_after": after,
                }
            )
        picks = [int(pool[i]) for i in cur]
    captured: list[dict[str, Any]] = []
    capture_errors = None
    if capture_swaps:
        pairs = capture_pairs(chart_size(n + 1))
        cgram = lobe_gram([sp.lobe for sp in splits], directions=pairs, progress=progress)
        picks, done = swap_in_capture(cgram, picks, usable(replace_lo), k=k, rounds=capture_swaps)
        for out_, in_, mean0, mean1, max0, max1 in done:
            phases[picks.index(in_)] = "capture-swap"
            captured.append(
                {
                    "out": materials[out_].name,
                    "in": materials[in_].name,
                    "mean_error_before": mean0,
                    "mean_error_after": mean1,
                    "max_error_before": max0,
                    "max_error_after": max1,
                }
            )
        capture_errors = reconstruction_errors(cgram, picks, k=k)
    errors = reconstruction_errors(gram, picks, k=k)
    n_tiles = n + 1
    cells = grid_cells(n_tiles)
    lamb = lambertian_cell(n_tiles)
    tiles: list[dict[str, Any]] = [
        {
            "name": "spectralon",
            "role": "lambertian",
            "rect_mm": cells[lamb],
            "brdf": {"model": "lambert", "albedo": [0.8, 0.8, 0.8]},
            "source": "diffuse reflectance standard (Spectralon), albedo 0.8",
        }
    ]
    free = [c for i, c in enumerate(cells) if i != lamb]
    for cell, i in zip(free, picks, strict=True):
        m = materials[i]
        tiles.append(
            {
                "name": m.name,
                "role": "specular",
                "rect_mm": cell,
                "brdf": _tile_descriptor(m, base),
                "source": m.source,
            }
        )
    size = chart_size(n_tiles)
    markers = chart_markers(size)
    rest = np.delete(errors, picks)
    settings = {
        "method": "Ren et al. 2011 §3: kNN-graph geodesic pair, farthest points, max error",
        "threshold": float(threshold),
        "k": int(k),
        "graph_k": graph_k,
        "farthest": int(farthest),
        "max_tiles": max_tiles,
        "resolution": resolution if isinstance(resolution, str) else list(resolution),
        "min_specular": float(min_specular),
        "min_ratio": float(min_ratio),
        **({"replace": int(replace), "replace_min_specular": float(replace_lo)} if replace else {}),
        **({"capture_swaps": int(capture_swaps)} if capture_swaps else {}),
    }
    summary = {
        "database_size": len(materials),
        "eligible": int(len(eligible)),
        "representatives": n,
        "converged": bool(np.max(errors[eligible]) < threshold),
        "max_error": float(np.max(errors[eligible])),
        "mean_error_non_chart": float(np.mean(rest)) if rest.size else 0.0,
        "max_error_non_chart": float(np.max(rest)) if rest.size else 0.0,
        **({"replaced": swaps} if replace else {}),
        **({"capture_swapped": captured} if capture_swaps else {}),
    }
    chart = {
        "format": "pocketrefl-chart/1",
        "name": name,
        "size_mm": list(size),
        "tiles": tiles,
        "markers": markers,
        "target_card": target_card(window_mm, first_id=len(markers)),
        "design": {**settings, **summary},
    }
    order = {m: r for r, m in enumerate(picks)}
    candidates = set(eligible.tolist())
    report = {
        "format": "pocketrefl-chart-design/1",
        **settings,
        **summary,
        "counts": [{"threshold": float(t), "count": run.count_at(t)} for t in sorted(thresholds)],
        "trace_max_error": [float(v) for v in run.max_error],
        "materials": [
            {
                "name": m.name,
                "category": m.category,
                "error": float(errors[i]),
                "eligible": i in candidates,
                "pick": order.get(i),
                "phase": phases[order[i]] if i in order else None,
                "s": float(s[i]),
                "d": float(d[i]),
                **({} if capture_errors is None else {"capture_error": float(capture_errors[i])}),
            }
            for i, m in enumerate(materials)
        ],
    }
    return chart, report
