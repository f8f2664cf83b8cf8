"""Render a whole capture folder (formats.md) from a known scene: the method's test bench.

:class:`Renderer` precomputes per-pixel geometry once (the camera is fixed): the plane point,
``wo`` towards the camera and the surface row of the scene's material table; each frame then
integrates the linear light per pixel (``_kernels.render_pixels``): the Lambertian part of every
surface in closed form, the specular part of target and chart pixels by quadrature.
:func:`simulate_capture` drives the light path, the LDR camera and the file writing.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from .._shared.io import atomic_dir
from ..chart import Chart, load_chart, save_chart
from . import _kernels as K
from .camera import Camera, default_camera
from .light import LightPath, LinearLight, gauss_legendre01, hand_path
from .scene import Scene, default_chart
from .sensor import Sensor, SensorRun
from .targets import (
    SVBRDFTarget,
    Target,
    default_materials,
    grid_target,
    load_target,
    procedural_target,
)

__all__ = ["Renderer", "simulate_capture", "TARGET_METHODS", "DEFAULT_AMBIENT", "FPS"]

#: Irradiance of the dim uniform sky (relative to ≈ 0.975 one metre under the tube).
DEFAULT_AMBIENT = 0.02
#: Size of a named (grid / procedural) target when ``target_size_mm`` is not given.
DEFAULT_TARGET_SIZE_MM = (100.0, 100.0)
#: Frame rate written to capture.json and the video.
FPS = 30
CAPTURE_FORMAT = "pocketrefl-capture/1"
GT_FORMAT = "pocketrefl-simulation/1"

TARGET_METHODS = {
    "procedural": lambda mats, seed, size: procedural_target(mats, seed, size_mm=size),
    "grid": lambda mats, seed, size: grid_target(
        mats,
        math.ceil(math.sqrt(len(mats))),
        math.ceil(len(mats) / math.ceil(math.sqrt(len(mats)))),
        size_mm=size,
    ),
}
"""Target name → builder ``(materials, seed, size_mm) -> Target``."""


class Renderer:
    """Per-frame scene-linear radiance of a fixed camera view of a :class:`Scene`.

    Parameters
    ----------
    scene, camera, light
        What is seen, from where, under which tube.
    ambient
        Irradiance E_a of the uniform sky; a surface's ambient radiance is
        ``(d + s_dir(wo)) E_a / pi`` (d: Lambertian albedo, s_dir: directional albedo of the
        specular part at the material's mean view direction).
    """

    def __init__(self, scene: Scene, camera: Camera, light: LinearLight, ambient: float) -> None:
        self.scene = scene
        self.camera = camera
        self.light = light
        self.ambient = float(ambient)
        px = camera.pixel_centers()
        pts = camera.intersect_plane(px)
        hit = np.isfinite(pts[:, 0])
        pts = np.where(hit[:, None], pts, 0.0)
        wo = camera.eye - pts
        wo /= np.linalg.norm(wo, axis=1, keepdims=True)
        mat = scene.surface_at(pts[:, :2])
        if scene.markers is not None:  # printed ArUco markers, antialiased (simulate/markers.py)
            mat = scene.markers.overlay(mat, camera, scene.marker_offset, scene.base_albedo)
        P = scene.packed
        self.P = np.ascontiguousarray(P)
        self.width = np.ascontiguousarray(np.maximum(P[:, 7], 1e-3))
        self.has_spec = np.ascontiguousarray((P[:, 0] != 0) & (np.abs(P[:, 4:7]).max(axis=1) > 0))
        self.pts = np.ascontiguousarray(pts[:, :2])
        self.wo = np.ascontiguousarray(wo)
        self.mat = np.ascontiguousarray(mat)
        self.hit = hit
        on_sv = (mat == scene.target_offset) & hit if scene.is_svbrdf else np.zeros_like(hit)
        spec = self.has_spec[mat] & hit & ~on_sv
        self.idx_spec = np.ascontiguousarray(np.flatnonzero(spec))
        self.idx_diff = np.ascontiguousarray(np.flatnonzero(~spec & hit & ~on_sv))
        self.idx_sv = np.ascontiguousarray(np.flatnonzero(on_sv))
        self.amb = np.ascontiguousarray(self._ambient_table())
        self.glx, self.glw = gauss_legendre01(light.nodes)
        self.n_pixels = len(px)
        if scene.is_svbrdf:
            self._gather_svbrdf()

    def _gather_svbrdf(self) -> None:
        """Per-pixel texel data of an SVBRDF target (nearest texel of each pixel's plane point).

        Ambient: ``(d + s Σ_j w_j A_j / norm_j) E_a / pi`` with ``A_j`` the channel-summed
        directional albedo of reference j's specular part at the mean view direction of the
        target's pixels (the normal map is ignored for the ambient term).
        """
        tg = self.scene.target
        idx = self.idx_sv
        tex = self.scene.texel_at(self.pts[idx])
        if np.any(tex < 0):  # pragma: no cover - surface_at and texel_at agree by construction
            raise RuntimeError("SVBRDF pixel outside the target")
        self.sv_texel = tex
        self.sv_dif = np.ascontiguousarray(tg.diffuse[tex])
        self.sv_spe = np.ascontiguousarray(tg.specular[tex])
        self.sv_lidx = np.ascontiguousarray(tg.lobe_index[tex])
        self.sv_lw = np.ascontiguousarray(tg.lobe_weight[tex])
        if tg.has_normal:
            self.sv_nrm = np.ascontiguousarray(tg.normal[tex])
        else:
            self.sv_nrm = np.ascontiguousarray(np.broadcast_to(tg.normal[0], (len(idx), 3)))
        self.sv_P = tg.lobe_packed
        self.sv_inv_norm = tg.lobe_inv_norm
        self.sv_width = tg.lobe_width
        if len(idx):
            w = self.wo[idx].mean(axis=0)
        else:
            centre = np.array([self.scene.x_center, 0.0, 0.0])
            w = self.camera.eye - centre
        w = w / np.linalg.norm(w)
        f = np.empty(3)
        alb = np.zeros(len(self.sv_P))
        for j in range(len(self.sv_P)):
            if self.sv_inv_norm[j] > 0:
                K.specular_albedo(self.sv_P[j], w[0], w[1], w[2], self.sv_width[j], 256, 64, f)
                alb[j] = f.sum() * self.sv_inv_norm[j]
        a_eff = (self.sv_lw * alb[self.sv_lidx]).sum(axis=1)
        amb = (self.sv_dif + self.sv_spe * a_eff[:, None]) * self.ambient / math.pi
        self.sv_amb = np.ascontiguousarray(amb)

    def _ambient_table(self) -> NDArray[np.float64]:
        P = self.P
        amb = np.zeros((len(P), 3))
        centre = np.array([self.scene.x_center, 0.0, 0.0])
        wo_c = (self.camera.eye - centre) / np.linalg.norm(self.camera.eye - centre)
        f = np.empty(3)
        for m in range(len(P)):
            sel = self.mat[self.hit] == m
            w = self.wo[self.hit][sel].mean(axis=0) if sel.any() else wo_c
            w = w / np.linalg.norm(w)
            sd = np.zeros(3)
            if self.has_spec[m]:
                K.specular_albedo(P[m], w[0], w[1], w[2], self.width[m], 256, 64, f)
                sd = f.copy()
            amb[m] = (P[m, 1:4] + sd) * self.ambient / math.pi
        return amb

    def render(
        self, p0: NDArray[np.float64], p1: NDArray[np.float64], on: bool = True
    ) -> NDArray[np.float32]:
        """Radiance ``(H*W, 3)`` float32 (row-major pixels) with the tube at ``p0``–``p1``."""
        p0 = np.ascontiguousarray(p0, dtype=np.float64)
        d = np.asarray(p1, dtype=np.float64) - p0
        length = float(np.linalg.norm(d))
        a = np.ascontiguousarray(d / length)
        out = np.zeros((self.n_pixels, 3), np.float32)
        i0 = float(self.light.intensity)
        tol = float(self.light.skip_tol)
        for idx in (self.idx_spec, self.idx_diff):
            if len(idx):
                K.render_pixels(
                    out,
                    idx,
                    self.pts,
                    self.wo,
                    self.mat,
                    self.P,
                    self.width,
                    self.has_spec,
                    self.amb,
                    p0,
                    a,
                    length,
                    i0,
                    self.glx,
                    self.glw,
                    tol,
                    bool(on),
                )
        if len(self.idx_sv):
            K.render_svbrdf_pixels(
                out,
                self.idx_sv,
                self.pts,
                self.wo,
                self.sv_dif,
                self.sv_spe,
                self.sv_lidx,
                self.sv_lw,
                self.sv_nrm,
                self.sv_amb,
                self.sv_P,
                self.sv_inv_norm,
                self.sv_width,
                p0,
                a,
                length,
                i0,
                self.glx,
                self.glw,
                tol,
                bool(on),
            )
        return out


def _check_int(v: Any, name: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not (lo <= v <= hi):
        raise InputError(f"{name} must be an integer in [{lo}, {hi}]", field=name, value=v)
    return int(v)


def _resolve_chart(chart: Chart | str | os.PathLike[str] | None) -> Chart:
    if chart is None:
        return default_chart()
    if isinstance(chart, Chart):
        return chart
    if isinstance(chart, (str, os.PathLike)):
        return load_chart(chart)
    raise InputError(
        "chart must be a Chart, a chart.json path or None",
        field="chart",
        value=type(chart).__name__,
    )


def _resolve_target(
    target: Any,
    materials: Sequence[Any] | None,
    seed: int,
    size: tuple[float, float] | None,
) -> Target | SVBRDFTarget:
    from ..svbrdf import SVBRDF

    if isinstance(target, (Target, SVBRDFTarget)):
        return target
    if isinstance(target, SVBRDF):
        return SVBRDFTarget(target, size)
    if isinstance(target, os.PathLike):
        return load_target(target, size_mm=size)
    if isinstance(target, str):
        if target in TARGET_METHODS:
            mats = default_materials(6, seed) if materials is None else materials
            return TARGET_METHODS[target](mats, seed, size or DEFAULT_TARGET_SIZE_MM)
        looks_like_path = os.sep in target or "/" in target or target.endswith(".json")
        if os.path.exists(target) or looks_like_path:
            return load_target(target, size_mm=size)
        raise InputError(
            f"unknown target {target!r}",
            field="target",
            hint=f"Valid targets: {', '.join(TARGET_METHODS)}, an SVBRDF folder, "
            "an SVBRDF or a Target object",
        )
    raise InputError(
        "target must be a name, a Target, an SVBRDF or an SVBRDF folder",
        field="target",
        value=type(target).__name__,
    )


def _write_video(path: Path, frames_dir: Path, n: int, fps: int) -> str:
    import av

    codec = "libx264" if "libx264" in av.codecs_available else "mpeg4"
    with av.open(str(path), "w") as container:
        stream = container.add_stream(codec, rate=fps)
        first = cv2.imread(str(frames_dir / "00000.png"), cv2.IMREAD_UNCHANGED)
        stream.height, stream.width = first.shape[:2]
        stream.pix_fmt = "yuv420p"
        # One seed, one file, on every machine and in every process: x264's output depends on
        # its thread count (fixed here, not the machine's core count), and its macroblock-tree
        # rate control made repeated encodes in one process differ (measured with PyAV 18's
        # libx264: the 3rd-5th encode of the same frames came out different), so it is off.
        stream.options = (
            {"crf": "12", "preset": "medium", "threads": "2", "x264-params": "mbtree=0"}
            if codec == "libx264"
            else {}
        )
        if codec != "libx264":
            stream.bit_rate = 40_000_000
        for i in range(n):
            img = cv2.imread(str(frames_dir / f"{i:05d}.png"), cv2.IMREAD_COLOR)
            frame = av.VideoFrame.from_ndarray(img, format="bgr24")
            frame.pts = i  # in the stream's 1/fps time base
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return codec


def _json(path: Path, obj: Any) -> None:
    path.write_text(json.dumps(obj, indent=1) + "\n")


def simulate_capture(
    out_dir: str | os.PathLike[str],
    *,
    width: int = 1280,
    height: int = 720,
    frames: int = 900,
    seed: int = 0,
    target: Any = "procedural",
    materials: Sequence[Any] | None = None,
    chart: Chart | str | os.PathLike[str] | None = None,
    target_size_mm: tuple[float, float] | None = None,
    camera: Camera | None = None,
    light: LinearLight | None = None,
    light_path: LightPath | None = None,
    sensor: Sensor | None = None,
    ambient: float = DEFAULT_AMBIENT,
    video: bool = False,
    progress: bool = True,
    passes: Sequence[dict[str, Any]] | None = None,
) -> Path:
    """Simulate a Pocket Reflectometry capture and write it as a capture folder (formats.md).

    Parameters
    ----------
    out_dir
        The capture folder to write (replaced atomically if it exists).
    width, height
        Image size in pixels (16 to 8192).
    frames
        Number of lit frames F (1 to 20000); the folder holds F + 1 images, image 0 being the
        light-off (ambient only) frame, taken with the exposure and white balance of frame 1.
    seed
        Seeds the target texture and material pick, the light path, AE/AWB wander and noise.
    target
        ``"procedural"`` (seeded Voronoi texture), ``"grid"``, a :class:`Target`, an SVBRDF
        folder (a path: ``str`` or ``os.PathLike``), a :class:`pocketrefl.svbrdf.SVBRDF` or an
        :class:`SVBRDFTarget`. An SVBRDF target renders each texel's Eq. 3 mixture
        ``d/π + s ⊙ Σ_j w_j b_j`` (nearest texel, normal map applied) and its ground truth is
        the copied SVBRDF (``ground_truth/target_svbrdf/``, ``"kind": "svbrdf"`` in
        ``ground_truth/scene.json``; no ``material_index.png``).
    materials
        Materials of a named target (database ``Material`` s, BRDFs, descriptors); ``None``: a
        seeded pick of 6 database materials.
    chart
        A :class:`Chart`, a chart.json path, or ``None``: the default chart, or for an SVBRDF
        target the SVBRDF's own chart (the references its lobes point at).
    target_size_mm
        ``(W, H)`` in mm of a named target (default 100 × 100) or of an SVBRDF target given as
        a folder or an SVBRDF (default its ``size_mm``); ignored for Target objects.
    camera
        A :class:`Camera` (its size must be ``width`` × ``height``); default
        :func:`~pocketrefl.simulate.camera.default_camera`.
    light, light_path
        The tube (:class:`LinearLight`) and its per-frame poses (F + 1 entries, entry 0 off);
        default :func:`~pocketrefl.simulate.light.hand_path` seeded with ``seed``.
    sensor
        The LDR camera (:class:`Sensor`).
    ambient
        Irradiance of the uniform sky E_a (relative units, ≈ 0.975 one metre under the tube).
    video
        Also encode ``capture.mp4`` (H.264 yuv420p, or MPEG-4 part 2 if the PyAV wheel lacks
        libx264) and ``capture-video.json`` pointing at it.
    progress
        Show a progress bar.
    passes
        The ``passes`` entries of capture.json (formats.md), e.g. a ``"y"`` and an ``"x"``
        sweep of a two-pass ``light_path`` (normal recovery, method.md §7); default one
        ``"y"`` pass over frames 1 to F. A chart with ``caps`` renders them
        (:class:`~pocketrefl.simulate.caps.CapRenderer`).

    Returns
    -------
    The path of the capture folder.
    """
    width = _check_int(width, "width", 16, 8192)
    height = _check_int(height, "height", 16, 8192)
    frames = _check_int(frames, "frames", 1, 20000)
    seed = _check_int(seed, "seed", 0, 2**63 - 1)
    if not (np.isfinite(ambient) and ambient >= 0):
        raise InputError("ambient must be >= 0", field="ambient", value=ambient)
    if video and (width % 2 or height % 2):
        raise InputError(
            "video encoding (yuv420p) needs an even width and height",
            field="width/height",
            value=(width, height),
        )
    size: tuple[float, float] | None = None
    if target_size_mm is not None:
        try:
            sz = tuple(float(v) for v in target_size_mm)
        except (TypeError, ValueError):
            sz = ()
        if len(sz) != 2 or not all(np.isfinite(v) and v > 0 for v in sz):
            raise InputError(
                "target_size_mm must be two positive numbers",
                field="target_size_mm",
                value=target_size_mm,
            )
        size = (sz[0], sz[1])
    tgt = _resolve_target(target, materials, seed, size)
    if chart is None and isinstance(tgt, SVBRDFTarget):
        chart_obj = tgt.svbrdf.chart
    else:
        chart_obj = _resolve_chart(chart)
    scene = Scene(tgt, chart_obj)
    cam = camera if camera is not None else default_camera(scene, width, height)
    if (cam.width, cam.height) != (width, height):
        raise InputError(
            f"the camera is {cam.width} x {cam.height} but width x height is {width} x {height}",
            field="camera",
        )
    lt = light if light is not None else LinearLight()
    path = (
        light_path
        if light_path is not None
        else hand_path(frames, x_center=scene.x_center, seed=seed, length_mm=lt.length_mm)
    )
    if len(path) != frames + 1:
        raise InputError(
            f"light_path has {len(path)} entries, expected frames + 1 = {frames + 1}",
            field="light_path",
            value=len(path),
        )
    sens = sensor if sensor is not None else Sensor()
    renderer: Any = Renderer(scene, cam, lt, ambient)
    if chart_obj.caps:
        from .caps import CapRenderer

        renderer = CapRenderer(renderer)
    run = SensorRun(sens, width, height, frames + 1, seed)
    ends = path.endpoints()
    out_dir = Path(out_dir)

    with atomic_dir(out_dir) as tmp:
        fdir = tmp / "frames"
        fdir.mkdir()
        gdir = tmp / "ground_truth"
        gdir.mkdir()

        def write(i: int, codes: NDArray[Any]) -> None:
            if not cv2.imwrite(str(fdir / f"{i:05d}.png"), np.ascontiguousarray(codes[..., ::-1])):
                raise OSError(f"could not write frame {i} to {fdir}")

        bar, task = _progress(progress, frames + 1)
        try:
            for i in range(1, frames + 1):
                rad = renderer.render(ends[i, 0], ends[i, 1], bool(path.on[i]))
                run.update(rad, i)
                write(i, run.encode(rad, i))
                if i == 1:  # the light-off frame, with the exposure of the first lit frame
                    run.copy_state(1, 0)
                    write(0, run.encode(renderer.render(ends[0, 0], ends[0, 1], False), 0))
                    _advance(bar, task)
                _advance(bar, task)
        finally:
            if bar is not None:
                bar.stop()

        t_px = cam.project(scene.target_corners_world())
        c_px = cam.project(scene.chart_corners_world())
        save_chart(chart_obj, tmp / "chart.json")
        cap: dict[str, Any] = {
            "format": CAPTURE_FORMAT,
            "frames": "frames/%05d.png",
            "light_off_frame": 0,
            "camera_response": sens.camera_response(),
            "saturation_level": sens.max_code - 1,
            "chart": {"spec": "chart.json", "corners_px": np.round(c_px, 4).tolist()},
            "target": {"corners_px": np.round(t_px, 4).tolist(), "size_mm": list(tgt.size_mm)},
            "passes": [dict(p) for p in passes]
            if passes is not None
            else [{"first_frame": 1, "last_frame": frames, "light_motion": "y"}],
            "fps": FPS,
            "simulated": {
                "generator": "pocketrefl.simulate",
                "seed": seed,
                "ground_truth": "ground_truth/",
            },
        }
        _json(tmp / "capture.json", cap)
        _write_ground_truth(gdir, scene, cam, lt, path, run, renderer)
        if video:
            codec = _write_video(tmp / "capture.mp4", fdir, frames + 1, FPS)
            vcap = {k: v for k, v in cap.items() if k != "frames"}
            vcap["video"] = "capture.mp4"
            vcap["simulated"] = {**cap["simulated"], "codec": codec}
            _json(tmp / "capture-video.json", vcap)
    return out_dir


def _write_ground_truth(
    gdir: Path,
    scene: Scene,
    cam: Camera,
    light: LinearLight,
    path: LightPath,
    run: SensorRun,
    renderer: Renderer,
) -> None:
    tgt = scene.target
    texel_conv = "row r, col c centre at ((c+0.5) W/Rx, (r+0.5) H/Ry) mm; row 0 at y_mm = 0"
    if isinstance(tgt, SVBRDFTarget):
        target_doc = _write_svbrdf_ground_truth(gdir, tgt)
        target_doc["texel_convention"] = texel_conv
        target_doc["origin_world_mm"] = scene.target_origin.tolist()
    else:
        _json(
            gdir / "target_materials.json",
            {
                "format": GT_FORMAT,
                "kind": "materials",
                "materials": [{"name": m.name, "descriptor": m.descriptor} for m in tgt.materials],
            },
        )
        idx = tgt.index_map.astype(np.uint16)
        if not cv2.imwrite(str(gdir / "material_index.png"), idx):
            raise OSError(f"could not write {gdir / 'material_index.png'}")
        target_doc = {
            "kind": "materials",
            "name": tgt.name,
            "size_mm": list(tgt.size_mm),
            "resolution": list(tgt.resolution),
            "material_index": "material_index.png",
            "texel_convention": texel_conv,
            "origin_world_mm": scene.target_origin.tolist(),
        }
    _json(
        gdir / "light_path.json", {"format": GT_FORMAT, "light": light.to_dict(), **path.to_dict()}
    )
    _json(gdir / "camera.json", {"format": GT_FORMAT, **cam.to_dict()})
    _json(gdir / "sensor.json", {"format": GT_FORMAT, **run.to_dict()})
    _json(
        gdir / "scene.json",
        {
            "format": GT_FORMAT,
            "target": target_doc,
            "chart_origin_world_mm": scene.chart_origin.tolist(),
            "gap_mm": scene.gap_mm,
            "base_albedo": scene.base_albedo,
            "ambient_irradiance": renderer.ambient,
            "world_frame": "docs/conventions.md: Z up, target centred at the origin",
            "materials_table": scene.material_names,
        },
    )


SVBRDF_GT_NOTE = (
    "The target's BRDF varies per texel: ground-truth errors compare against the SVBRDF in "
    "target_svbrdf/ (pocketrefl.load(...).eval), not against a material list; there is no "
    "material_index.png. Rendered with the nearest texel of each pixel's plane point, the "
    "normal map applied (texel frame as pocketrefl.svbrdf._kernels._to_frame), cosine n.wi of "
    "the shading normal; non-finite map values rendered as 0."
)


def _write_svbrdf_ground_truth(gdir: Path, tgt: SVBRDFTarget) -> dict[str, Any]:
    """Copy the SVBRDF into ``gdir / target_svbrdf`` and describe it; returns scene.json's
    ``target`` entry."""
    import shutil

    from ..svbrdf import save as save_svbrdf

    sv = tgt.svbrdf
    dest = gdir / "target_svbrdf"
    if tgt.source is not None and (tgt.source / "svbrdf.json").is_file():
        shutil.copytree(tgt.source, dest)
    else:
        save_svbrdf(sv, dest)
    doc_path = dest / "svbrdf.json"
    doc = json.loads(doc_path.read_text())
    own = [float(v) for v in sv.size_mm]
    if not np.allclose(own, tgt.size_mm):  # the caller overrode the size: record what rendered
        doc["size_mm"] = list(tgt.size_mm)
        doc["simulated_size_override"] = {"original_size_mm": own}
        _json(doc_path, doc)
    refs = [
        {
            "index": j,
            "name": t.name,
            "descriptor": t.descriptor,
            "lobe_norm": float(1.0 / n) if n > 0 else 0.0,
        }
        for j, (t, n) in enumerate(zip(sv.chart.specular, tgt.lobe_inv_norm, strict=False))
    ]
    _json(
        gdir / "target_materials.json",
        {
            "format": GT_FORMAT,
            "kind": "svbrdf",
            "svbrdf": "target_svbrdf/",
            "materials": [],
            "lobe_references": refs,
            "note": SVBRDF_GT_NOTE,
        },
    )
    return {
        "kind": "svbrdf",
        "name": tgt.name,
        "size_mm": list(tgt.size_mm),
        "resolution": list(tgt.resolution),
        "svbrdf": "target_svbrdf/",
        "source": None if tgt.source is None else str(tgt.source),
        "lobes_per_texel": int(sv.lobe_index.shape[2]),
        "normal_map": bool(tgt.has_normal),
        "texel_lookup": "nearest",
        "note": SVBRDF_GT_NOTE,
    }


def _progress(enabled: bool, total: int) -> tuple[Any, Any]:
    if not enabled:
        return None, None
    from rich.progress import Progress

    bar = Progress(transient=True)
    bar.start()
    return bar, bar.add_task("simulating frames", total=total)


def _advance(bar: Any, task: Any) -> None:
    if bar is not None:
        bar.advance(task)
