"""The paper's validation (§8, Figs. 8 and 10) as a reproducible benchmark: ``pocketrefl validate``.

Protocol (Ren et al. 2011, §8): a 10 cm × 10 cm virtual target made of database materials as
tiles, beside the chart, captured by the simulator's default camera under a hand-carried tube
(LDR frames: noise, auto-exposure, clipping), reconstructed by the full pipeline, and every
material's error measured with the metric of Ngan et al. 2005: over the whole hemisphere (the
paper's figure), over θ_i, θ_o ≤ 80° and over the (light, view) pairs the capture observed.

The run has parts, each a list of *cases* (a simulated capture) and *variants* (a
reconstruction of a case with one switch changed):

``main``
    Every database material on the full-size capture, reconstructed as the paper does.
``ablations``
    The main capture reconstructed without DTW (Fig. 10: the bias of the specular
    coefficient), with k = 1 … 12 and without the saturation repair; on-chart vs off-chart
    materials are split from the main result.
``locality``
    Target size 5, 10, 20 cm and camera distance × 0.7, 1, 1.5 (a smaller sweep capture).
``robustness``
    Noise (full-well 1000 … 16000 e⁻), per-frame exposure jitter, uneven hand speed, fewer
    frames (900, 450, 225).
``holdout``
    The sweep target with a chart designed from the database without the target's materials.
``designed``
    The sweep target with the chart ``pocketrefl chart design`` makes from the whole database
    at its default 5 % threshold (more references than the default chart's 23).

Every sweep case (and the main case with the ablations) is also reconstructed with the
``local`` variant: the chart's references rendered at every texel with the camera and light
path estimated from the capture (:mod:`pocketrefl.reconstruct.locality`), and with
``local+bound``: the same with the clipped samples as lower bounds on the fit
(``clipped="bound"``); ``paper`` stays the paper's method, the baseline. The ablations also
have ``bound`` (the paper's method with the bounds).

Captures are cached under ``OUT/captures/<case>/`` and reconstructions under
``OUT/reconstructions/<case>/<variant>/`` with a stamp of the code that made them
(:func:`reconstruction`): an interrupted run resumes at the variant it was on.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .._shared.environment import environment, source_digest
from .._shared.errors import InputError
from .._shared.io import write_json_atomic
from .._shared.progress import Timings, console

__all__ = [
    "GOAL",
    "PAPER",
    "PARTS",
    "Setup",
    "VARIANTS",
    "Case",
    "plan",
    "reconstruction",
    "run_validation",
    "holdout_ratios",
    "reaches",
    "summarize",
    "targets_table",
]

#: The paper's figures (Ren et al. 2011, §8): average and worst RMS error over the 100 materials.
PAPER = {"average": 0.08, "worst": 0.16}
#: The project's goal (half the paper's figures; the hold-out chart within ``HOLDOUT_RATIO`` of
#: the default chart's figures on the same target).
GOAL = {"average": 0.04, "worst": 0.08}
HOLDOUT_RATIO = 1.5
#: The metrics a summary's ``reaches`` judges, in the order they are printed.
TARGET_METRICS = ("observed", "theta80", "whole")
METRIC_HEADS = {"observed": "observed pairs", "theta80": "θ ≤ 80°", "whole": "whole hemisphere"}
#: Every 3rd lit frame's directions for the observed-direction errors (see ObservedGeometry.at).
OBSERVED_STEP = 3
PARTS = ("main", "ablations", "exposure", "locality", "robustness", "holdout", "designed")
#: The capture guide's exposure compensation (stops): the ``exposure`` part's main-size case.
GUIDE_EV = -1.0
FORMAT = "pocketrefl-validation/1"


@dataclass(frozen=True)
class Setup:
    """One simulated capture of the protocol (defaults: the full-size main capture)."""

    width: int = 1280
    height: int = 720
    frames: int = 900
    resolution: int = 128
    target_mm: float = 100.0
    distance: float = 1.0  # camera distance, × the default camera's
    full_well: float = 4000.0  # electrons at full scale (shot noise)
    exposure_jitter: float = 0.0  # sd of the per-frame log-exposure error
    speed_variation: float = 0.4  # relative wander of the hand's speed
    seed: int = 0
    exposure_ev: float = 0.0  # the auto-exposure's compensation, stops (Sensor)


#: Reconstruction variants (keyword arguments of :func:`pocketrefl.pipeline.reconstruct`).
VARIANTS: dict[str, dict[str, Any]] = {
    "paper": {},
    "no DTW": {"align": False},
    "k=1": {"k": 1},
    "k=2": {"k": 2},
    "k=4": {"k": 4},
    "k=12": {"k": 12},
    "no repair": {"repair": False},
    # the chart's references rendered at every texel with the camera and light path estimated
    # from the capture (pocketrefl.reconstruct.locality): the project's answer to locality;
    # with candidate neighbourhoods that hold every reference (the drawn ones never hold the
    # chart's sharpest lobes)
    "local": {"references": "local", "neighbourhoods": "cover"},
    # clipped samples as lower bounds on the fit instead of dropped (solve_pixels, clipped=)
    "bound": {"clipped": "bound"},
    "local+bound": {"references": "local", "clipped": "bound", "neighbourhoods": "cover"},
}
#: The variants of every sweep case: the paper's method (the baseline) and the project's.
SWEEP_VARIANTS = ("paper", "local", "local+bound")


@dataclass
class Case:
    """A capture to simulate and the variants to reconstruct it with."""

    name: str
    part: str
    setup: Setup
    materials: list[str]
    variants: list[str] = field(default_factory=lambda: ["paper"])
    chart: str = "default"  # "default", "holdout" or "designed"
    label: str = ""


def _materials(step: int) -> list[str]:
    """Every ``step``-th database material (all for step 1), in database order."""
    from ..brdf import load_database

    names = [m.name for m in load_database()]
    return names[::step]


def plan(
    quick: bool = False, parts: Sequence[str] = PARTS, variants: Sequence[str] | None = None
) -> list[Case]:
    """The cases of a run: the full protocol, or the ``quick`` smoke version (a few minutes).

    ``variants`` keeps only those variants in every case (a case left with none is dropped):
    e.g. ``["paper", "local+bound"]`` for a sweep in half the time.
    """
    for p in parts:
        if p not in PARTS:
            raise InputError(
                f"unknown validation part {p!r}", field="parts", value=p, hint=f"Valid: {PARTS}"
            )
    if variants is None:
        return _plan(quick, parts)
    known = list(VARIANTS)  # every case's variants, the sweeps' among them
    for v in variants:
        if v not in known:
            raise InputError(
                f"unknown validation variant {v!r}",
                field="variants",
                value=v,
                hint=f"Valid: {', '.join(known)}",
            )
    cases = []
    for c in _plan(quick, parts):
        c.variants = [v for v in c.variants if v in variants]
        if c.variants:
            cases.append(c)
    return cases


def _plan(quick: bool, parts: Sequence[str]) -> list[Case]:
    if quick:
        quick_setup = Setup(width=320, height=180, frames=240, resolution=32)
        variants = ["paper", "no DTW", "local", "local+bound"]
        cases = [Case("quick", "main", quick_setup, _materials(8), variants)]
        return [c for c in cases if c.part in parts]
    main = Case("main", "main", Setup(), _materials(1), ["paper"])
    if "ablations" in parts:
        main.variants = list(VARIANTS)
    sweep = Setup(width=640, height=360, resolution=64)
    mats = _materials(4)
    cases = [main] if ("main" in parts or "ablations" in parts) else []
    if "exposure" in parts:  # the main case captured as the guide says: what clipping costs
        guide = replace(Setup(), exposure_ev=GUIDE_EV)
        label = f"main, exposure {GUIDE_EV:+g} EV"
        cases.append(
            Case(
                f"main-ev{GUIDE_EV:g}",
                "exposure",
                guide,
                _materials(1),
                ["paper", "local+bound"],
                label=label,
            )
        )

    def add(part: str, label: str, **kw: Any) -> None:
        s = replace(sweep, **kw)
        name = "sweep" if s == sweep else "sweep-" + "-".join(f"{k}{v}" for k, v in kw.items())
        if any(c.name == name for c in cases):
            return
        cases.append(Case(name, part, s, mats, list(SWEEP_VARIANTS), label=label))

    if {"locality", "robustness", "holdout", "designed"} & set(parts):
        add("sweep", "sweep baseline")
    if "locality" in parts:
        for mm in (50.0, 200.0):
            add("locality", f"target {mm / 10:g} cm", target_mm=mm)
        for f in (0.7, 1.5):
            add("locality", f"camera distance x{f:g}", distance=f)
    if "robustness" in parts:
        for fw in (1000.0, 16000.0):
            add("robustness", f"full well {fw:g} e-", full_well=fw)
        for j in (0.05, 0.15):
            add("robustness", f"exposure jitter {j:g}", exposure_jitter=j)
        for v in (0.0, 0.8):
            add("robustness", f"hand speed variation {v:g}", speed_variation=v)
        for n in (450, 225):
            add("robustness", f"{n} frames", frames=n)
    if "holdout" in parts:
        v, label = list(SWEEP_VARIANTS), "hold-out chart"
        cases.append(Case("holdout", "holdout", sweep, mats, v, "holdout", label))
    if "designed" in parts:
        v, label = list(SWEEP_VARIANTS), "chart designed at 5 %"
        cases.append(Case("designed", "designed", sweep, mats, v, "designed", label))
    return cases


# -- simulation -----------------------------------------------------------------------------


def holdout_chart(exclude: Sequence[str]):
    """A chart designed like the default one, from the database's measured materials but
    ``exclude`` (the hold-out target's materials)."""
    from ..brdf import load_database
    from ..chart import chart_from_dict
    from ..chart.design import DEFAULT_CHART_SETTINGS, design_chart

    skip = set(exclude)
    pool = [m for m in load_database(measured=True) if m.name not in skip]
    chart, _ = design_chart(pool, name="holdout", **DEFAULT_CHART_SETTINGS)
    return chart_from_dict(chart)


def designed_chart():
    """The chart ``pocketrefl chart design`` makes from the whole database (threshold 5 %)."""
    from ..brdf import load_database
    from ..chart import chart_from_dict
    from ..chart.design import design_chart

    chart, _ = design_chart(load_database(), name="designed-5pct")
    return chart_from_dict(chart)


def _grid(n: int) -> tuple[int, int]:
    cols = math.ceil(math.sqrt(n))
    return cols, math.ceil(n / cols)


def _stamp(case: Case) -> dict[str, Any]:
    setup = asdict(case.setup)
    if setup["exposure_ev"] == 0.0:  # added later: captures stamped before it stay reusable
        del setup["exposure_ev"]
    return {"setup": setup, "materials": case.materials, "chart": case.chart}


def is_cached(case: Case, folder: Path) -> bool:
    """Whether ``folder`` holds a complete simulation of ``case``."""
    meta = folder / "validation-case.json"
    if not ((folder / "capture.json").exists() and meta.exists()):
        return False
    return json.loads(meta.read_text()) == _stamp(case)


def simulate_case(case: Case, folder: Path, *, progress: bool = True) -> Path:
    """Simulate ``case`` into ``folder`` (reused when it holds the same case)."""
    from ..brdf import get_material
    from ..chart import load_chart
    from ..simulate import simulate_capture
    from ..simulate.camera import default_camera
    from ..simulate.light import LinearLight, hand_path
    from ..simulate.scene import Scene
    from ..simulate.sensor import Sensor
    from ..simulate.targets import grid_target

    s = case.setup
    if is_cached(case, folder):
        return folder
    mats = [get_material(n) for n in case.materials]
    cols, rows = _grid(len(mats))
    target = grid_target(mats, cols, rows, size_mm=(s.target_mm, s.target_mm))
    if case.chart == "holdout":
        chart = holdout_chart(case.materials)
    elif case.chart == "designed":
        chart = designed_chart()
    else:
        chart = load_chart()
    scene = Scene(target, chart)
    camera = default_camera(
        scene, s.width, s.height, distance_y=400.0 * s.distance, height_mm=500.0 * s.distance
    )
    light = LinearLight()
    path = hand_path(
        s.frames,
        x_center=scene.x_center,
        seed=s.seed,
        length_mm=light.length_mm,
        speed_variation=s.speed_variation,
    )
    sensor = Sensor(
        full_well=s.full_well,
        exposure_jitter=s.exposure_jitter,
        exposure_compensation=s.exposure_ev,
    )
    simulate_capture(
        folder,
        width=s.width,
        height=s.height,
        frames=s.frames,
        seed=s.seed,
        target=target,
        chart=chart,
        camera=camera,
        light=light,
        light_path=path,
        sensor=sensor,
        progress=progress,
    )
    write_json_atomic(folder / "validation-case.json", _stamp(case))
    return folder


# -- evaluation -----------------------------------------------------------------------------


def _slug(variant: str) -> str:
    return "".join(c if c.isalnum() or c in "+=.-" else "-" for c in variant)


def reconstruction(
    case: Case,
    variant: str,
    capture: Path,
    folder: Path,
    code: dict[str, Any],
    *,
    progress: bool = True,
):
    """The SVBRDF of ``case`` reconstructed with ``variant``: ``(svbrdf, seconds, reused)``.

    Saved under ``folder/<variant>/`` (atomically) with a stamp beside it, ``<variant>.json``:
    the case, the capture file's time, the variant's settings and ``code`` (the run passes
    the package's ``source_digest()`` and ``environment()``, :mod:`pocketrefl._shared.
    environment`). A rerun whose stamp matches loads it instead of reconstructing (an
    interrupted run resumes at the variant it was on); any other stamp reconstructs it again.
    The SVBRDF returned is always the saved one read back, so a resumed run's figures equal a
    fresh run's.
    ``seconds``: the reconstruction's time, as measured when it was made.
    """
    from ..pipeline import reconstruct
    from ..svbrdf import load

    name = _slug(variant)
    path, meta = folder / name, folder / f"{name}.json"
    # the capture's own file time too: a capture simulated again (e.g. after its folder was
    # deleted) is reconstructed again, whatever its stamp
    made = [f.stat().st_mtime_ns for f in (Path(capture) / "capture.json",) if f.exists()]
    stamp = json.loads(
        json.dumps(
            {"case": _stamp(case), "capture": made, "variant": VARIANTS[variant], "code": code}
        )
    )
    if (path / "svbrdf.json").exists() and meta.exists():
        doc = json.loads(meta.read_text())
        if doc.get("stamp") == stamp:
            return load(path), float(doc["seconds"]), True
    meta.unlink(missing_ok=True)  # a crash from here on leaves no stamp: the next run redoes it
    t0 = time.perf_counter()
    s = case.setup
    reconstruct(capture, path, resolution=s.resolution, progress=progress, **VARIANTS[variant])
    seconds = time.perf_counter() - t0
    write_json_atomic(meta, {"stamp": stamp, "seconds": seconds})
    return load(path), seconds, False


def _lum(rgb: np.ndarray) -> float:
    return float(np.asarray(rgb, float) @ np.array([0.2126, 0.7152, 0.0722]))


def evaluate(
    sv, gt, observed, chart_names: set[str], span: dict[str, float], span_observed: dict
) -> dict[str, Any]:
    """Every material's errors (whole hemisphere, θ ≤ 80°, observed) and their summary.

    ``span`` / ``span_observed`` are the chart's span floors of each material over the whole
    hemisphere and over the observed pairs (:func:`~.errors.span_errors`,
    :meth:`~.errors.ObservedErrors.floors`).
    """
    from ..brdf import load_database
    from .errors import material_errors

    measured = {m.name: m.measured for m in load_database()}
    whole = material_errors(sv, gt)
    e80 = {e.name: e.mean for e in material_errors(sv, gt, max_angle_deg=80)}
    obs = observed.errors(sv)
    clip_map = sv.extra_maps.get("clipped_all")
    idx = gt.at_texels(sv.resolution, erode=1) if clip_map is not None else None
    per = {}
    for e in whole:
        s_true, s_est = _lum(e.specular_true), _lum(e.specular_est)
        clip = None
        if idx is not None and e.name in gt.names:
            sel = idx == gt.names.index(e.name)
            clip = float(clip_map[sel].mean()) if sel.any() else None
        per[e.name] = {
            "whole": e.mean,
            "theta80": e80.get(e.name),
            "observed": obs.get(e.name),
            "span_floor": span.get(e.name),
            "span_floor_observed": span_observed.get(e.name),
            "on_chart": e.name in chart_names,
            "measured": measured.get(e.name),
            "texels": e.texels,
            "diffuse_true": e.diffuse_true.tolist(),
            "diffuse_est": e.diffuse_est.tolist(),
            "specular_true": e.specular_true.tolist(),
            "specular_est": e.specular_est.tolist(),
            "specular_bias": (s_est - s_true) / s_true if s_true > 0.01 else None,
            # share of the frames clipped in every channel (mean over the material's texels)
            "clipped_all": clip,
        }
    per = {k: v for k, v in per.items() if k != "border"}
    return {"summary": summarize(per), "materials": per}


def summarize(per: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Average and worst of each error over the materials, overall, on/off the chart and over
    the database's measured / authored materials (``per[name]["measured"]``, where given)."""

    def stats(names: list[str], key: str) -> dict[str, float | int | None]:
        v = np.array([per[n][key] for n in names if per[n].get(key) is not None], float)
        if not v.size:
            return {"average": None, "worst": None, "n": 0}
        return {"average": float(v.mean()), "worst": float(v.max()), "n": int(v.size)}

    names = list(per)
    keys = ("whole", "theta80", "observed", "span_floor", "span_floor_observed")
    out: dict[str, Any] = {key: stats(names, key) for key in keys}
    for group, sel in (
        ("on_chart", [n for n in names if per[n]["on_chart"]]),
        ("off_chart", [n for n in names if not per[n]["on_chart"]]),
    ):
        out[group] = {key: stats(sel, key) for key in ("whole", "observed")}
    # the database's measurements (the MERL materials: the paper's own set of 100) and the
    # materials authored from optical constants (the polished metals), where known
    for group, flag in (("measured", True), ("authored", False)):
        sel = [n for n in names if per[n].get("measured") is flag]
        out[group] = {key: stats(sel, key) for key in ("whole", "theta80", "observed")}
    bias = [per[n]["specular_bias"] for n in names if per[n]["specular_bias"] is not None]
    out["specular_bias"] = float(np.mean(bias)) if bias else None
    out["average"] = out["whole"]["average"]
    out["worst"] = out["whole"]["worst"]
    out["reaches"] = {key: reaches(out[key]) for key in TARGET_METRICS}
    return out


def reaches(stats: dict[str, Any]) -> str | None:
    """The highest target an ``{"average", "worst"}`` pair meets: ``"goal"`` (:data:`GOAL`, both
    within), ``"paper"`` (:data:`PAPER`), or None (above the paper's, or no materials)."""
    avg, worst = stats.get("average"), stats.get("worst")
    if avg is None or worst is None:
        return None
    for name, target in (("goal", GOAL), ("paper", PAPER)):
        if avg <= target["average"] and worst <= target["worst"]:
            return name
    return None


def holdout_ratios(result: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The hold-out chart's figures over the default chart's on the same target (the sweep
    baseline), observed pairs: ``{variant: {"average", "worst", "within"}}`` for every variant
    both cases ran; ``within``: both ratios at most :data:`HOLDOUT_RATIO`. Empty unless both ran.
    """
    cases = result["cases"]
    held = next((c for c in cases.values() if c["part"] == "holdout"), None)
    base = cases.get("sweep")
    if held is None or base is None:
        return {}
    out = {}
    for v, ev in held["variants"].items():
        if v not in base["variants"]:
            continue
        h, b = ev["summary"]["observed"], base["variants"][v]["summary"]["observed"]
        if not (h["average"] and b["average"] and h["worst"] and b["worst"]):
            continue
        ra, rw = h["average"] / b["average"], h["worst"] / b["worst"]
        out[v] = {"average": ra, "worst": rw, "within": max(ra, rw) <= HOLDOUT_RATIO}
    return out


def _pair(target: dict[str, float]) -> str:
    return f"{100 * target['average']:g} / {100 * target['worst']:g} %"


def targets_table(result: dict[str, Any]):
    """Every case and variant against the paper's figures and the goal (a rich Table)."""
    from rich import box
    from rich.table import Table

    label = {"goal": " [green]goal[/]", "paper": " [yellow]paper[/]", None: ""}
    t = Table(
        title=f"against the paper's figures ({_pair(PAPER)}) and the goal ({_pair(GOAL)}), "
        "mean / worst %",
        title_justify="left",
        box=box.SIMPLE_HEAD,
        pad_edge=False,
    )
    t.add_column("case / variant")
    for key in TARGET_METRICS:
        t.add_column(METRIC_HEADS[key], justify="right")
    t.add_column("MERL, observed", justify="right")
    for name, case in result["cases"].items():
        t.add_row(f"[bold]{case['label'] or name}[/]", *[""] * (len(TARGET_METRICS) + 1))
        for v, ev in case["variants"].items():
            sm = ev["summary"]
            cells = []
            for stats in [sm[key] for key in TARGET_METRICS] + [sm["measured"]["observed"]]:
                if stats["average"] is None:
                    cells.append("")
                    continue
                cells.append(
                    f"{100 * stats['average']:.1f}/{100 * stats['worst']:.1f}"
                    f"{label[reaches(stats)]}"
                )
            t.add_row(f"  {v}", *cells)
    return t


# -- the run --------------------------------------------------------------------------------


def _headline(case: Case) -> str:
    """The variant whose figures head the JSON: the paper's method, else the case's first."""
    return "paper" if "paper" in case.variants else case.variants[0]


def run_validation(
    out: str | os.PathLike[str] = "validation-out",
    *,
    quick: bool = False,
    parts: Sequence[str] = PARTS,
    variants: Sequence[str] | None = None,
    progress: bool = True,
    json_path: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Run the protocol; write ``validation.json``, ``fig8.png``, ``worst.png`` and, with a
    sweep, ``sweeps.png`` to ``out``. ``variants``: only those (:func:`plan`).

    Returns the JSON's content: ``average`` and ``worst`` (whole hemisphere, the paper's
    figure, main case), ``observed``, ``theta80`` and ``measured`` (the database's measured
    materials, the paper's set) likewise, and ``cases`` → every case's variants → summary and
    per-material errors.
    """
    from ..chart import load_chart
    from .errors import ObservedErrors, span_errors
    from .groundtruth import load_ground_truth
    from .pictures import contact_sheet, fig8, sweeps_plot

    cases = plan(quick, parts, variants)  # a bad part or variant fails before anything is made
    if not cases:
        raise InputError(
            "no case of these parts runs any of these variants",
            field="variants",
            value=list(variants or []),
            hint="The main part alone runs 'paper'; add 'ablations' for the others",
        )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    code = {"source": source_digest(), "environment": environment()}
    timings = Timings()
    result: dict[str, Any] = {
        "format": FORMAT,
        "quick": quick,
        "paper": PAPER,
        "goal": GOAL,
        "metric": "Ngan et al. 2005 RMS error, relative to the material's largest albedo",
        "cases": {},
    }
    worst_pick = None
    for i, case in enumerate(cases):
        s = case.setup
        console.print(
            f"[bold]{i + 1}/{len(cases)} {case.name}[/] ({case.label or case.part}): "
            f"{s.width}x{s.height}x{s.frames}, {len(case.materials)} materials, "
            f"variants: {', '.join(case.variants)}"
        )
        cap = out / "captures" / case.name
        if is_cached(case, cap):
            console.print(f"  capture reused from {cap}")
        else:
            with timings.stage(f"{case.name}: simulate", s.frames, "frames"):
                simulate_case(case, cap, progress=progress)
        gt = load_ground_truth(cap)
        chart = load_chart(cap / "chart.json")
        names = set(chart.names)
        span = span_errors(chart, dict(zip(gt.names, gt.brdfs, strict=True)))
        entry: dict[str, Any] = {
            "part": case.part,
            "label": case.label,
            "setup": asdict(s),
            "chart": case.chart,
            "variants": {},
        }
        observed = None
        for v in case.variants:
            t0 = time.perf_counter()
            sv, seconds, reused = reconstruction(
                case, v, cap, out / "reconstructions" / case.name, code, progress=progress
            )
            timings.stages[f"{case.name}: {v}" + (" (reused)" if reused else "")] = (
                time.perf_counter() - t0
            )
            if reused:
                console.print(f"  {v}: reconstruction reused (its stamp matches)")
            t1 = time.perf_counter()
            if observed is None:
                observed = ObservedErrors(sv, gt, cap, frame_step=OBSERVED_STEP)
                span_observed = observed.floors()
            ev = evaluate(sv, gt, observed, names, span, span_observed)
            ev["seconds"] = seconds + time.perf_counter() - t1
            ev["reused"] = reused
            entry["variants"][v] = ev
            sm = ev["summary"]
            console.print(
                f"  {v:10s} whole {100 * sm['whole']['average']:6.1f} / "
                f"{100 * sm['whole']['worst']:6.1f} %   θ≤80° "
                f"{100 * sm['theta80']['average']:5.1f} / {100 * sm['theta80']['worst']:5.1f} %"
                f"   observed {100 * sm['observed']['average']:5.1f} / "
                f"{100 * sm['observed']['worst']:5.1f} %"
            )
            if case.part == "main" and v == _headline(case):
                worst_pick = (sv, gt, ev["materials"])
        result["cases"][case.name] = entry
    head_variant = _headline(cases[0])
    head = result["cases"][cases[0].name]["variants"][head_variant]["summary"]
    result.update(
        headline={"case": cases[0].name, "variant": head_variant},
        average=head["average"],
        worst=head["worst"],
        observed=head["observed"],
        theta80=head["theta80"],
        measured=head["measured"],
        timings=timings.as_dict(),
        environment=environment(),
    )
    guide = next((c for c in cases if c.part == "exposure"), None)
    if guide is not None:  # the capture guide's exposure: its most complete variant's figures
        var = guide.variants[-1]
        sm = result["cases"][guide.name]["variants"][var]["summary"]
        result["exposure"] = {
            "case": guide.name,
            "variant": var,
            "ev": guide.setup.exposure_ev,
            **{key: sm[key] for key in ("whole", "theta80", "observed", "measured")},
        }
    held = holdout_ratios(result)
    if held:
        result["holdout_ratio"] = held
    fig8(result, out / "fig8.png")
    sweeps_plot(result, out / "sweeps.png")
    if worst_pick is not None:
        contact_sheet(*worst_pick, out / "worst.png")
    write_json_atomic(out / "validation.json", result)
    if json_path is not None:
        write_json_atomic(Path(json_path), result)
    console.print(timings.table("validation: time per stage"))
    console.print(targets_table(result))
    for v, r in held.items():
        console.print(
            f"hold-out chart ({v}) over the default chart on the same target, observed: "
            f"{r['average']:.2f}× the mean, {r['worst']:.2f}× the worst "
            f"({'within' if r['within'] else 'beyond'} the goal's {HOLDOUT_RATIO}×)"
        )
    console.print(
        f"average {100 * result['average']:.1f} %, worst {100 * result['worst']:.1f} % "
        f"(whole hemisphere; the paper: 8 % / 16 %); over the observed directions "
        f"{100 * result['observed']['average']:.1f} % / {100 * result['observed']['worst']:.1f} %"
    )
    m = result["measured"]["observed"]
    if m["n"]:
        console.print(
            f"over the observed directions of the {m['n']} measured (MERL) materials, the kind "
            f"the paper's 100 are: {100 * m['average']:.1f} % / {100 * m['worst']:.1f} %"
        )
    if guide is not None:
        g = result["exposure"]["observed"]
        console.print(
            f"{guide.label} ({result['exposure']['variant']}), over the observed directions: "
            f"{100 * g['average']:.1f} % / {100 * g['worst']:.1f} %"
        )
    console.print(f"figures in {out / 'validation.json'}, plot {out / 'fig8.png'}")
    return result
