"""Camera and chart placement from the capture alone (capture.json corners + chart.json).

World frame (docs/conventions.md): Z up, plane Z = 0, target centred at the origin, target mm
frame (0,0)..(W,H) -> world (-W/2, -H/2)..(W/2, H/2).  Pinhole, square pixels, principal point at
the image centre; f from |r1| = |r2| of the target homography (r1.r2 = 0 degenerates here), or
jointly from both planes' homographies (same f, same plane)."""
import json, numpy as np
import cv2
from pocketrefl.chart import load_chart
from pocketrefl.capture.geometry import homography_from_corners, tile_pixels


def _f_from_h(Hc_list):
    rows, rhs = [], []
    for Hc in Hc_list:
        h1, h2 = Hc[:, 0], Hc[:, 1]
        rows += [h1[0] * h2[0] + h1[1] * h2[1], (h1[0] ** 2 + h1[1] ** 2) - (h2[0] ** 2 + h2[1] ** 2)]
        rhs += [-h1[2] * h2[2], -(h1[2] ** 2 - h2[2] ** 2)]
    A_, b_ = np.array(rows), np.array(rhs)
    return float(np.sqrt(1.0 / (A_ @ b_ / (A_ @ A_))))


def _pose(Hc, f):
    Ki = np.diag([1 / f, 1 / f, 1.0])
    r1, r2, tt = Ki @ Hc[:, 0], Ki @ Hc[:, 1], Ki @ Hc[:, 2]
    s = 2.0 / (np.linalg.norm(r1) + np.linalg.norm(r2))
    r1, r2, tt = r1 * s, r2 * s, tt * s
    if tt[2] < 0:
        r1, r2, tt = -r1, -r2, -tt
    R = np.stack([r1, r2, np.cross(r1, r2)], 1)
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    return R, tt


class CameraEstimate:
    def __init__(self, cap_dir, corner_noise_px=0.0, seed=3):
        cap = json.load(open(f"{cap_dir}/capture.json"))
        self.chart = load_chart(f"{cap_dir}/{cap['chart']['spec']}")
        from PIL import Image
        im = Image.open(f"{cap_dir}/frames/00001.png")
        self.W, self.H = im.size
        self.size = np.asarray(cap["target"]["size_mm"], float)
        tc = np.array(cap["target"]["corners_px"], float)
        cc = np.array(cap["chart"]["corners_px"], float)
        if corner_noise_px > 0:
            rng = np.random.default_rng(seed)
            tc = tc + rng.normal(0, corner_noise_px, tc.shape)
            cc = cc + rng.normal(0, corner_noise_px, cc.shape)
        self.tc, self.cc = tc, cc
        W_, H_ = self.size
        self.target_origin = -0.5 * self.size
        Ht = homography_from_corners(tc, self.size)          # target mm -> px
        Hch = homography_from_corners(cc, self.chart.size_mm)  # chart mm -> px
        self.Ht_mm, self.Hch_mm = Ht, Hch
        C = np.array([[1, 0, -self.W / 2], [0, 1, -self.H / 2], [0, 0, 1.0]])
        # target world (x, y) -> px: Ht composed with the shift world -> target mm
        Sh = np.array([[1, 0, -self.target_origin[0]], [0, 1, -self.target_origin[1]], [0, 0, 1.0]])
        Hw = C @ Ht @ Sh
        self.f_target = _f_from_h([Hw])
        self.f = self.f_target
        self.R, self.t = _pose(Hw, self.f)
        self.eye = -self.R.T @ self.t
        self.K = np.array([[self.f, 0, self.W / 2], [0, self.f, self.H / 2], [0, 0, 1.0]])
        # chart placement: back-project its corners onto Z = 0, fit a 2D rigid transform
        pw = self.backproject(cc)
        cm = np.array([[0, 0], [self.chart.size_mm[0], 0], list(self.chart.size_mm), [0, self.chart.size_mm[1]]], float)
        self.chart_R2, self.chart_t2 = _rigid2d(cm, pw)
        self.chart_origin = self.chart_t2
        self.chart_fit_rms = float(np.sqrt(np.mean(np.sum((cm @ self.chart_R2.T + self.chart_t2 - pw) ** 2, 1))))

    def project(self, Xw):
        Xw = np.atleast_2d(Xw)
        if Xw.shape[1] == 2:
            Xw = np.c_[Xw, np.zeros(len(Xw))]
        Xc = Xw @ self.R.T + self.t
        return (Xc[:, :2] / Xc[:, 2:]) * self.f + np.array([self.W / 2, self.H / 2])

    def backproject(self, px):
        px = np.atleast_2d(px)
        d = np.c_[(px - np.array([self.W / 2, self.H / 2])) / self.f, np.ones(len(px))] @ self.R  # world dirs
        s = -self.eye[2] / d[:, 2]
        return (self.eye[None] + s[:, None] * d)[:, :2]

    def chart_to_world(self, xy_mm):
        return np.asarray(xy_mm, float) @ self.chart_R2.T + self.chart_t2

    def tile_points(self, tile, step=1, inset=0.2):
        """World (x, y) of the pixel centres the sampler averages for this tile (every
        `step`-th row and column of them)."""
        rr, cc = tile_pixels(self.Hch_mm, tile.rect_mm, inset, image_shape=(self.H, self.W))
        ur, uc = np.unique(rr), np.unique(cc)
        keep = np.isin(rr, ur[(ur - ur[0]) % step == step // 2]) & np.isin(cc, uc[(uc - uc[0]) % step == step // 2])
        px = np.c_[cc[keep] + 0.5, rr[keep] + 0.5]
        return self.backproject(px), len(rr)


def _rigid2d(a, b):
    ma, mb = a.mean(0), b.mean(0)
    U, _, Vt = np.linalg.svd((b - mb).T @ (a - ma))
    R = U @ np.diag([1, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    return R, mb - R @ ma


if __name__ == "__main__":
    import sys
    cap = "/tmp/rc/demo/capture"
    gt = json.load(open(f"{cap}/ground_truth/camera.json")); sc = json.load(open(f"{cap}/ground_truth/scene.json"))
    for nz in (0.0, 0.25, 0.5, 1.0):
        errs = []
        for seed in range(20 if nz > 0 else 1):
            c = CameraEstimate(cap, nz, seed)
            errs.append([c.f - gt["focal_px"], *(c.eye - gt["eye_mm"]), *(c.chart_origin - sc["chart_origin_world_mm"]),
                         np.degrees(np.arccos(np.clip((np.trace(c.R.T @ np.array(gt["R_world_to_camera"])) - 1) / 2, -1, 1)))])
        e = np.array(errs)
        print(f"corner noise {nz} px: rms over seeds  df {np.sqrt((e[:,0]**2).mean()):.1f} px  eye dx,dy,dz "
              + " ".join(f"{np.sqrt((e[:,k]**2).mean()):.2f}" for k in (1, 2, 3)) + " mm  chart origin "
              + " ".join(f"{np.sqrt((e[:,k]**2).mean()):.2f}" for k in (4, 5)) + f" mm  rot {np.sqrt((e[:,6]**2).mean()):.3f} deg")
    c = CameraEstimate(cap)
    print("f", c.f, "eye", c.eye, "chart origin", c.chart_origin, "chart R", c.chart_R2.round(6).tolist(), "fit rms", c.chart_fit_rms)
