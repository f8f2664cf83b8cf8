"""Chart design (method.md §3): graph, geodesic pair, farthest points, max-error picks."""

from __future__ import annotations

import json

import numpy as np
import pytest
from chart_design_naive import distances, geodesic, select
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import nnls

from pocketrefl import InputError
from pocketrefl.brdf import from_descriptor, load_database, lobe_distance, save_merl, split
from pocketrefl.chart import chart_from_dict
from pocketrefl.chart.design import (
    capture_pairs,
    design_chart,
    distances_from_gram,
    geodesic_distances,
    geodesic_pair,
    lobe_gram,
    read_members,
    reconstruction_errors,
    replace_redundant,
    select_representatives,
    swap_in_capture,
)


def _vectors(seed, n, dim=12):
    """Non-negative 'lobes': random smooth bumps on a 1D grid (like sampled lobes)."""
    rng = np.random.default_rng(seed)
    x = np.linspace(0, 1, dim)
    c = rng.uniform(0, 1, n)
    w = rng.uniform(0.05, 0.4, n)
    return np.exp(-(((x[None, :] - c[:, None]) / w[:, None]) ** 2)) * rng.uniform(0.5, 2, (n, 1))


@settings(max_examples=40)
@given(st.integers(0, 10_000), st.integers(4, 14), st.integers(1, 4))
def test_geodesic_distances_match_floyd_warshall(seed, n, k):
    V = _vectors(seed, n, dim=3)
    D = distances(V)
    np.testing.assert_allclose(geodesic_distances(D, k), geodesic(D, k), rtol=1e-12, atol=1e-12)


def test_geodesic_pair_is_the_ends_of_an_arc():
    # points on a 300° arc of the unit circle: the direct farthest pair is about a diameter
    # apart (chord 2), the geodesic farthest pair is the two ends (arc length 5π/3)
    t = np.linspace(0, 5 * np.pi / 3, 31)
    P = np.stack([np.cos(t), np.sin(t)], axis=1)
    D = distances(P)
    assert geodesic_pair(geodesic_distances(D, 2)) == (0, 30)
    i, j = geodesic_pair(geodesic_distances(D, None))
    assert (i, j) != (0, 30) and D[i, j] == pytest.approx(np.max(D))
    # on the 1-NN graph (joined where it falls apart) the geodesic walks the 30 chords
    np.testing.assert_allclose(geodesic_distances(D, 1)[0, 30], 30 * D[0, 1], rtol=1e-9)


def test_disconnected_graph_is_joined_by_the_shortest_bridge():
    # two clusters far apart: 1-NN graphs fall apart, the bridge is the closest cross pair
    P = np.array([[0.0], [1.0], [2.0], [10.0], [11.5], [13.5]])
    D = distances(P)
    G = geodesic_distances(D, 1)
    assert np.all(np.isfinite(G))
    assert G[0, 5] == pytest.approx(13.5)  # along the line, through the 2 -> 10 bridge
    np.testing.assert_allclose(G, geodesic(D, 1))


@settings(max_examples=30)
@given(st.integers(0, 10_000), st.integers(1, 6))
def test_reconstruction_errors_match_scipy_nnls(seed, k):
    V = _vectors(seed, 12)
    g = V @ V.T
    picks = [3, 7, 1, 10, 5]
    D = distances(V)
    got = reconstruction_errors(g, picks, k=k)
    for m in range(len(V)):
        near = sorted(picks, key=lambda p: (D[m, p], picks.index(p)))[:k]
        _, r = nnls(V[near].T, V[m])
        want = 0.0 if m in picks else r / np.linalg.norm(V[m])
        assert got[m] == pytest.approx(want, abs=1e-7)


def test_large_sets_give_the_same_errors():
    # from 64 members on the NNLS problems go to the parallel batch solver
    V = _vectors(5, 80)
    picks = list(range(0, 80, 7))
    D = distances(V)
    got = reconstruction_errors(V @ V.T, picks, k=8)
    for m in range(80):
        near = sorted(picks, key=lambda p: (D[m, p], picks.index(p)))[:8]
        want = 0.0 if m in picks else nnls(V[near].T, V[m])[1] / np.linalg.norm(V[m])
        assert got[m] == pytest.approx(want, abs=1e-7)


def test_exact_mixtures_have_zero_error():
    # members that are non-negative mixtures of the picks are reconstructed exactly
    B = np.eye(4)
    rng = np.random.default_rng(1)
    V = np.vstack([B, rng.uniform(0, 1, (5, 4))])
    err = reconstruction_errors(V @ V.T, [0, 1, 2, 3], k=4)
    np.testing.assert_allclose(err, 0.0, atol=1e-7)
    # and a member orthogonal to every pick has error 1 (nothing of it can be rebuilt)
    assert reconstruction_errors(B @ B.T, [0, 1], k=2)[3] == pytest.approx(1.0)


@pytest.mark.parametrize("graph_k", [None, 2, 4])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_selection_matches_the_naive_reference(seed, graph_k):
    V = _vectors(seed, 16)
    picks, errs = select(V, threshold=0.03, k=4, graph_k=graph_k, farthest=4)
    d = select_representatives(V @ V.T, threshold=0.03, k=4, graph_k=graph_k, farthest=4)
    assert d.picks == picks
    np.testing.assert_allclose(d.errors, errs, atol=1e-7)
    assert d.phases[:2] == ["geodesic-pair"] * 2 and set(d.phases[2:4]) == {"farthest"}
    assert d.converged and np.max(d.errors) < 0.03


@settings(max_examples=15)
@given(st.integers(0, 10_000), st.sampled_from([0.02, 0.05, 0.1, 0.3]))
def test_a_run_answers_for_every_higher_threshold(seed, t):
    V = _vectors(seed, 14)
    g = V @ V.T
    full = select_representatives(g, threshold=0.0, k=3, farthest=3)
    alone = select_representatives(g, threshold=t, k=3, farthest=3)
    assert len(set(full.picks)) == len(full.picks)
    assert full.count_at(t) == len(alone.picks)
    assert alone.picks == full.picks[: len(alone.picks)]
    np.testing.assert_array_equal(reconstruction_errors(g, alone.picks, k=3), alone.errors)


def test_max_picks_and_bad_settings():
    V = _vectors(3, 10)
    d = select_representatives(V @ V.T, threshold=0.0, max_picks=5, farthest=3)
    assert len(d.picks) == 5 and not d.converged
    for kw, field in [
        ({"threshold": -1}, "threshold"),
        ({"k": 0}, "k"),
        ({"graph_k": 0}, "graph_k"),
        ({"farthest": 1}, "farthest"),
        ({"max_picks": 1}, "max_picks"),
    ]:
        with pytest.raises(InputError, match=field):
            select_representatives(V @ V.T, **kw)
    with pytest.raises(InputError, match="gram"):
        select_representatives(np.ones((1, 1)))


def test_gram_distances_are_eq4():
    lobes = [
        split(
            from_descriptor(
                {
                    "model": "microfacet",
                    "distribution": "ggx",
                    "alpha": a,
                    "fresnel": {"type": "dielectric", "eta": 1.5},
                }
            )
        ).lobe
        for a in (0.1, 0.3)
    ]
    D = distances_from_gram(lobe_gram(lobes, resolution="coarse"))
    assert D[0, 1] == pytest.approx(lobe_distance(*lobes, resolution="coarse"), rel=1e-6)
    assert D[0, 0] == 0.0


def _naive_errors(V, pk, k):
    """Every member's error by scipy's NNLS over its k nearest picks (a loop)."""
    out = np.zeros(len(V))
    for m in range(len(V)):
        if m in pk:
            continue
        near = sorted(pk, key=lambda j: (np.linalg.norm(V[m] - V[j]), pk.index(j)))[:k]
        res = nnls(V[near].T, V[m])[1]
        out[m] = res / np.linalg.norm(V[m])
    return out


def _naive_replace(V, picks, k):
    """Step 5 by brute force on the vectors: scipy's NNLS errors, the closest pair by a loop."""

    def errs(pk):
        return _naive_errors(V, pk, k)

    best = None
    for i in range(len(picks)):
        for j in range(i + 1, len(picks)):
            d = np.linalg.norm(V[picks[i]] - V[picks[j]])
            if best is None or d < best[0]:
                best = (d, i, j)
    options = []
    for slot in (best[1], best[2]):
        e = errs(picks[:slot] + picks[slot + 1 :])
        options.append((e.mean(), slot, e))
    _, slot, e = min(options, key=lambda o: (o[0], o[1]))
    trial = picks[:slot] + [int(np.argmax(e))] + picks[slot + 1 :]
    return trial if errs(trial).max() < errs(picks).max() else picks


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 3))
def test_replace_redundant_matches_the_naive_reference(seed, k):
    V = _vectors(seed, 14)
    V[1] = V[0] * 1.01 + 1e-3  # a near-duplicate pair among the picks: the redundant one
    g = V @ V.T
    picks = [0, 1, 5, 9, 12]
    got, swaps = replace_redundant(g, picks, k=k, rounds=1)
    assert got == _naive_replace(V, picks, k)
    if swaps:  # in place: every other pick keeps its position (the chart's tile layout)
        out, new, before, after = swaps[0]
        assert out in (0, 1) and new not in picks and after < before
        assert [p for p in got if p != new] == [p for p in picks if p != out]
        assert got.index(new) == picks.index(out)


def test_replace_redundant_stops_when_nothing_improves():
    # three exact mixtures of two picks: every error is zero, no swap can lower the largest
    V = np.array([[1.0, 0, 0], [0, 1.0, 0], [1, 1, 0], [2, 1, 0], [1, 3, 0]])
    got, swaps = replace_redundant(V @ V.T, [0, 1], k=2, rounds=3)
    assert got == [0, 1] and swaps == []
    with pytest.raises(InputError, match="distinct indices"):
        replace_redundant(V @ V.T, [0, 0], k=2)


def _naive_swap(V, picks, candidates, k):
    """Step 6's one round by brute force: every (slot, candidate), scipy's NNLS errors."""
    e0 = _naive_errors(V, picks, k)
    best = None
    for slot in range(len(picks)):
        for c in sorted(candidates):
            if c in picks:
                continue
            trial = picks[:slot] + [c] + picks[slot + 1 :]
            e = _naive_errors(V, trial, k)
            if best is None or e.mean() < best[0]:
                best = (e.mean(), trial, e)
    return best[1] if best[2].max() < e0.max() else list(picks)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 4))
def test_swap_in_capture_matches_the_naive_reference(seed, k):
    V = _vectors(seed, 12)
    picks, candidates = [0, 3, 5, 8], [1, 2, 9, 10, 11]
    got, swaps = swap_in_capture(V @ V.T, picks, candidates, k=k, rounds=1)
    assert got == _naive_swap(V, picks, candidates, k)
    if swaps:  # in place, and the mean and the largest error both fell
        out, new, mean0, mean1, max0, max1 = swaps[0]
        assert got.index(new) == picks.index(out) and new in candidates
        assert mean1 < mean0 and max1 < max0
        assert mean1 == pytest.approx(_naive_errors(V, got, k).mean(), rel=1e-6, abs=1e-9)


def test_swap_in_capture_stops_when_the_largest_error_cannot_fall():
    # exact mixtures of two picks: every error is zero already
    V = np.array([[1.0, 0, 0], [0, 1.0, 0], [1, 1, 0], [2, 1, 0], [1, 3, 0]])
    got, swaps = swap_in_capture(V @ V.T, [0, 1], [2, 3, 4], k=2, rounds=3)
    assert got == [0, 1] and swaps == []
    with pytest.raises(InputError, match="distinct indices"):
        swap_in_capture(V @ V.T, [0, 0], [2], k=2)
    with pytest.raises(InputError, match="candidates"):
        swap_in_capture(V @ V.T, [0, 1], [7], k=2)


def test_capture_pairs_are_the_default_capture_geometry():
    # one cell: the target's centre, the world origin (the simulator centres the target on
    # it); the view is towards the default camera at (x_c, 400, 500) mm, x_c the centre of
    # the target + gap + chart group, (gap + chart width) / 2 (simulate.scene.Scene.x_center)
    from pocketrefl.simulate.light import hand_path

    wi, wo = capture_pairs((85.0, 75.0), points=1, frames=20, samples=3)
    assert wi.shape == wo.shape == (20 * 3, 3)
    xc = (10.0 + 85.0) / 2
    eye = np.array([xc, 400.0, 500.0])
    np.testing.assert_allclose(wo, np.broadcast_to(eye / np.linalg.norm(eye), wo.shape))
    # the light: the default sweep's tube, 3 points per lit frame at 1/6, 1/2, 5/6 of it
    path = hand_path(20, x_center=xc)
    ends = path.endpoints()[path.on]
    mid = 0.5 * (ends[:, 0] + ends[:, 1])
    np.testing.assert_allclose(wi[1::3], mid / np.linalg.norm(mid, axis=1, keepdims=True))
    np.testing.assert_allclose(np.linalg.norm(wi, axis=1), 1.0)
    assert np.all(wi[:, 2] > 0)
    wi, wo = capture_pairs((85.0, 75.0), points=2, frames=5, samples=2)
    assert wi.shape == (4 * 5 * 2, 3) and len({tuple(v) for v in wo.round(9)}) == 4
    with pytest.raises(InputError, match="points"):
        capture_pairs((85.0, 75.0), points=0)


def test_lobe_gram_over_given_directions_is_the_weighted_sum():
    # g_mn = sum_p cos^2(theta_i) b_m b_n / sum_p cos^2(theta_i), written out
    rng = np.random.default_rng(3)
    wi = rng.normal(size=(50, 3))
    wi[:, 2] = np.abs(wi[:, 2])
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo = np.broadcast_to([0.0, 0.6, 0.8], wi.shape)
    lobes = [split(m.brdf()).lobe for m in load_database(category="metal")[:3]]
    g = lobe_gram(lobes, directions=(wi, wo))
    b = np.array([lb(wi, wo) for lb in lobes])
    c2 = wi[:, 2] ** 2
    np.testing.assert_allclose(g, (b * c2) @ b.T / c2.sum(), rtol=1e-12)
    with pytest.raises(InputError, match="directions"):
        lobe_gram(lobes, directions=(wi, wo[:3]))


def test_the_default_chart_takes_a_second_near_mirror_in_capture_space():
    # design step 6 of the shipped chart: over the pairs the default capture observes, the
    # near-mirror dielectrics were the worst-reconstructed (black-obsidian and
    # red-specular-plastic 22 %); one swap, the best of every (tile, pool member) pair,
    # puts specular-black-phenolic (Beckmann m = 0.0083) where ss440 was (among chrome,
    # chrome-steel and tungsten-carbide); a second round finds no swap that lowers the
    # largest error (black-fabric's, 8 %: not a tile candidate)
    from pocketrefl.chart import load_chart
    from pocketrefl.chart.default import default_chart_path

    design = json.loads(default_chart_path().read_text())["design"]
    (sw,) = design["capture_swapped"]
    assert (sw["out"], sw["in"]) == ("ss440", "specular-black-phenolic")
    assert sw["max_error_after"] < 0.5 * sw["max_error_before"]
    assert sw["mean_error_after"] < sw["mean_error_before"]
    chart = load_chart()
    assert "specular-black-phenolic" in chart.names and "ss440" not in chart.names


def test_the_default_chart_takes_a_near_mirror_dielectric():
    # the shipped chart's design step 5 (tools/make_default_chart.py): the first phases pick
    # among tiles with mean s >= 0.008, which no lobe sharper than chrome's (m = 0.0114)
    # reaches (the dielectrics' ~4 % Fresnel); one replacement from the tiles with mean
    # s >= 0.004 puts green-plastic (Beckmann m = 0.0053) where pink-fabric2 was, the more
    # redundant of the closest pair (beside green-fabric)
    from pocketrefl.chart import load_chart
    from pocketrefl.chart.default import default_chart_path

    design = json.loads(default_chart_path().read_text())["design"]
    assert [(r["out"], r["in"]) for r in design["replaced"]] == [("pink-fabric2", "green-plastic")]
    assert design["replaced"][0]["max_error_after"] < design["replaced"][0]["max_error_before"]
    chart = load_chart()
    assert "green-plastic" in chart.names and "pink-fabric2" not in chart.names
    ms = [t.descriptor["m"] for t in chart.specular if "m" in t.descriptor]
    assert min(ms) == pytest.approx(0.005304)


@pytest.fixture(scope="module")
def metals():
    return read_members(category=["rubber", "resin", "paper"])


def test_design_chart_is_a_valid_chart_with_markers(metals, tmp_path):
    chart, report = design_chart(metals, threshold=0.1, resolution="coarse", name="metals")
    c = chart_from_dict(json.loads(json.dumps(chart)))
    n = report["representatives"]
    assert len(c.specular) == n and len(c.tiles) == n + 1
    assert {t.name for t in c.specular} <= {m.name for m in metals}
    assert report["converged"] and report["max_error"] < 0.1
    assert c.markers and c.target_card["window_mm"] == [100.0, 100.0]
    ids = [m["id"] for m in c.markers] + [m["id"] for m in c.target_card["markers"]]
    assert len(set(ids)) == len(ids)
    counts = {r["threshold"]: r["count"] for r in report["counts"]}
    assert counts[0.1] == n
    assert np.all(np.diff([counts[t] for t in sorted(counts)]) <= 0)  # fewer for looser ones
    picked = {m["name"] for m in report["materials"] if m["pick"] is not None}
    assert picked == {t.name for t in c.specular}
    assert max(m["error"] for m in report["materials"]) == pytest.approx(report["max_error"])


def test_design_chart_replacements_are_in_place_round_after_round():
    # the whole database, 4 rounds from every material: each swap puts its newcomer in the
    # tile of the one it drops, so replaying the recorded swaps on the chart without them
    # gives the chart with them, tile for tile (two rounds here; the second drops a newcomer)
    db = load_database()
    kw = dict(threshold=0.0, max_tiles=23, graph_k=None, farthest=12, resolution="coarse")
    kw.update(min_specular=0.008, min_ratio=0.05)
    before, _ = design_chart(db, **kw)
    after, report = design_chart(db, replace=4, replace_min_specular=0.0, **kw)
    names = [t["name"] for t in before["tiles"]]
    swaps = after["design"]["replaced"]
    assert len(swaps) >= 2
    for sw in swaps:
        names[names.index(sw["out"])] = sw["in"]
        assert sw["max_error_after"] < sw["max_error_before"]
    assert names == [t["name"] for t in after["tiles"]]
    assert [t["rect_mm"] for t in after["tiles"]] == [t["rect_mm"] for t in before["tiles"]]
    phases = {m["name"]: m["phase"] for m in report["materials"]}
    assert {phases[sw["in"]] for sw in swaps if sw["in"] in names} == {"replace"}


def test_design_from_a_folder_of_merl_files(tmp_path):
    mats = load_database(category="metal")[:4]
    folder = tmp_path / "merl"
    folder.mkdir()
    for m in mats:
        save_merl(m.brdf(), folder / f"{m.name}.binary", resolution=(16, 16, 32))
    members = read_members(folder)
    assert [m.name for m in members] == sorted(m.name for m in mats)
    chart, _ = design_chart(
        members, threshold=0.0, max_tiles=3, farthest=2, resolution="coarse", base=tmp_path
    )
    files = [t["brdf"]["file"] for t in chart["tiles"][1:]]
    assert len(files) == 3 and all(f.startswith("merl/") for f in files)
    chart_from_dict(chart, base=tmp_path)
    with pytest.raises(InputError, match="no categories"):
        read_members(folder, category="metal")
    with pytest.raises(InputError, match="no MERL"):
        read_members(tmp_path)


def test_bad_selections_are_input_errors():
    with pytest.raises(InputError, match="categor"):
        read_members(category="unobtainium")
    with pytest.raises(InputError, match="at least 2"):
        read_members(category="leather")


def test_the_tool_rebuilds_the_shipped_default_chart(tmp_path, monkeypatch):
    # tools/make_default_chart.py is a thin caller of design_chart: it must rewrite the
    # committed file (same 23 references, same layout and markers, same text); the reported
    # statistics may differ in their last digits with the BLAS thread count (a matrix
    # product's summation order), so numbers compare to 1e-12 relative
    import runpy
    import sys
    from pathlib import Path

    from pocketrefl.chart.default import default_chart_path

    tool = Path(__file__).resolve().parents[2] / "tools" / "make_default_chart.py"
    out = tmp_path / "default_chart.json"
    monkeypatch.setattr(sys, "argv", [str(tool), "--out", str(out)])
    runpy.run_path(str(tool), run_name="__main__")
    _assert_same_json(json.loads(out.read_text()), json.loads(default_chart_path().read_text()))


def _assert_same_json(a, b, where="$"):
    """``a == b`` with floats to 1e-12 relative: the same keys, order, strings and integers."""
    assert type(a) is type(b), where
    if isinstance(a, dict):
        assert list(a) == list(b), where
        for k in a:
            _assert_same_json(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same_json(x, y, f"{where}[{i}]")
    elif isinstance(a, float):
        assert a == pytest.approx(b, rel=1e-12, abs=1e-15), where
    else:
        assert a == b, where
