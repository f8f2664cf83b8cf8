"""Estimate the tube's path y(t), z(t) (+ x offset, yaw) from the chart tiles' calibrated
sequences: fit the model responses of the 23 specular tiles (known BRDFs, known positions on the
chart, the camera from camest) through the sampler's own robust tile mean and the Eq. 5 ratio to
the Lambertian tile, with one free gain per tile (exposure/ambient bias, model scale).
Frames are independent given the light's pose at that frame, so the Jacobian w.r.t. per-frame
(y, z, x, yaw) comes from 4 extra renders, chained through the spline bases."""
import math, time, numpy as np
from numba import njit
from scipy.interpolate import BSpline
from scipy.optimize import least_squares
from pocketrefl.simulate import _kernels as K
from pocketrefl.simulate.light import gauss_legendre01
from pocketrefl.brdf.split import split

TUBE_LENGTH = 600.0


def perturb_roughness(P):
    """Robustness test only: env PR_ROUGH_SEED / PR_ROUGH_SIG multiply every specular tile's
    roughness m (packed index 7) by exp(sig N(0, 1)) -- a chart spec that is wrong."""
    import os
    if os.environ.get("PR_ROUGH_SEED"):
        rng = np.random.default_rng(int(os.environ["PR_ROUGH_SEED"]))
        P[:, 7] *= np.exp(float(os.environ.get("PR_ROUGH_SIG", "0.1")) * rng.normal(size=len(P)))   # nominal, from the light's spec (not calibrated)


@njit(cache=True)
def render_tiles(pts, jid, eye, P, width, ends, glx, glw, tol, E, S):
    """E[n, t] irradiance, S[n, t, c] specular radiance of reference jid[n] (-1: none) at pts[n]."""
    f = np.empty(3)
    a = np.empty(3)
    for n in range(pts.shape[0]):
        x = pts[n, 0]
        y = pts[n, 1]
        wx = eye[0] - x
        wy = eye[1] - y
        wz = eye[2]
        nrm = math.sqrt(wx * wx + wy * wy + wz * wz)
        wx /= nrm
        wy /= nrm
        wz /= nrm
        j = jid[n]
        for t in range(ends.shape[0]):
            p0 = ends[t, 0]
            d0 = ends[t, 1, 0] - p0[0]
            d1 = ends[t, 1, 1] - p0[1]
            d2 = ends[t, 1, 2] - p0[2]
            length = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            a[0] = d0 / length
            a[1] = d1 / length
            a[2] = d2 / length
            E[n, t] = K.line_irradiance(x, y, 0.0, 0.0, 0.0, 1.0, p0, a, length, 1.0)
            if j >= 0:
                K.line_specular(P[j], x, y, wx, wy, wz, width[j], p0, a, length, 1.0, glx, glw, tol, f)
                S[n, t, 0] = f[0]
                S[n, t, 1] = f[1]
                S[n, t, 2] = f[2]
            else:
                S[n, t, 0] = 0.0
                S[n, t, 1] = 0.0
                S[n, t, 2] = 0.0


def robust_mean_axis0(v, trim=0.25):
    v = np.sort(v, axis=0)
    n = v.shape[0]
    k = int(np.floor(trim * n))
    if n - 2 * k < 1:
        k = (n - 1) // 2
    return v[k:n - k].mean(axis=0)


def ends_from(xc, y, z, yaw, L=TUBE_LENGTH):
    c = np.stack([np.broadcast_to(xc, y.shape), y, z], 1)
    a = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], 1)
    return np.ascontiguousarray(np.stack([c - 0.5 * L * a, c + 0.5 * L * a], 1))


def bspline_basis(T, n_int, deg=3):
    u = np.linspace(0, 1, T)
    kn = np.r_[np.zeros(deg), np.linspace(0, 1, n_int + 1), np.ones(deg)]
    return BSpline.design_matrix(u, kn, deg).toarray()


class TileModel:
    """Model of the calibrated tile sequences for a light path."""

    def __init__(self, cam, chart, step=4, inset=0.2):
        self.cam, self.chart = cam, chart
        self.spec = [t for t in chart.tiles if t.role == "specular"]
        self.lam = next(t for t in chart.tiles if t.role == "lambertian")
        self.P = np.ascontiguousarray(np.stack([np.asarray(t.brdf.pack(), float) for t in self.spec]))
        perturb_roughness(self.P)
        self.width = np.ascontiguousarray(np.maximum(self.P[:, 7], 1e-3))
        self.d = np.array([split(t.brdf).d for t in self.spec])
        pts, jid, self.slices = [], [], []
        n0 = 0
        for j, t in enumerate([self.lam] + self.spec):
            p, _ = cam.tile_points(t, step=step, inset=inset)
            pts.append(p); jid.append(np.full(len(p), j - 1))
            self.slices.append(slice(n0, n0 + len(p))); n0 += len(p)
        self.pts = np.ascontiguousarray(np.concatenate(pts))
        self.jid = np.ascontiguousarray(np.concatenate(jid)).astype(np.int64)
        self.glx, self.glw = gauss_legendre01(16)
        self.tol = 1e-7 / 2500.0
        self.eye = np.asarray(cam.eye, float)
        self.n_render = 0
        self.t_render = 0.0

    def __call__(self, ends):
        """(J, T, 3) model of the calibrated tile values  pi * robust(rad_j) / robust(E_L)."""
        t0 = time.time()
        T = len(ends)
        E = np.empty((len(self.pts), T)); S = np.empty((len(self.pts), T, 3))
        render_tiles(self.pts, self.jid, self.eye, self.P, self.width, ends, self.glx, self.glw, self.tol, E, S)
        EL = robust_mean_axis0(E[self.slices[0]])
        out = np.empty((len(self.spec), T, 3))
        for j in range(len(self.spec)):
            sl = self.slices[j + 1]
            rad = self.d[j][None, None, :] * E[sl][:, :, None] / np.pi + S[sl]
            out[j] = np.pi * robust_mean_axis0(rad) / EL[:, None]
        self.n_render += 1; self.t_render += time.time() - t0
        return out


class LightFit:
    def __init__(self, model, meas, valid, n_y=45, n_z=15, n_yaw=0, lam_smooth=1.0, fit_x=True, sig_z=None):
        self.sig_z = sig_z
        self.m = model
        self.meas = np.asarray(meas, float)          # (J, T, 3)
        self.valid = np.asarray(valid, bool)         # (J, T)
        J, T, _ = self.meas.shape
        self.J, self.T = J, T
        self.By = bspline_basis(T, n_y); self.Bz = bspline_basis(T, n_z)
        self.n_yaw = n_yaw
        self.Byaw = bspline_basis(T, n_yaw) if n_yaw > 0 else np.ones((T, 1))
        self.ny, self.nz, self.nw = self.By.shape[1], self.Bz.shape[1], self.Byaw.shape[1]
        self.fit_x = fit_x
        peak = np.array([np.nanmax(np.where(self.valid[j][:, None], self.meas[j], np.nan)) for j in range(J)])
        self.sigma = 0.01 + 0.02 * peak[:, None, None] + 0.05 * np.abs(self.meas)
        self.w = np.where(self.valid[:, :, None], 1.0 / self.sigma, 0.0)
        self.lam_smooth = lam_smooth
        self._cache = {}

    # parameter vector: [cy (ny), cz (nz), cyaw (nw), xc, log gains (J)]
    def unpack(self, p):
        i = 0
        cy = p[i:i + self.ny]; i += self.ny
        cz = p[i:i + self.nz]; i += self.nz
        cw = p[i:i + self.nw]; i += self.nw
        xc = p[i]; i += 1
        lg = p[i:i + self.J]
        return cy, cz, cw, xc, lg

    def path(self, p):
        cy, cz, cw, xc, lg = self.unpack(p)
        return xc, self.By @ cy, self.Bz @ cz, self.Byaw @ cw

    def _render(self, p):
        key = p.tobytes()
        if key not in self._cache:
            self._cache = {key: self._renders(p)}
        return self._cache[key]

    def _renders(self, p):
        xc, y, z, yaw = self.path(p)
        base = self.m(ends_from(xc, y, z, yaw))
        dy = (self.m(ends_from(xc, y + 0.5, z, yaw)) - base) / 0.5
        dz = (self.m(ends_from(xc, y, z + 0.5, yaw)) - base) / 0.5
        dw = (self.m(ends_from(xc, y, z, yaw + 1e-3)) - base) / 1e-3
        dx = (self.m(ends_from(xc + 1.0, y, z, yaw)) - base) / 1.0 if self.fit_x else np.zeros_like(base)
        return base, dy, dz, dw, dx

    def _smooth_rows(self, p):
        cy, cz, cw, xc, lg = self.unpack(p)
        r = [self.lam_smooth * np.diff(cy, 2) / 20.0, self.lam_smooth * np.diff(cz, 2) / 20.0]
        if self.n_yaw > 0:
            r.append(self.lam_smooth * np.diff(cw, 2) / 0.02)
        if self.sig_z:
            r.append((cz - cz.mean()) / self.sig_z)
        return np.concatenate(r)

    def residual(self, p):
        base = self.m(ends_from(*self.path(p)[:1], *self.path(p)[1:])) if p.tobytes() not in self._cache else self._cache[p.tobytes()][0]
        g = np.exp(self.unpack(p)[4])
        r = (self.meas - g[:, None, None] * base) * self.w
        return np.concatenate([r.ravel(), self._smooth_rows(p)])

    def jac(self, p):
        base, dy, dz, dw, dx = self._render(p)
        g = np.exp(self.unpack(p)[4])
        gw = -(g[:, None, None] * self.w)                        # d r / d model
        ry = (gw * dy).reshape(-1, self.T, 1)                   # rows (J*T*3) grouped by frame
        def chain(dm, Bs):
            a = (gw * dm)                                        # (J, T, 3)
            return np.einsum("jtc,tk->jtck", a, Bs).reshape(-1, Bs.shape[1])
        cols = [chain(dy, self.By), chain(dz, self.Bz), chain(dw, self.Byaw), (gw * dx).reshape(-1, 1)]
        Jg = np.zeros((self.J, self.T, 3, self.J))
        for j in range(self.J):
            Jg[j, :, :, j] = gw[j] * base[j]
        cols.append(Jg.reshape(-1, self.J))
        Jd = np.concatenate(cols, 1)
        # smoothness rows (linear)
        n = len(p); rows = []
        def d2(nc, scale, off):
            D = np.zeros((nc - 2, n))
            for i in range(nc - 2):
                D[i, off + i:off + i + 3] = np.array([1, -2, 1]) * self.lam_smooth / scale
            return D
        rows.append(d2(self.ny, 20.0, 0)); rows.append(d2(self.nz, 20.0, self.ny))
        if self.n_yaw > 0:
            rows.append(d2(self.nw, 0.02, self.ny + self.nz))
        if self.sig_z:
            D = np.zeros((self.nz, n)); D[:, self.ny:self.ny + self.nz] = (np.eye(self.nz) - 1.0 / self.nz) / self.sig_z
            rows.append(D)
        return np.concatenate([Jd] + rows, 0)

    def fun(self, p):
        key = p.tobytes()
        base = self._cache[key][0] if key in self._cache else self.m(ends_from(*self.path(p)))
        g = np.exp(self.unpack(p)[4])
        r = (self.meas - g[:, None, None] * base) * self.w
        return np.concatenate([r.ravel(), self._smooth_rows(p)])

    def pack(self, xc, y, z, yaw=0.0, lg=None):
        cy = np.linalg.lstsq(self.By, y, rcond=None)[0]
        cz = np.linalg.lstsq(self.Bz, z, rcond=None)[0]
        cw = np.linalg.lstsq(self.Byaw, np.broadcast_to(yaw, (self.T,)), rcond=None)[0]
        lg = np.zeros(self.J) if lg is None else lg
        return np.concatenate([cy, cz, cw, [xc], lg])

    def best_gains(self, p):
        base = self.m(ends_from(*self.path(p)))
        w2 = self.w ** 2
        g = (w2 * base * self.meas).sum((1, 2)) / np.maximum((w2 * base ** 2).sum((1, 2)), 1e-30)
        q = p.copy(); q[-self.J:] = np.log(np.maximum(g, 1e-6)); return q

    def solve(self, p0, max_nfev=30, verbose=0, fixed=None):
        """Fit; `fixed`: boolean mask of parameters held at p0."""
        fixed = np.zeros(len(p0), bool) if fixed is None else fixed
        free = ~fixed
        def F(q):
            p = p0.copy(); p[free] = q; return self.fun(p)
        def Jf(q):
            p = p0.copy(); p[free] = q; return self.jac(p)[:, free]
        r = least_squares(F, p0[free], jac=Jf, method="trf", x_scale="jac", max_nfev=max_nfev, verbose=verbose,
                          ftol=1e-6, xtol=1e-6)
        p = p0.copy(); p[free] = r.x
        return p, r


class TileModelRaw(TileModel):
    """Returns (rad_j robust means (J, T, 3), rad_L robust mean (T, 3)), radiance for I0 = 1."""

    def __call__(self, ends):
        t0 = time.time()
        T = len(ends)
        E = np.empty((len(self.pts), T)); S = np.empty((len(self.pts), T, 3))
        render_tiles(self.pts, self.jid, self.eye, self.P, self.width, ends, self.glx, self.glw, self.tol, E, S)
        radL = self.dL[None, :] * robust_mean_axis0(E[self.slices[0]])[:, None] / np.pi
        out = np.empty((len(self.spec), T, 3))
        for j in range(len(self.spec)):
            sl = self.slices[j + 1]
            out[j] = robust_mean_axis0(self.d[j][None, None, :] * E[sl][:, :, None] / np.pi + S[sl])
        self.n_render += 1; self.t_render += time.time() - t0
        return out, radL


class LightFitRaw(LightFit):
    """Exposure-free fit on u_j = v_j / v_L (linear tile means WITHOUT the light-off subtraction):
        u_j,c(t) = (g_j rad_j,c(t) + beta_c o_j,c) / (rad_L,c(t) + beta_c o_L,c)
    o = the light-off frame's tile means (ambient), beta_c = 1 / (I0 e(1) wb_c(1)) (3 unknowns),
    g_j per-tile model gains.  Exact for the exposure / white balance / ambient chain."""

    def __init__(self, model, v, vL, o, oL, valid, dL, **kw):
        self.o, self.oL, self.dL = np.asarray(o, float), np.asarray(oL, float), np.asarray(dL, float)
        u = dL[None, None] * np.asarray(v, float) / np.asarray(vL, float)[None]
        super().__init__(model, u, valid, **kw)

    def unpack(self, p):
        cy, cz, cw, xc, lg = super().unpack(p[:-3])
        return cy, cz, cw, xc, lg

    def path(self, p):
        return super().path(p[:-3])

    def _pred(self, p, mod):
        rad, radL = mod
        g = np.exp(p[-3 - self.J:-3]); b = np.exp(p[-3:])
        N = g[:, None, None] * rad + b[None, None] * self.o[:, None, :]
        D = radL + b[None] * self.oL[None]
        return N, D, g, b

    def _renders(self, p):
        xc, y, z, yaw = self.path(p)
        base = self.m(ends_from(xc, y, z, yaw))
        outs = [base]
        for args, h in (((xc, y + 0.5, z, yaw), 0.5), ((xc, y, z + 0.5, yaw), 0.5), ((xc, y, z, yaw + 1e-3), 1e-3),
                        ((xc + 1.0, y, z, yaw), 1.0)):
            if h == 1.0 and not self.fit_x:
                outs.append((np.zeros_like(base[0]), np.zeros_like(base[1]))); continue
            m2 = self.m(ends_from(*args))
            outs.append(((m2[0] - base[0]) / h, (m2[1] - base[1]) / h))
        return outs

    def fun(self, p):
        key = p.tobytes()
        mod = self._cache[key][0] if key in self._cache else self.m(ends_from(*self.path(p)))
        N, D, g, b = self._pred(p, mod)
        r = (self.meas - self.dL * N / D[None]) * self.w
        return np.concatenate([r.ravel(), self._smooth_rows(p)])

    def jac(self, p):
        outs = self._render(p)
        N, D, g, b = self._pred(p, outs[0])
        W = -self.dL * self.w                                     # d r / d u
        def du(drad, dradL):
            return (g[:, None, None] * drad) / D[None] - N * dradL[None] / D[None] ** 2
        def chain(a, Bs):
            return np.einsum("jtc,tk->jtck", a, Bs).reshape(-1, Bs.shape[1])
        cols = [chain(W * du(*outs[1]), self.By), chain(W * du(*outs[2]), self.Bz), chain(W * du(*outs[3]), self.Byaw),
                (W * du(*outs[4])).reshape(-1, 1)]
        Jg = np.zeros((self.J, self.T, 3, self.J))
        for j in range(self.J):
            Jg[j, :, :, j] = W[j] * g[j] * outs[0][0][j] / D
        cols.append(Jg.reshape(-1, self.J))
        Jb = np.zeros((self.J, self.T, 3, 3))
        for c in range(3):
            Jb[:, :, c, c] = W[:, :, c] * (b[c] * self.o[:, None, c] / D[None, :, c] - N[:, :, c] * b[c] * self.oL[c] / D[None, :, c] ** 2)
        cols.append(Jb.reshape(-1, 3))
        Jd = np.concatenate(cols, 1)
        n = len(p)
        rows = self._smooth_jac(n)
        return np.concatenate([Jd, rows], 0)

    def _smooth_jac(self, n):
        rows = []
        def d2(nc, scale, off):
            D = np.zeros((nc - 2, n))
            for i in range(nc - 2):
                D[i, off + i:off + i + 3] = np.array([1, -2, 1]) * self.lam_smooth / scale
            return D
        rows.append(d2(self.ny, 20.0, 0)); rows.append(d2(self.nz, 20.0, self.ny))
        if self.n_yaw > 0:
            rows.append(d2(self.nw, 0.02, self.ny + self.nz))
        if self.sig_z:
            D = np.zeros((self.nz, n)); D[:, self.ny:self.ny + self.nz] = (np.eye(self.nz) - 1.0 / self.nz) / self.sig_z
            rows.append(D)
        return np.concatenate(rows, 0)

    def pack(self, xc, y, z, yaw=0.0, lg=None, lb=None):
        p = super().pack(xc, y, z, yaw, lg)
        return np.concatenate([p, np.zeros(3) if lb is None else lb])

    def best_gains(self, p):
        """Gains g_j and beta by a few Gauss-Newton steps with the geometry fixed."""
        mod = self.m(ends_from(*self.path(p)))
        q = p.copy()
        for _ in range(8):
            N, D, g, b = self._pred(q, mod)
            r = ((self.meas - self.dL * N / D[None]) * self.w).ravel()
            W = -self.dL * self.w
            Jg = np.zeros((self.J, self.T, 3, self.J))
            for j in range(self.J):
                Jg[j, :, :, j] = W[j] * g[j] * mod[0][j] / D
            Jb = np.zeros((self.J, self.T, 3, 3))
            for c in range(3):
                Jb[:, :, c, c] = W[:, :, c] * (b[c] * self.o[:, None, c] / D[None, :, c] - N[:, :, c] * b[c] * self.oL[c] / D[None, :, c] ** 2)
            A = np.concatenate([Jg.reshape(-1, self.J), Jb.reshape(-1, 3)], 1)
            step = np.linalg.lstsq(A, -r, rcond=None)[0]
            q[-3 - self.J:] += np.clip(step, -1, 1)
        return q


class LightFitRawM(LightFitRaw):
    """LightFitRaw + one free log-roughness per specular tile (prior N(spec, sig_m)), p = [... , lb(3), lm(J)].
    Tiles are independent given the light, so d/d lm_j for all j comes from ONE extra render."""

    def __init__(self, *a, sig_m=0.2, **kw):
        super().__init__(*a, **kw)
        self.P0 = self.m.P.copy(); self.sig_m = sig_m

    def set_m(self, lm):
        self.m.P[:, 7] = self.P0[:, 7] * np.exp(lm); self.m.width[:] = np.maximum(self.m.P[:, 7], 1e-3)

    def _pred(self, p, mod):
        return LightFitRaw._pred(self, p[:-self.J], mod)

    def _renders(self, p):
        lm = p[-self.J:]
        self.set_m(lm)
        outs = LightFitRaw._renders(self, p)
        h = 0.02
        self.set_m(lm + h)
        m2 = self.m(ends_from(*self.path(p)))
        self.set_m(lm)
        outs.append(((m2[0] - outs[0][0]) / h, np.zeros_like(outs[0][1])))
        return outs

    def fun(self, p):
        key = p.tobytes()
        if key in self._cache:
            mod = self._cache[key][0]
        else:
            self.set_m(p[-self.J:]); mod = self.m(ends_from(*self.path(p)))
        N, D, g, b = self._pred(p, mod)
        r = (self.meas - self.dL * N / D[None]) * self.w
        return np.concatenate([r.ravel(), self._smooth_rows(p), p[-self.J:] / self.sig_m])

    def jac(self, p):
        outs = self._render(p)
        N, D, g, b = self._pred(p, outs[0])
        W = -self.dL * self.w
        def du(drad, dradL):
            return (g[:, None, None] * drad) / D[None] - N * dradL[None] / D[None] ** 2
        def chain(a, Bs):
            return np.einsum("jtc,tk->jtck", a, Bs).reshape(-1, Bs.shape[1])
        cols = [chain(W * du(*outs[1]), self.By), chain(W * du(*outs[2]), self.Bz), chain(W * du(*outs[3]), self.Byaw),
                (W * du(*outs[4])).reshape(-1, 1)]
        Jg = np.zeros((self.J, self.T, 3, self.J))
        for j in range(self.J):
            Jg[j, :, :, j] = W[j] * g[j] * outs[0][0][j] / D
        cols.append(Jg.reshape(-1, self.J))
        Jb = np.zeros((self.J, self.T, 3, 3))
        for c in range(3):
            Jb[:, :, c, c] = W[:, :, c] * (b[c] * self.o[:, None, c] / D[None, :, c] - N[:, :, c] * b[c] * self.oL[c] / D[None, :, c] ** 2)
        cols.append(Jb.reshape(-1, 3))
        dm = W * du(*outs[5])
        Jm = np.zeros((self.J, self.T, 3, self.J))
        for j in range(self.J):
            Jm[j, :, :, j] = dm[j]
        cols.append(Jm.reshape(-1, self.J))
        Jd = np.concatenate(cols, 1)
        n = len(p)
        rows = self._smooth_jac(n)
        Pm = np.zeros((self.J, n)); Pm[:, n - self.J:] = np.eye(self.J) / self.sig_m
        return np.concatenate([Jd, rows, Pm], 0)

    def pack(self, xc, y, z, yaw=0.0, lg=None, lb=None, lm=None):
        p = LightFitRaw.pack(self, xc, y, z, yaw, lg, lb)
        return np.concatenate([p, np.zeros(self.J) if lm is None else lm])
