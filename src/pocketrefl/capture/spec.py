"""The capture folder (``capture.json``, ``pocketrefl-capture/1``, formats.md): read, check, write.

:func:`load_capture` validates everything that can be checked without decoding a frame and
returns a :class:`Capture`; every problem is an :class:`~pocketrefl.InputError` naming the file,
the field (``target.corners_px[2]``) and the value, with how to fix it. Paths inside the file are
relative to its folder; the :class:`Capture` holds them resolved.
"""

from __future__ import annotations

import glob as _glob
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from .._shared.io import write_json_atomic
from .._shared.validation import check_format, read_json
from .geometry import validate_corners
from .response import RESPONSE_METHODS

__all__ = [
    "FORMAT",
    "Capture",
    "CameraResponse",
    "Pass",
    "load_capture",
    "save_capture",
    "capture_from_dict",
    "capture_to_dict",
    "read_response_table",
]

FORMAT = "pocketrefl-capture/1"
VIDEO_SUFFIXES = (".mp4", ".mov", ".m4v", ".mkv", ".avi", ".webm", ".mts", ".3gp")
"""File suffixes :func:`load_capture` reads as a bare video (no ``capture.json``)."""
LIGHT_MOTIONS = ("x", "y")
_PRINTF = re.compile(r"%(0?)(\d*)d")


@dataclass
class CameraResponse:
    """A parsed ``camera_response``: the curve kind and its parameters.

    Attributes
    ----------
    type
        ``"srgb"``, ``"gamma"``, ``"linear"`` or ``"table"``
        (:data:`pocketrefl.capture.response.RESPONSE_METHODS`).
    gamma
        Exponent of the ``gamma`` curve (linear = encoded ** gamma); ignored otherwise.
    file
        The resolved path of the ``table`` CSV, else ``None``.
    table
        ``(K, 2)`` or ``(K, 4)`` float64 rows ``(code, value)`` / ``(code, r, g, b)`` of a
        ``table`` response, else ``None``.
    """

    type: str = "srgb"
    gamma: float = 2.2
    file: Path | None = None
    table: NDArray[np.float64] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self, base: Path) -> dict[str, Any]:
        d: dict[str, Any] = {"type": self.type}
        if self.type == "gamma":
            d["gamma"] = float(self.gamma)
        if self.type == "table" and self.file is not None:
            d["file"] = _rel(self.file, base)
        d.update(self.extra)
        return d


@dataclass
class Pass:
    """One light sweep: frames ``first_frame`` … ``last_frame`` (inclusive, 0-based)."""

    first_frame: int
    last_frame: int
    light_motion: str = "y"
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "first_frame": int(self.first_frame),
            "last_frame": int(self.last_frame),
            "light_motion": self.light_motion,
            **self.extra,
        }


@dataclass
class Capture:
    """A capture folder described by its ``capture.json``.

    Attributes
    ----------
    path
        The resolved ``capture.json``.
    video
        The resolved video file, or ``None`` (then ``frames`` is set).
    frames
        The resolved printf pattern (``.../frames/%05d.png``) or glob of the frame images, or
        ``None`` (then ``video`` is set).
    light_off_frame
        0-based index of the ambient-only frame; ``None``: found by
        :func:`pocketrefl.capture.sample.sample_capture` (darkest Lambertian tile).
    camera_response
        The response curve that linearizes code values.
    saturation_level
        Code value at or above which a sample is clipped; ``None``: the frames' maximum − 1
        (:meth:`saturation_for`).
    chart_spec
        The resolved ``chart.json``; ``None``: the default chart.
    chart_corners_px, target_corners_px
        ``(4, 2)`` float64 image positions (pixels, (0, 0) = top-left corner of the top-left
        pixel) of the corners (0, 0), (W, 0), (W, H), (0, H) of the chart's / target's own mm
        frame; ``None`` when omitted (marker detection).
    target_size_mm
        ``(2,)`` float64: the target's (W, H) in mm.
    passes
        The light sweeps, or ``None``: one pass over every frame but the light-off one
        (:meth:`resolve_passes`).
    format
        The file's ``format`` string.
    extra
        Unknown fields of the file (top level, ``chart`` and ``target``), kept by
        :func:`save_capture`.
    """

    path: Path
    video: Path | None
    frames: str | None
    light_off_frame: int | None
    camera_response: CameraResponse
    saturation_level: int | None
    chart_spec: Path | None
    chart_corners_px: NDArray[np.float64] | None
    target_corners_px: NDArray[np.float64] | None
    target_size_mm: NDArray[np.float64]
    passes: list[Pass] | None = None
    format: str = FORMAT
    extra: dict[str, Any] = field(default_factory=dict)
    chart_extra: dict[str, Any] = field(default_factory=dict)
    target_extra: dict[str, Any] = field(default_factory=dict)

    @property
    def folder(self) -> Path:
        """The capture folder (paths in the file are relative to it)."""
        return self.path.parent

    def saturation_for(self, max_code: int) -> int:
        """The saturation level in code values for frames whose maximum code is ``max_code``."""
        if self.saturation_level is None:
            return int(max_code) - 1
        if self.saturation_level > max_code:
            raise InputError(
                f"saturation_level is above the frames' maximum code value {max_code}",
                file=self.path,
                field="saturation_level",
                value=self.saturation_level,
                hint=f"Use a code value <= {max_code} (default {max_code - 1})",
            )
        return int(self.saturation_level)

    def resolve_passes(self, n_frames: int, light_off: int | None) -> list[Pass]:
        """The passes, checked against the number of frames; the default if none were given.

        The default is one pass over every frame but ``light_off`` (which the frame selection
        drops anyway), i.e. frames ``0 … n_frames - 1``.
        """
        if light_off is not None and not (0 <= light_off < n_frames):
            raise InputError(
                f"light_off_frame is not a frame of this capture (it has {n_frames} frames, "
                f"0 … {n_frames - 1})",
                file=self.path,
                field="light_off_frame",
                value=light_off,
            )
        if self.passes is None:
            return [Pass(0, n_frames - 1, "y")]
        for i, p in enumerate(self.passes):
            if p.last_frame >= n_frames:
                raise InputError(
                    f"pass ends after the last frame ({n_frames} frames, 0 … {n_frames - 1})",
                    file=self.path,
                    field=f"passes[{i}].last_frame",
                    value=p.last_frame,
                    hint="Frames are numbered from 0 in the order they are read",
                )
        return list(self.passes)


def _rel(p: Path | str, base: Path) -> str:
    return os.path.relpath(str(p), str(base)).replace(os.sep, "/")


def _int(v: Any, file: Path, fld: str, *, minimum: int = 0) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError("expected an integer", file=file, field=fld, value=v)
    if float(v) != int(v):
        raise InputError("expected an integer", file=file, field=fld, value=v)
    if int(v) < minimum:
        raise InputError(f"must be >= {minimum}", file=file, field=fld, value=v)
    return int(v)


def _corners(v: Any, file: Path, fld: str) -> NDArray[np.float64]:
    hint = "Give four [x, y] pixel positions: the corners (0, 0), (W, 0), (W, H), (0, H)"
    if not isinstance(v, (list, tuple)) or len(v) != 4:
        raise InputError(
            "expected a list of 4 corners [x, y]", file=file, field=fld, value=v, hint=hint
        )
    out = np.empty((4, 2), dtype=np.float64)
    for i, c in enumerate(v):
        ok = (
            isinstance(c, (list, tuple))
            and len(c) == 2
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in c)
        )
        if not ok:
            raise InputError(
                "expected a pair of numbers [x, y]",
                file=file,
                field=f"{fld}[{i}]",
                value=c,
                hint=hint,
            )
        if not all(math.isfinite(x) for x in c):
            raise InputError(
                "corner is not finite (NaN or infinity)",
                file=file,
                field=f"{fld}[{i}]",
                value=c,
                hint=hint,
            )
        out[i] = c
    validate_corners(out, file=file, field=fld)
    return out


def _resolve_frames(pattern: Any, folder: Path, file: Path) -> str:
    if not isinstance(pattern, str) or not pattern:
        raise InputError(
            "expected a printf pattern or a glob",
            file=file,
            field="frames",
            value=pattern,
            hint='e.g. "frames/%05d.png" or "frames/*.png"',
        )
    full = os.path.normpath(str(folder / pattern))
    n_printf = len(_PRINTF.findall(pattern))
    is_glob = any(ch in pattern for ch in "*?[")
    if n_printf > 1 or (n_printf == 1 and is_glob):
        raise InputError(
            "use either one printf field (%05d) or a glob, not both",
            file=file,
            field="frames",
            value=pattern,
        )
    if n_printf == 0 and not is_glob:
        raise InputError(
            "not a printf pattern or a glob",
            file=file,
            field="frames",
            value=pattern,
            hint='Name the images as "frames/%05d.png" or "frames/*.png"',
        )
    probe = _PRINTF.sub("*", full) if n_printf else full
    if not _glob.glob(probe):
        raise InputError(
            f"no frame image matches {probe}",
            file=file,
            field="frames",
            value=pattern,
            hint="Check the folder and the pattern (relative to the capture folder)",
        )
    return full


def read_response_table(path: Path, *, file: Path | None = None) -> NDArray[np.float64]:
    """Read a response CSV: rows ``code, value`` or ``code, r, g, b`` (header and ``#`` lines
    skipped; separators comma, semicolon or white space). Returns ``(K, 2)`` or ``(K, 4)``.
    """
    fld = "camera_response.file"
    if not path.is_file():
        raise InputError(f"response table not found: {path}", file=file, field=fld, value=str(path))
    rows: list[list[float]] = []
    for ln, line in enumerate(path.read_text().splitlines(), 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        parts = [p for p in re.split(r"[,;\s]+", s) if p]
        try:
            row = [float(p) for p in parts]
        except ValueError:
            if not rows:  # a header line
                continue
            raise InputError(f"line {ln} is not numbers", file=path, value=line) from None
        if len(row) not in (2, 4):
            raise InputError(
                f"line {ln} has {len(row)} values; expected 'code, value' or 'code, r, g, b'",
                file=path,
                value=line,
            )
        if rows and len(row) != len(rows[0]):
            raise InputError(f"line {ln} has a different number of columns", file=path, value=line)
        rows.append(row)
    if len(rows) < 2:
        raise InputError("a response table needs at least 2 rows", file=path)
    t = np.asarray(rows, dtype=np.float64)
    if not np.all(np.isfinite(t)):
        raise InputError("the response table holds non-finite values", file=path)
    if np.any(np.diff(t[:, 0]) <= 0):
        raise InputError(
            "code values must increase strictly from row to row",
            file=path,
            value=t[:, 0].tolist()[:10],
        )
    if np.any(t[:, 1:] < 0):
        raise InputError("linear values must be non-negative", file=path)
    return t


def _response(v: Any, folder: Path, file: Path) -> CameraResponse:
    if v is None:
        return CameraResponse("srgb")
    if isinstance(v, str):
        v = {"type": v}
    if not isinstance(v, dict):
        raise InputError(
            'expected an object like {"type": "srgb"}', file=file, field="camera_response", value=v
        )
    kind = v.get("type")
    if kind not in RESPONSE_METHODS:
        raise InputError(
            "unknown camera response type",
            file=file,
            field="camera_response.type",
            value=kind,
            hint=f"Valid types: {', '.join(sorted(RESPONSE_METHODS))}",
        )
    extra = {k: x for k, x in v.items() if k not in ("type", "gamma", "file")}
    if kind == "gamma":
        g = v.get("gamma", 2.2)
        if (
            isinstance(g, bool)
            or not isinstance(g, (int, float))
            or not (math.isfinite(g) and g > 0)
        ):
            raise InputError(
                "gamma must be a positive number", file=file, field="camera_response.gamma", value=g
            )
        return CameraResponse("gamma", float(g), extra=extra)
    if kind == "table":
        name = v.get("file")
        if not isinstance(name, str) or not name:
            raise InputError(
                "a table response needs a 'file' (CSV)",
                file=file,
                field="camera_response.file",
                value=name,
            )
        p = (folder / name).resolve()
        return CameraResponse("table", file=p, table=read_response_table(p, file=file), extra=extra)
    return CameraResponse(kind, extra=extra)


def _passes(v: Any, file: Path) -> list[Pass] | None:
    if v is None:
        return None
    if not isinstance(v, list) or not v:
        raise InputError(
            "expected a non-empty list of passes",
            file=file,
            field="passes",
            value=v,
            hint='e.g. [{"first_frame": 1, "last_frame": 900}]',
        )
    out = []
    for i, p in enumerate(v):
        f = f"passes[{i}]"
        if not isinstance(p, dict):
            raise InputError("a pass must be an object", file=file, field=f, value=p)
        for k in ("first_frame", "last_frame"):
            if k not in p:
                raise InputError(f"missing field {k!r}", file=file, field=f, value=p)
        a = _int(p["first_frame"], file, f"{f}.first_frame")
        b = _int(p["last_frame"], file, f"{f}.last_frame")
        if b < a:
            raise InputError(
                "last_frame is before first_frame", file=file, field=f"{f}.last_frame", value=b
            )
        m = p.get("light_motion", "y")
        if m not in LIGHT_MOTIONS:
            raise InputError(
                "unknown light_motion",
                file=file,
                field=f"{f}.light_motion",
                value=m,
                hint=f"Valid: {', '.join(LIGHT_MOTIONS)}",
            )
        extra = {
            k: x for k, x in p.items() if k not in ("first_frame", "last_frame", "light_motion")
        }
        out.append(Pass(a, b, m, extra))
    return out


def capture_from_dict(d: Any, path: str | os.PathLike[str]) -> Capture:
    """Validate a parsed ``capture.json`` (``path`` names it; its folder resolves paths)."""
    file = Path(path).resolve()
    folder = file.parent
    if not isinstance(d, dict):
        raise InputError("a capture file must hold a JSON object", file=file)
    fmt = check_format(d, FORMAT, file=file)

    has_v, has_f = d.get("video") is not None, d.get("frames") is not None
    if has_v == has_f:
        raise InputError(
            "give exactly one of 'video' and 'frames'"
            if has_v
            else "no images: give 'video' or 'frames'",
            file=file,
            field="video/frames",
            value={"video": d.get("video"), "frames": d.get("frames")},
            hint='e.g. "video": "capture.mp4" or "frames": "frames/%05d.png"',
        )
    video = frames = None
    if has_v:
        if not isinstance(d["video"], str) or not d["video"]:
            raise InputError("expected a file name", file=file, field="video", value=d["video"])
        video = (folder / d["video"]).resolve()
        if not video.is_file():
            raise InputError(
                f"video file not found: {video}", file=file, field="video", value=d["video"]
            )
    else:
        frames = _resolve_frames(d["frames"], folder, file)

    lo = d.get("light_off_frame")
    light_off = None if lo is None else _int(lo, file, "light_off_frame")

    sat = d.get("saturation_level")
    saturation = None if sat is None else _int(sat, file, "saturation_level", minimum=1)

    chart = d.get("chart")
    if not isinstance(chart, dict):
        raise InputError(
            "missing or malformed 'chart' object",
            file=file,
            field="chart",
            value=chart,
            hint='e.g. "chart": {"spec": "chart.json", "corners_px": [[x, y], ...]}',
        )
    spec = chart.get("spec")
    chart_spec = None
    if spec is not None:
        if not isinstance(spec, str) or not spec:
            raise InputError("expected a file name", file=file, field="chart.spec", value=spec)
        chart_spec = (folder / spec).resolve()
        if chart_spec.is_dir():
            chart_spec = chart_spec / "chart.json"
        if not chart_spec.is_file():
            raise InputError(
                f"chart file not found: {chart_spec}", file=file, field="chart.spec", value=spec
            )
    cc = chart.get("corners_px")
    chart_corners = None if cc is None else _corners(cc, file, "chart.corners_px")

    target = d.get("target")
    if not isinstance(target, dict):
        raise InputError(
            "missing or malformed 'target' object",
            file=file,
            field="target",
            value=target,
            hint='e.g. "target": {"corners_px": [...], "size_mm": [100, 100]}',
        )
    tc = target.get("corners_px")
    target_corners = None if tc is None else _corners(tc, file, "target.corners_px")
    size = target.get("size_mm")
    ok = (
        isinstance(size, (list, tuple))
        and len(size) == 2
        and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in size)
        and all(math.isfinite(x) and x > 0 for x in size)
    )
    if not ok:
        raise InputError(
            "expected [W, H], two positive numbers in mm",
            file=file,
            field="target.size_mm",
            value=size,
        )

    known = {
        "format",
        "video",
        "frames",
        "light_off_frame",
        "camera_response",
        "saturation_level",
        "chart",
        "target",
        "passes",
    }
    return Capture(
        path=file,
        video=video,
        frames=frames,
        light_off_frame=light_off,
        camera_response=_response(d.get("camera_response"), folder, file),
        saturation_level=saturation,
        chart_spec=chart_spec,
        chart_corners_px=chart_corners,
        target_corners_px=target_corners,
        target_size_mm=np.asarray(size, dtype=np.float64),
        passes=_passes(d.get("passes"), file),
        format=fmt,
        extra={k: v for k, v in d.items() if k not in known},
        chart_extra={k: v for k, v in chart.items() if k not in ("spec", "corners_px")},
        target_extra={k: v for k, v in target.items() if k not in ("corners_px", "size_mm")},
    )


def load_capture(folder_or_json: str | os.PathLike[str]) -> Capture:
    """Read and validate a capture: a folder holding ``capture.json``, or the file itself.

    Parameters
    ----------
    folder_or_json
        The capture folder or its ``capture.json``.

    Returns
    -------
    The :class:`Capture`, paths resolved against the file's folder. A video file (a suffix
    of :data:`VIDEO_SUFFIXES`) gives a bare capture of it: the chart beside it or the default
    one, no corners, light-off frame or passes (see
    :func:`pocketrefl.capture.autodetect.resolve_capture`, which completes it). Checks made
    here: format version, exactly one of ``video``/``frames`` and that they exist, field
    types, corner shapes / finiteness / convexity, the response curve (and its CSV), the
    chart file's existence. Checks that need the frames (corners inside the image, passes
    within the frame count, frame sizes) are made when the frames are opened or sampled.
    """
    p = Path(folder_or_json)
    if p.is_dir():
        p = p / "capture.json"
    if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES:  # a bare video (capture/autodetect)
        from .autodetect import capture_from_video

        return capture_from_video(p)[0]
    p = p.resolve()
    d = read_json(
        p, what="capture file", hint="Pass a capture folder holding capture.json (formats.md)"
    )
    return capture_from_dict(d, p)


def _corners_list(c: NDArray[np.float64]) -> list[list[float]]:
    return [[float(x), float(y)] for x, y in np.asarray(c)]


def capture_to_dict(capture: Capture, base: Path) -> dict[str, Any]:
    """The JSON object of ``capture`` with paths relative to ``base`` (the output folder)."""
    d: dict[str, Any] = {"format": capture.format}
    if capture.video is not None:
        d["video"] = _rel(capture.video, base)
    else:
        d["frames"] = _rel(str(capture.frames), base)
    if capture.light_off_frame is not None:
        d["light_off_frame"] = int(capture.light_off_frame)
    d["camera_response"] = capture.camera_response.to_dict(base)
    if capture.saturation_level is not None:
        d["saturation_level"] = int(capture.saturation_level)
    chart: dict[str, Any] = {}
    if capture.chart_spec is not None:
        chart["spec"] = _rel(capture.chart_spec, base)
    if capture.chart_corners_px is not None:
        chart["corners_px"] = _corners_list(capture.chart_corners_px)
    chart.update(capture.chart_extra)
    d["chart"] = chart
    target: dict[str, Any] = {}
    if capture.target_corners_px is not None:
        target["corners_px"] = _corners_list(capture.target_corners_px)
    target["size_mm"] = [float(v) for v in capture.target_size_mm]
    target.update(capture.target_extra)
    d["target"] = target
    if capture.passes is not None:
        d["passes"] = [p.to_dict() for p in capture.passes]
    d.update(capture.extra)
    return d


def save_capture(capture: Capture, path: str | os.PathLike[str]) -> Path:
    """Write ``capture`` as ``capture.json`` atomically (temporary name, then rename).

    Parameters
    ----------
    capture
        The capture to write.
    path
        A folder (``capture.json`` is written inside) or a ``.json`` file name. Paths in the
        file are written relative to its folder, so the capture keeps pointing at its images.

    Returns
    -------
    The path written.
    """
    p = Path(path)
    if p.is_dir() or p.suffix.lower() != ".json":
        p = p / "capture.json"
    p = p.resolve()
    write_json_atomic(p, capture_to_dict(capture, p.parent))
    return p
