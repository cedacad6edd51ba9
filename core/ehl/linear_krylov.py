"""linear_solver "krylov": Newton steps by right-preconditioned GMRES on the exact Jacobian
(matrix-free, deflection by FFT), preconditioned by the Jacobian's near-diagonal band (banded LU)
with the bordering (h0 column, load row; Fischer-Burmeister: the gap-branch nodes' rows and columns)
eliminated exactly by a small Schur complement. O(N log N) an iteration instead of a dense LU's O(N^3)."""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla
from scipy.linalg import lapack

from . import kernels_dense as kd
from .distributive_krylov import band_factor, band_solve, deflect, krylov_update
from .fields import CONTACT_FILM_M, bands
from .gmres import FBSystem, fb_operator, gmres, inexact_rtol
from .jit import kernel
from .kernels import band_apply

ACTIVE_SET_PIVOT = 1.0   # the Reynolds band's LU: partial pivoting (band_factor's threshold)


@kernel()
def _active_set_apply(v, ap, ah, kf, nfft, ps, hs, dxw, rs, y):
    """y = rs * (J v) for the bordered Jacobian in scaled unknowns (dp / p_s, dh0 / h_s), matrix-free:
    J = [[A_p + A_h K, A_h 1], [dx / w, 0]], K applied by FFT."""
    n = ap.shape[1]
    dp = np.empty(n)
    for i in range(n):
        dp[i] = v[i] * ps
    dh = np.empty(n)
    deflect(dp, kf, nfft, dh)
    for i in range(n):
        dh[i] += v[n] * hs
    y1 = band_apply(ap, dp)
    y2 = band_apply(ah, dh)
    for i in range(n):
        y[i] = (y1[i] + y2[i]) * rs[i]
    y[n] = dxw * dp.sum() * rs[n]


@kernel()
def _active_set_precondition(r, AB, q, ipiv, top, g, lg, out):
    """out = M^-1 r: the band of the Reynolds block, the h0 column and load row by a Schur complement."""
    n = g.shape[0]
    y = r[:n].copy()
    band_solve(AB, n, q, q, ipiv, top, y)
    z = (y.sum() - r[n]) / lg
    for i in range(n):
        out[i] = y[i] - g[i] * z
    out[n] = z


@kernel(nogil=True)
def active_set_krylov(ap, ah, kern, kf, nfft, q, ps, hs, load_scale, dxw, res, rtol, maxit, restarts, V, Z, H):
    """BandedKrylov.active_set's Newton step in one call: the band of the scaled Jacobian
    (kernels_dense.banded_jacobian) by band LU, and right-preconditioned restarted GMRES(maxit) as
    gmres.gmres (classical Gram-Schmidt twice, Givens rotations, the true residual checked at each
    restart) with the deflection by FFT. load_scale: the load row's scale w / (dx p_s); V, Z, H:
    workspace of maxit + 1, maxit rows of at least n + 1 columns and (maxit + 1, maxit).
    Returns (d, row scales, GMRES iterations (matrix products), status: 0 converged, 1 singular band,
    2 GMRES short of rtol)."""
    n = ap.shape[1]
    m = n + 1
    ab = np.zeros((3 * q + 1, n))
    col = np.empty(n)
    rs = np.empty(m)
    kd.banded_jacobian(ap, ah, kern, q, ps, hs, ab, col, rs)
    rs[n] = load_scale
    x = np.zeros(m)
    AB = np.ascontiguousarray(ab.T)          # LAPACK band storage, transposed: band_factor's layout
    ipiv, top = np.empty(n, np.int64), np.empty(n, np.int64)
    if band_factor(AB, n, q, q, ipiv, top, ACTIVE_SET_PIVOT) < 0:
        return x, rs, 0, 1
    g = col.copy()
    band_solve(AB, n, q, q, ipiv, top, g)
    lg = g.sum()
    if lg == 0.0 or not np.isfinite(lg):
        return x, rs, 0, 1
    b = res * rs
    nb_ = np.sqrt(np.sum(b * b))
    if nb_ == 0.0:
        return x, rs, 0, 0
    total = 0
    r = b.copy()
    w = np.empty(m)
    h = np.empty(maxit + 1)
    cs, sn, gg = np.zeros(maxit), np.zeros(maxit), np.zeros(maxit + 1)
    for _ in range(restarts):
        beta = np.sqrt(np.sum(r * r))
        if beta <= rtol * nb_:
            return x, rs, total, 0
        H[:, :] = 0.0
        gg[:] = 0.0
        gg[0] = beta
        for l in range(m):
            V[0, l] = r[l] / beta
        k_used = 0
        for k in range(maxit):
            _active_set_precondition(V[k], AB, q, ipiv, top, g, lg, Z[k])
            _active_set_apply(Z[k], ap, ah, kf, nfft, ps, hs, dxw, rs, w)
            for i in range(k + 1):
                h[i] = 0.0
            for sweep in range(2):            # classical Gram-Schmidt, twice
                for i in range(k + 1):
                    s = 0.0
                    for l in range(m):
                        s += V[i, l] * w[l]
                    H[i, k] = s
                for i in range(k + 1):
                    s = H[i, k]
                    for l in range(m):
                        w[l] -= s * V[i, l]
                    h[i] += s
            hn = np.sqrt(np.sum(w * w))
            for i in range(k + 1):
                H[i, k] = h[i]
            H[k + 1, k] = hn
            for i in range(k):
                a, c = H[i, k], H[i + 1, k]
                H[i, k] = cs[i] * a + sn[i] * c
                H[i + 1, k] = -sn[i] * a + cs[i] * c
            den = math.hypot(H[k, k], H[k + 1, k])
            if den > 0:
                cs[k], sn[k] = H[k, k] / den, H[k + 1, k] / den
            else:
                cs[k], sn[k] = 1.0, 0.0
            H[k, k], H[k + 1, k] = den, 0.0
            gg[k + 1] = -sn[k] * gg[k]
            gg[k] = cs[k] * gg[k]
            k_used = k + 1
            total += 1
            if abs(gg[k + 1]) <= 0.5 * rtol * nb_ or hn == 0.0:
                break
            for l in range(m):
                V[k + 1, l] = w[l] / hn
        krylov_update(H, gg, Z, k_used, m, x)
        _active_set_apply(x, ap, ah, kf, nfft, ps, hs, dxw, rs, w)
        for l in range(m):
            r[l] = b[l] - w[l]
        total += 1
    ok = np.sqrt(np.sum(r * r)) <= rtol * nb_ and np.all(np.isfinite(x))
    return x, rs, total, 0 if ok else 2


class BandedKrylov:
    def __init__(self, S):
        self.S = S
        self.work = None         # ((nodes, GMRES size), active_set_krylov's arrays), allocated once a grid

    def reset(self):
        pass

    def active_set(self, p, F, st, fixed, res):
        """The active set's Newton step (active_set_krylov: one numba call); sets S.row_scale; None if
        the band is singular or GMRES does not converge."""
        S = self.S
        grid, n, dx = S.grid, S.grid.n, S.grid.dx
        t = S.tuning
        ap, ah = bands(p, F, st, dx, fixed)
        key = (n, t.krylov_max)
        if self.work is None or self.work[0] != key:
            self.work = (key, (np.empty((t.krylov_max + 1, n + 1)), np.empty((t.krylov_max, n + 1)),
                               np.zeros((t.krylov_max + 1, t.krylov_max))))
        V, Z, H = self.work[1]
        d, rs, its, status = active_set_krylov(
            ap, ah, grid.kern, grid.kf, int(grid.nfft), int(t.krylov_band), S.p_scale, S.h_scale, st.w / (dx * S.p_scale),
            dx / st.w, np.ascontiguousarray(res, dtype=float), inexact_rtol(S, t.krylov_rtol_max), int(t.krylov_max),
            int(t.krylov_restarts), V, Z, H)
        if status == 1:
            return None
        S.row_scale = rs
        S.n_factor += 1
        S.n_gmres += its
        S.n_fft += its
        return d if status == 0 else None

    def fischer_burmeister(self, sy: FBSystem):
        """(d, row scales) of the reduced Fischer-Burmeister system, or None. Preconditioner: the band
        of the n x n block (t unknowns, Reynolds rows), the bordering eliminated by a Schur complement."""
        S = self.S
        ap, ah, tsub, tdiag, a1, b1, G, da, db, st, rhs = (sy.ap, sy.ah, sy.tsub, sy.tdiag, sy.a1, sy.b1, sy.G, sy.da,
                                                           sy.db, sy.st, sy.rhs)
        grid, n, dx = S.grid, S.grid.n, S.grid.dx
        ps, hs, q = S.p_scale, S.h_scale, S.tuning.krylov_band
        hc = CONTACT_FILM_M
        k = G.shape[0]
        m = n + k + 1
        ab = np.zeros((3 * q + 1, n))
        col = np.empty(n)
        rsb = np.empty(n + 1)
        kd.banded_jacobian(ap, ah, grid.kern, q, ps, hs, ab, col, rsb)
        ab *= b1[None, :]                                   # column j of the band storage is column j
        ab[2 * q] += rsb[:n] * tdiag * a1
        ab[2 * q + 1, :-1] += rsb[1:n] * tsub[1:] * a1[:-1]
        rs = np.empty(m)
        rs[:n] = rsb[:n]
        Kg = grid.dense[G] if k else np.zeros((0, n))        # k rows of K (k is a few)
        for r in range(k):
            g = G[r]
            rs[n + r] = 1.0 / max(abs(da[g]) / hc * ps * np.abs(Kg[r] * b1).max(), abs(db[g]),
                                  abs(da[g]) * hs / hc, 1e-300)
        rs[-1] = st.w / (dx * ps)
        # bordering in the scaled system: C (n x (k+1)) columns, D ((k+1) x n) rows, E corner
        C = np.zeros((n, k + 1))
        for r in range(k):
            g = G[r]
            C[g, r] = rs[g] * tdiag[g]
            if g + 1 < n:
                C[g + 1, r] = rs[g + 1] * tsub[g + 1]
        C[:, k] = col
        D = np.zeros((k + 1, n))
        E = np.zeros((k + 1, k + 1))
        for r in range(k):
            g = G[r]
            D[r] = rs[n + r] * da[g] / hc * ps * Kg[r] * b1
            E[r, r] = -rs[n + r] * db[g]
            E[r, k] = rs[n + r] * da[g] * hs / hc
        D[k] = rs[-1] * dx / st.w * ps * b1
        lu, piv, info = lapack.dgbtrf(ab, q, q, overwrite_ab=True)
        if info != 0:
            return None
        Y = np.empty((n, k + 1))
        for c in range(k + 1):
            Y[:, c], _ = lapack.dgbtrs(lu, q, q, C[:, c], piv)
        Sc = E - D @ Y
        try:
            Slu = sla.lu_factor(Sc, check_finite=False)
        except (ValueError, np.linalg.LinAlgError):
            return None
        if not np.all(np.isfinite(Slu[0])):
            return None
        S.n_factor += 1

        def psolve(r):
            y1, _ = lapack.dgbtrs(lu, q, q, r[:n], piv)
            s = sla.lu_solve(Slu, r[n:] - D @ y1, check_finite=False)
            return np.concatenate([y1 - Y @ s, s])

        op = fb_operator(S, sy)

        def mv(v):
            return op(v) * rs

        t = S.tuning
        d, its, ok = gmres(mv, psolve, rhs * rs, inexact_rtol(S, t.fb_krylov_rtol_max), t.krylov_max, t.krylov_restarts)
        S.n_gmres += its
        S.n_fft += its
        return (d, rs) if ok else None