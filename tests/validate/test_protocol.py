"""The validation protocol: its plan, its summaries, the span floor, the pictures, quick mode."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from pocketrefl._shared.errors import InputError
from pocketrefl.brdf import Lambert, get_material
from pocketrefl.chart import load_chart
from pocketrefl.validate.errors import span_errors
from pocketrefl.validate.pictures import sphere_render
from pocketrefl.validate.protocol import (
    GOAL,
    HOLDOUT_RATIO,
    PAPER,
    PARTS,
    holdout_ratios,
    plan,
    reaches,
    summarize,
    targets_table,
)


def test_full_plan_covers_every_part_once():
    cases = plan(False)
    assert [c.name for c in cases][0] == "main"
    # ablations are main's variants; the sweeps share one baseline capture
    assert {c.part for c in cases} == (set(PARTS) - {"ablations"}) | {"sweep"}
    assert {c.chart for c in cases} == {"default", "holdout", "designed"}
    assert len(cases[0].materials) >= 100  # the paper's protocol: the whole database
    assert {"paper", "no DTW", "k=1", "k=12", "no repair"} <= set(cases[0].variants)
    assert len({c.name for c in cases}) == len(cases)
    frames = {c.setup.frames for c in cases if c.part == "robustness"}
    assert frames == {900, 450, 225}
    sizes = {c.setup.target_mm for c in cases if c.part in ("locality", "holdout")}
    assert {50.0, 100.0, 200.0} <= sizes | {100.0}


def test_exposure_part_is_the_main_case_at_the_guides_exposure():
    from pocketrefl.validate.protocol import GUIDE_EV, _stamp

    main, guide = plan(False, ["main", "exposure"])
    assert guide.part == "exposure" and guide.setup.exposure_ev == GUIDE_EV < 0
    # the same capture but for the exposure: same size, materials, chart
    assert replace(guide.setup, exposure_ev=0.0) == main.setup
    assert guide.materials == main.materials and guide.chart == main.chart
    assert "local+bound" in guide.variants and "paper" in guide.variants
    # captures stamped before the field existed stay reusable; a compensated one differs
    assert "exposure_ev" not in _stamp(main)["setup"]
    assert _stamp(guide)["setup"]["exposure_ev"] == GUIDE_EV


def test_plan_parts_and_errors():
    assert [c.part for c in plan(False, ["main"])] == ["main"]
    assert plan(False, ["main"])[0].variants == ["paper"]
    assert len(plan(True)) == 1
    with pytest.raises(InputError, match="unknown validation part"):
        plan(False, ["mian"])


def test_plan_keeps_only_the_variants_asked_for(tmp_path):
    full = plan(False, ["main", "ablations", "locality"])
    kept = plan(False, ["main", "ablations", "locality"], ["paper", "local+bound"])
    assert [c.name for c in kept] == [c.name for c in full]
    assert all(c.variants == ["paper", "local+bound"] for c in kept)
    # in each case's own order; a case left with none is dropped
    assert [c.variants for c in plan(False, ["main", "ablations"], ["local", "no DTW"])] == [
        ["no DTW", "local"]
    ]
    assert plan(False, ["main"], ["local+bound"]) == []
    with pytest.raises(InputError, match="unknown validation variant 'locale'"):
        plan(False, ["main"], ["locale"])
    from click.testing import CliRunner

    from pocketrefl.cli import main

    out = tmp_path / "val"
    args = ["validate", "-o", str(out), "--parts", "main", "--variants", "x", "--no-progress"]
    r = CliRunner().invoke(main, args)
    assert r.exit_code != 0 and "unknown validation variant 'x'" in r.output
    assert not out.exists()  # nothing made before the plan is checked
    args[args.index("x")] = "local+bound"  # a known variant that no case of main runs
    r = CliRunner().invoke(main, args)
    assert r.exit_code != 0 and "no case of these parts" in r.output and not out.exists()


def test_summarize_average_worst_and_groups():
    per = {
        "a": {
            "whole": 0.1,
            "theta80": 0.05,
            "observed": 0.02,
            "span_floor": 0.01,
            "on_chart": True,
            "measured": True,
            "specular_bias": -0.2,
        },
        "b": {
            "whole": 0.3,
            "theta80": 0.15,
            "observed": None,
            "span_floor": 0.02,
            "on_chart": False,
            "specular_bias": None,
        },
    }
    s = summarize(per)
    assert s["average"] == pytest.approx(0.2) and s["worst"] == pytest.approx(0.3)
    assert s["observed"] == {"average": 0.02, "worst": 0.02, "n": 1}
    assert s["on_chart"]["whole"]["average"] == pytest.approx(0.1)
    assert s["off_chart"]["whole"]["worst"] == pytest.approx(0.3)
    assert s["off_chart"]["observed"]["n"] == 0
    assert s["specular_bias"] == pytest.approx(-0.2)
    assert s["measured"]["whole"] == {"average": 0.1, "worst": 0.1, "n": 1}
    assert s["authored"]["whole"]["n"] == 0  # b's origin is not given: in neither group
    # 2 % / 2 % observed is within the goal; 10 % / 15 % (θ ≤ 80°) and 20 % / 30 % (whole)
    # have their average above the paper's 8 %
    assert s["reaches"] == {"observed": "goal", "theta80": None, "whole": None}


def test_reaches_the_targets_at_their_edges():
    # the paper: 8 % average, 16 % worst (Ren et al. 2011, §8); the goal: half of each
    assert PAPER == {"average": 0.08, "worst": 0.16} and GOAL == {"average": 0.04, "worst": 0.08}
    assert reaches({"average": 0.04, "worst": 0.08}) == "goal"  # both bounds inclusive
    assert reaches({"average": 0.04, "worst": 0.0801}) == "paper"
    assert reaches({"average": 0.0401, "worst": 0.01}) == "paper"
    assert reaches({"average": 0.08, "worst": 0.16}) == "paper"
    assert reaches({"average": 0.01, "worst": 0.161}) is None  # one bad material is enough
    assert reaches({"average": 0.081, "worst": 0.1}) is None
    assert reaches({"average": None, "worst": None, "n": 0}) is None


def _case(part, label, **variants):
    stats = lambda a, w: {"average": a, "worst": w, "n": 3}  # noqa: E731
    return {
        "part": part,
        "label": label,
        "variants": {
            v: {
                "summary": {
                    "observed": stats(a, w),
                    "theta80": stats(2 * a, 2 * w),
                    "whole": stats(10 * a, 10 * w),
                    "measured": {"observed": stats(None, None)},
                }
            }
            for v, (a, w) in variants.items()
        },
    }


def test_holdout_ratios_against_the_sweep_baseline():
    result = {
        "cases": {
            "sweep": _case("sweep", "sweep baseline", paper=(0.10, 0.40), fit=(0.02, 0.04)),
            "holdout": _case("holdout", "hold-out chart", paper=(0.12, 0.40), fit=(0.02, 0.07)),
        }
    }
    r = holdout_ratios(result)
    assert set(r) == {"paper", "fit"}
    assert r["paper"] == {
        "average": pytest.approx(1.2),
        "worst": pytest.approx(1.0),
        "within": True,
    }
    assert r["fit"]["worst"] == pytest.approx(1.75) and r["fit"]["worst"] > HOLDOUT_RATIO
    assert r["fit"]["within"] is False  # the mean within 1.5×, the worst not
    del result["cases"]["sweep"]
    assert holdout_ratios(result) == {}  # nothing to compare with


def test_targets_table_marks_each_metric():
    from rich.console import Console

    result = {"cases": {"main": _case("main", "", paper=(0.5, 2.0), fit=(0.03, 0.07))}}
    for case in result["cases"].values():
        for ev in case["variants"].values():
            ev["summary"]["measured"]["observed"] = {"average": 0.07, "worst": 0.15, "n": 2}
    console = Console(width=120, record=True, color_system=None)
    console.print(targets_table(result))
    text = console.export_text()
    rows = {
        ln.split()[0]: ln.split() for ln in text.splitlines() if ln.startswith("   ") and ln.strip()
    }
    # fit: observed 3 / 7 % (the goal), θ ≤ 80° 6 / 14 % (the paper's), whole 30 / 70 %
    # (neither), the MERL materials 7 / 15 % (the paper's)
    assert rows["fit"] == ["fit", "3.0/7.0", "goal", "6.0/14.0", "paper", "30.0/70.0"] + [
        "7.0/15.0",
        "paper",
    ]
    assert rows["paper"] == ["paper", "50.0/200.0", "100.0/400.0", "500.0/2000.0"] + [
        "7.0/15.0",
        "paper",
    ]


def test_span_floor_is_zero_on_the_chart_and_positive_off_it():
    chart = load_chart()
    tile = chart.specular[0]
    off = get_material("brass") if "brass" not in chart.names else get_material("steel")
    e = span_errors(
        chart, {"lambert": Lambert([0.5, 0.3, 0.2]), "tile": tile.brdf, "off": off.brdf()}
    )
    assert e["lambert"] < 1e-6  # exactly the 1/π basis function
    assert e["tile"] < 0.02  # one lobe shared by the channels: exact up to its colour
    assert e["off"] > e["tile"]


def test_sphere_render_of_a_lambertian_sphere_is_the_cosine_law():
    albedo = np.array([0.8, 0.5, 0.2])
    light = np.array([0.0, 0.0, 1.0])
    img = sphere_render(Lambert(albedo).eval, size=65, light=light)
    c = img[32, 32]  # the centre: normal = view = light, cos = 1 (up to the pixel's offset)
    np.testing.assert_allclose(c, albedo / np.pi, rtol=1e-3)
    # radiance falls as cos θ with the normal's angle: at radius ρ, cos θ = sqrt(1 − ρ²)
    x = ((np.arange(65) + 0.5) / 65 * 2 - 1) * 1.08
    j = 50
    rho2 = x[j] ** 2 + x[32] ** 2
    np.testing.assert_allclose(img[32, j], albedo / np.pi * np.sqrt(1 - rho2), rtol=1e-9)
    assert np.all(img[0, 0] == 0)  # outside the silhouette


@pytest.mark.slow
def test_quick_validation_writes_its_json_and_pictures(tmp_path, monkeypatch):
    """``pocketrefl validate --quick --json FILE``: the CI smoke run of the protocol."""
    from click.testing import CliRunner

    from pocketrefl.cli import main

    out, js = tmp_path / "val", tmp_path / "v.json"
    r = CliRunner().invoke(
        main, ["validate", "--quick", "-o", str(out), "--json", str(js), "--no-progress"]
    )
    assert r.exit_code == 0, r.output
    res = json.loads(js.read_text())
    assert res == json.loads((out / "validation.json").read_text())
    assert 0 < res["average"] <= res["worst"]
    quick = res["cases"]["quick"]["variants"]
    assert set(quick) == {"paper", "no DTW", "local", "local+bound"}
    mats = quick["paper"]["materials"]
    assert len(mats) == len(plan(True)[0].materials)
    # the chart cannot do better than its span: no material beats its floor
    for m in mats.values():
        assert m["whole"] >= m["span_floor"] * (1 - 1e-6)
        assert 0 <= m["clipped_all"] <= 1
    # the quick target's polished iron clips white (every channel), its matte paints never
    assert mats["iron-polished"]["clipped_all"] > 0
    assert min(m["clipped_all"] for m in mats.values()) == 0
    sm = quick["paper"]["summary"]
    assert sm["observed"]["average"] >= sm["span_floor_observed"]["average"]
    assert (out / "fig8.png").stat().st_size > 10_000
    assert (out / "worst.png").stat().st_size > 10_000
    assert not (out / "sweeps.png").exists()  # no sweep in the quick mode
    assert res["headline"] == {"case": "quick", "variant": "paper"}
    assert res["paper"] == PAPER and res["goal"] == GOAL
    assert sm["reaches"] == {k: reaches(sm[k]) for k in ("observed", "theta80", "whole")}
    assert "holdout_ratio" not in res  # no hold-out case in the quick mode
    # the paper's kind of material (the database's measurements) among the quick target's 17
    measured = [m for m in mats.values() if m["measured"]]
    assert 0 < len(measured) < len(mats)
    assert res["measured"]["observed"]["n"] == len(measured)
    assert res["measured"]["observed"]["worst"] == max(m["observed"] for m in measured)
    assert "measured (MERL) materials" in r.output
    # the environment the figures were measured in
    env = res["environment"]
    assert env["packages"]["numpy"] == np.__version__ and env["cpu_count"] >= 1
    assert not any(v["reused"] for v in quick.values())
    # a rerun reuses the cached capture and every reconstruction, with the same figures
    stamp = (out / "captures" / "quick" / "validation-case.json").stat().st_mtime_ns
    r = CliRunner().invoke(main, ["validate", "--quick", "-o", str(out), "--no-progress"])
    assert r.exit_code == 0, r.output
    assert (out / "captures" / "quick" / "validation-case.json").stat().st_mtime_ns == stamp
    assert r.output.count("reconstruction reused") == len(quick)
    again = json.loads((out / "validation.json").read_text())["cases"]["quick"]["variants"]
    for v, ev in again.items():
        assert ev["reused"] and ev["materials"] == quick[v]["materials"]
        assert ev["summary"] == quick[v]["summary"]
    # a plan whose case has no ``paper`` variant runs too: its first variant heads the JSON
    from pocketrefl.validate import protocol

    # and an ``exposure`` case (here the same capture, linked) gets its top-level figures
    cases = plan(True)
    cases[0].variants = ["no DTW"]
    guide = replace(cases[0], name="guide", part="exposure", label="the guide's exposure")
    guide.variants = ["paper", "no DTW"]
    cases.append(guide)
    (out / "captures" / "guide").symlink_to(out / "captures" / "quick")
    monkeypatch.setattr(protocol, "plan", lambda q=False, parts=PARTS, variants=None: cases)
    got = protocol.run_validation(out, quick=True, progress=False)
    assert got["headline"] == {"case": "quick", "variant": "no DTW"}
    no_dtw = res["cases"]["quick"]["variants"]["no DTW"]["summary"]
    assert got["average"] == no_dtw["average"]
    assert got["exposure"]["case"] == "guide" and got["exposure"]["variant"] == "no DTW"
    assert got["exposure"]["observed"] == no_dtw["observed"]
    assert got["exposure"]["measured"] == no_dtw["measured"]
    assert (out / "fig8.png").stat().st_size > 10_000


def _fake_variant(rng, n):
    errs = np.sort(rng.uniform(0.01, 3.0, n))
    mats = {
        f"m{i}": {
            "whole": e,
            "observed": e / 4,
            "span_floor": e / 10,
            "span_floor_observed": e / 40,
        }
        for i, e in enumerate(errs)
    }
    return {"materials": mats}


def test_fig8_draws_the_main_case_and_every_other_case(tmp_path):
    """The Fig. 8 plot from figures alone: headline bars, other cases with 1 or 3 variants."""
    from pocketrefl.validate.pictures import fig8

    rng = np.random.default_rng(0)
    result = {
        "headline": {"case": "main", "variant": "k=4"},
        "cases": {
            "main": {"variants": {v: _fake_variant(rng, 30) for v in ("k=4", "local")}},
            "sweep": {
                "label": "sweep baseline",
                "variants": {v: _fake_variant(rng, 9) for v in ("k=4", "a", "b")},
            },
            "one": {"variants": {"x": _fake_variant(rng, 1)}},
        },
    }
    path = fig8(result, tmp_path / "fig8.png")
    assert path.stat().st_size > 10_000
    alone = fig8({"cases": {"main": result["cases"]["main"]}}, tmp_path / "alone.png")
    assert alone.stat().st_size > 10_000


def test_observed_geometry_matches_a_frame_by_frame_loop(tmp_path):
    """The vectorized observed directions equal the obvious loop over frames and tube points."""
    from pocketrefl.validate.groundtruth import observed_directions

    rng = np.random.default_rng(3)
    gt = tmp_path / "ground_truth"
    gt.mkdir()
    eye = [10.0, 400.0, 500.0]
    frames = [
        {
            "frame": i,
            "on": i > 0,
            "p0": list(rng.normal(0, 300, 3) + [0, 0, 1000]),
            "p1": list(rng.normal(0, 300, 3) + [0, 0, 1000]),
        }
        for i in range(6)
    ]
    (gt / "camera.json").write_text(json.dumps({"eye_mm": eye}))
    (gt / "light_path.json").write_text(json.dumps({"frames": frames}))
    (tmp_path / "capture.json").write_text(json.dumps({"target": {"size_mm": [100, 80]}}))
    wi, wo = observed_directions(tmp_path, (30.0, 50.0), samples=3)
    p = np.array([30.0 - 50, 50.0 - 40, 0.0])
    want = []
    for f in frames[1:]:
        for u in (1 / 6, 3 / 6, 5 / 6):
            q = np.array(f["p0"]) + u * (np.array(f["p1"]) - np.array(f["p0"]))
            want.append((q - p) / np.linalg.norm(q - p))
    np.testing.assert_allclose(wi, np.array(want), rtol=1e-12)
    np.testing.assert_allclose(wo, np.tile((eye - p) / np.linalg.norm(eye - p), (15, 1)))


def test_span_floor_in_gram_form_equals_scipy_nnls_on_the_weighted_samples():
    """The Gram-form floor equals scipy's NNLS on the √W-weighted quadrature rows."""
    from scipy.optimize import nnls

    from pocketrefl.brdf.metrics import max_albedo
    from pocketrefl.validate.errors import Metric

    chart = load_chart()
    brdf = get_material("steel").brdf()
    got = span_errors(chart, {"m": brdf}, max_angle_deg=60)["m"]
    m = Metric(chart, max_angle_deg=60)
    sw = np.sqrt(m.W / m.D)[:, None]
    rho = brdf.eval(m.wi, m.wo) * sw
    res2 = [nnls(m.Phi * sw, rho[:, c])[1] ** 2 for c in range(3)]
    assert got == pytest.approx(np.sqrt(np.mean(res2)) / max_albedo(brdf), rel=1e-6)


@pytest.mark.slow
def test_holdout_chart_excludes_the_target_materials():
    from pocketrefl.validate.protocol import holdout_chart

    case = next(c for c in plan(False, ["holdout"]) if c.part == "holdout")
    chart = holdout_chart(case.materials)
    assert len(chart.specular) == 23
    assert not set(chart.names) & set(case.materials)
    assert len(set(load_chart().names) & set(case.materials)) > 0  # the default chart has some


def test_sweeps_are_grouped_by_the_setting_they_vary_and_plotted(tmp_path):
    """The full plan's sweep cases, by setting, in increasing value with the baseline among
    them; the hold-out (another chart, the same setup) in none; the plot from figures alone."""
    from dataclasses import asdict

    from pocketrefl.validate.pictures import sweep_settings, sweeps_plot

    rng = np.random.default_rng(1)

    def variant():
        e = rng.uniform(0.005, 0.3, 2)
        return {"summary": {"observed": {"average": float(e.min()), "worst": float(e.max())}}}

    cases = plan(parts=["locality", "robustness", "holdout"])
    result = {
        "cases": {
            c.name: {
                "part": c.part,
                "chart": c.chart,
                "setup": asdict(c.setup),
                "variants": {v: variant() for v in c.variants},
            }
            for c in cases
        }
    }
    groups = sweep_settings(result)
    assert groups["target_mm"] == ["sweep-target_mm50.0", "sweep", "sweep-target_mm200.0"]
    assert groups["frames"] == ["sweep-frames225", "sweep-frames450", "sweep"]
    assert set(groups) == {
        "target_mm", "distance", "full_well", "exposure_jitter", "speed_variation", "frames"
    }  # fmt: skip
    assert not any("holdout" in names for names in groups.values())
    assert sweeps_plot(result, tmp_path / "sweeps.png").stat().st_size > 10_000
    del result["cases"]["sweep"]  # no baseline: no plot
    assert sweep_settings(result) == {}
    assert sweeps_plot(result, tmp_path / "none.png") is None
    assert not (tmp_path / "none.png").exists()


def test_a_reconstruction_is_reused_only_under_the_same_stamp(tmp_path, monkeypatch):
    """``reconstruction``: saved with its stamp; reused when case, variant and code match."""
    import pocketrefl.pipeline as pipeline
    from pocketrefl.svbrdf import SVBRDF, save
    from pocketrefl.validate import protocol

    chart = load_chart()
    rng = np.random.default_rng(0)
    calls = []

    def fake_reconstruct(capture, out, *, resolution, progress, **settings):
        calls.append(settings)
        J = len(chart.specular)
        sv = SVBRDF(
            np.array([100.0, 100.0]),
            rng.random((2, 2, 3)).astype(np.float32),
            rng.random((2, 2, 3)).astype(np.float32),
            rng.integers(0, J, (2, 2, 1)).astype(np.int16),
            np.ones((2, 2, 1), np.float32),
            np.zeros((2, 2), np.float32),
            chart,
        )
        save(sv, out)

    monkeypatch.setattr(pipeline, "reconstruct", fake_reconstruct)
    case = plan(True)[0]
    code = {"source": "a", "environment": {"numpy": "1"}}
    folder = tmp_path / "reconstructions" / case.name
    sv1, sec1, reused1 = protocol.reconstruction(case, "no DTW", tmp_path, folder, code)
    assert not reused1 and calls == [{"align": False}] and sec1 >= 0
    assert (folder / "no-DTW" / "svbrdf.json").exists() and (folder / "no-DTW.json").exists()
    sv2, sec2, reused2 = protocol.reconstruction(case, "no DTW", tmp_path, folder, code)
    assert reused2 and len(calls) == 1 and sec2 == pytest.approx(sec1)
    np.testing.assert_array_equal(sv2.diffuse, sv1.diffuse)  # the saved maps, read back
    # another variant, other code or another case: made again
    protocol.reconstruction(case, "local+bound", tmp_path, folder, code)
    assert len(calls) == 2 and (folder / "local+bound" / "svbrdf.json").exists()
    protocol.reconstruction(case, "no DTW", tmp_path, folder, {**code, "source": "b"})
    assert len(calls) == 3
    other = replace(case, setup=replace(case.setup, seed=1))
    protocol.reconstruction(other, "no DTW", tmp_path, folder, {**code, "source": "b"})
    assert len(calls) == 4
    # a folder whose stamp is gone (a crash between the maps and the stamp) is made again
    (folder / "no-DTW.json").unlink()
    protocol.reconstruction(other, "no DTW", tmp_path, folder, {**code, "source": "b"})
    assert len(calls) == 5
    # and so is one whose capture was written again since
    protocol.reconstruction(other, "no DTW", tmp_path, folder, {**code, "source": "b"})
    assert len(calls) == 5
    (tmp_path / "capture.json").write_text("{}")
    protocol.reconstruction(other, "no DTW", tmp_path, folder, {**code, "source": "b"})
    assert len(calls) == 6


def test_source_digest_follows_paths_and_contents(tmp_path):
    from pocketrefl._shared.environment import source_digest

    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "data.json").write_text("{}")
    d0 = source_digest(tmp_path)
    assert len(d0) == 64 and source_digest(tmp_path) == d0
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / "a.cpython-311.pyc").write_bytes(b"\x00")
    assert source_digest(tmp_path) == d0  # caches do not count
    (tmp_path / "a.py").write_text("x = 2\n")
    d1 = source_digest(tmp_path)
    assert d1 != d0
    (tmp_path / "sub" / "data.json").rename(tmp_path / "data.json")
    assert source_digest(tmp_path) != d1  # the same bytes under another path
    assert source_digest() == source_digest()  # the installed package's
