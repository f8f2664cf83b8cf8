"""The ground truth a simulated capture carries (``ground_truth/`` of the capture folder)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from ..brdf import BRDF, from_descriptor

__all__ = ["GroundTruth", "load_ground_truth"]


@dataclass
class GroundTruth:
    """Known target SVBRDF: a material-index map over the target and the materials' BRDFs.

    Attributes
    ----------
    names : list of str
        Material names, index order.
    brdfs : list of BRDF
        Their BRDF models.
    index : (Ny, Nx) int
        Material index of each texel of the target's millimetre frame (conventions.md texels).
    size_mm : (2,)
        Target size.
    """

    names: list[str]
    brdfs: list[BRDF]
    index: NDArray[np.int64]
    size_mm: NDArray[np.float64]

    def packed(self) -> NDArray[np.float64]:
        return np.stack([b.pack() for b in self.brdfs])

    def at_texels(self, resolution: tuple[int, int], *, erode: int = 1) -> NDArray[np.int64]:
        """Material index at the centres of an (Ry, Rx) map; −1 where the texel straddles a
        boundary (within ``erode`` texels of another material, to avoid mixed pixels)."""
        ry, rx = resolution
        ny, nx = self.index.shape
        ys = np.minimum(((np.arange(ry) + 0.5) / ry * ny).astype(int), ny - 1)
        xs = np.minimum(((np.arange(rx) + 0.5) / rx * nx).astype(int), nx - 1)
        idx = self.index[np.ix_(ys, xs)].astype(np.int64)
        if erode > 0:
            k = np.ones((2 * erode + 1, 2 * erode + 1), np.uint8)
            out = idx.copy()
            for m in np.unique(idx):
                mask = (idx == m).astype(np.uint8)
                inner = cv2.erode(mask, k, borderType=cv2.BORDER_REPLICATE)
                out[(mask == 1) & (inner == 0)] = -1
            idx = out
        return idx


def load_ground_truth(capture: str | os.PathLike[str]) -> GroundTruth:
    """Read ``ground_truth/`` from a simulated capture folder."""
    folder = Path(capture)
    if folder.suffix == ".json":
        folder = folder.parent
    gt = folder / "ground_truth"
    mats_path = gt / "target_materials.json"
    if not mats_path.exists():
        raise InputError(
            "this capture has no ground truth (not simulated?)",
            file=mats_path,
            hint="Ground-truth errors need a capture made by `pocketrefl simulate`",
        )
    mats = json.loads(mats_path.read_text())
    if isinstance(mats, dict) and mats.get("kind") == "svbrdf":
        raise InputError(
            "this capture was simulated from an SVBRDF folder",
            file=mats_path,
            hint="Compare against it with load_ground_truth_svbrdf() and svbrdf_errors()",
        )
    if isinstance(mats, dict):
        mats = mats.get("materials", [])
    names = [m["name"] for m in mats]
    brdfs = [
        from_descriptor(
            m["descriptor"] if "descriptor" in m else m["brdf"],
            file=mats_path,
            field=f"[{i}].descriptor",
        )
        for i, m in enumerate(mats)
    ]
    if (gt / "material_index.npy").exists():
        index = np.load(gt / "material_index.npy")
    elif (gt / "material_index.png").exists():
        index = cv2.imread(str(gt / "material_index.png"), cv2.IMREAD_UNCHANGED)
    else:
        raise InputError(
            "no material index map",
            file=gt,
            hint="Expected material_index.npy or material_index.png",
        )
    cap = json.loads((folder / "capture.json").read_text())
    size = np.asarray(cap["target"]["size_mm"], float)
    return GroundTruth(names, brdfs, np.asarray(index, np.int64), size)


def load_ground_truth_svbrdf(capture: str | os.PathLike[str]):
    """The target SVBRDF of a capture simulated from an SVBRDF folder (``target_svbrdf/``)."""
    from ..svbrdf import load

    gt = Path(capture)
    if gt.suffix == ".json":
        gt = gt.parent
    folder = gt / "ground_truth" / "target_svbrdf"
    if not folder.exists():
        raise InputError("this capture was not simulated from an SVBRDF folder", file=folder)
    return load(folder)


@dataclass
class ObservedGeometry:
    """The light and view geometry of a simulated capture (``ground_truth/``), loaded once."""

    eye_mm: NDArray[np.float64]
    p0: NDArray[np.float64]  # (F, 3) tube end points of the lit frames, world mm
    p1: NDArray[np.float64]
    size_mm: NDArray[np.float64]

    @classmethod
    def load(cls, capture: str | os.PathLike[str]) -> ObservedGeometry:
        folder = Path(capture)
        gt = folder / "ground_truth"
        cam = json.loads((gt / "camera.json").read_text())
        frames = [
            f
            for f in json.loads((gt / "light_path.json").read_text())["frames"]
            if f.get("on", True)
        ]
        size = json.loads((folder / "capture.json").read_text())["target"]["size_mm"]
        return cls(
            np.asarray(cam["eye_mm"], float),
            np.array([f["p0"] for f in frames], float).reshape(-1, 3),
            np.array([f["p1"] for f in frames], float).reshape(-1, 3),
            np.asarray(size, float),
        )

    def at(self, point_mm, *, samples: int = 9, frame_step: int = 1):
        """(wi, wo), (F · samples, 3): every lit frame's ``samples`` points along the tube.

        ``frame_step`` > 1 keeps every ``frame_step``-th lit frame only (the light moves a few
        millimetres per frame, so the directions of neighbouring frames nearly coincide).
        """
        p = np.array([point_mm[0] - self.size_mm[0] / 2, point_mm[1] - self.size_mm[1] / 2, 0.0])
        wo = (self.eye_mm - p) / np.linalg.norm(self.eye_mm - p)
        u = (np.arange(samples) + 0.5) / samples
        p0, p1 = self.p0[::frame_step], self.p1[::frame_step]
        pts = p0[:, None] + u[None, :, None] * (p1 - p0)[:, None]
        d = (pts - p).reshape(-1, 3)
        wi = d / np.linalg.norm(d, axis=1, keepdims=True)
        return wi, np.broadcast_to(wo, wi.shape).copy()


def observed_directions(capture: str | os.PathLike[str], point_mm, *, samples: int = 9):
    """Light and view directions a simulated capture observed at a target point.

    ``point_mm`` is (x_mm, y_mm) in the target's frame. Each lit frame contributes ``samples``
    directions towards evenly spaced points of the tube (from ``ground_truth/light_path.json``)
    with the view towards the camera (``ground_truth/camera.json``). Returns (wi, wo), (N, 3).
    """
    return ObservedGeometry.load(capture).at(point_mm, samples=samples)
