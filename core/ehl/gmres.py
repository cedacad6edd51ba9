"""Restarted GMRES and the matrix-free Newton operators it is applied to (deflection by FFT)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from . import kernels as kern
from .fields import CONTACT_FILM_M, Step, theta_apply


def gmres(mv, psolve, b, rtol, maxit, restarts):
    """Right-preconditioned restarted GMRES (classical Gram-Schmidt twice, Givens rotations): solves
    A x = b with A = mv, preconditioner inverse psolve, to |b - A x| <= rtol |b| (the true residual,
    checked at each restart). Returns (x, iterations, converged)."""
    nb = np.linalg.norm(b)
    x = np.zeros_like(b)
    if nb == 0.0:
        return x, 0, True
    total = 0
    r = b
    for _ in range(restarts):
        beta = np.linalg.norm(r)
        if beta <= rtol * nb:
            return x, total, True
        V = np.empty((maxit + 1, b.shape[0]))
        Z = np.empty((maxit, b.shape[0]))
        H = np.zeros((maxit + 1, maxit))
        cs, sn = np.zeros(maxit), np.zeros(maxit)
        gg = np.zeros(maxit + 1)
        gg[0] = beta
        V[0] = r / beta
        k_used = 0
        for k in range(maxit):
            Z[k] = psolve(V[k])
            w = mv(Z[k])
            h = V[: k + 1] @ w
            w = w - h @ V[: k + 1]
            h2 = V[: k + 1] @ w
            w = w - h2 @ V[: k + 1]
            h = h + h2
            hn = np.linalg.norm(w)
            col = np.concatenate([h, [hn]])
            for i in range(k):
                a, c = col[i], col[i + 1]
                col[i], col[i + 1] = cs[i] * a + sn[i] * c, -sn[i] * a + cs[i] * c
            den = math.hypot(col[k], col[k + 1])
            cs[k], sn[k] = (col[k] / den, col[k + 1] / den) if den > 0 else (1.0, 0.0)
            col[k], col[k + 1] = den, 0.0
            gg[k + 1] = -sn[k] * gg[k]
            gg[k] = cs[k] * gg[k]
            H[: k + 2, k] = col
            k_used = k + 1
            total += 1
            if abs(gg[k + 1]) <= 0.5 * rtol * nb or hn == 0.0:
                break
            V[k + 1] = w / hn
        y = sla.solve_triangular(H[:k_used, :k_used], gg[:k_used], check_finite=False)
        x = x + y @ Z[:k_used]
        r = b - mv(x)
        total += 1
    ok = np.linalg.norm(r) <= rtol * nb and bool(np.all(np.isfinite(x)))
    return x, total, ok


@dataclass(frozen=True)
class FBSystem:
    """The reduced Newton system of one Fischer-Burmeister iterate (fischer_burmeister.fb_step): the
    bands of the Reynolds rows in p (ap) and h (ah) and in the fill fractions (tsub, tdiag), the
    eliminated pressure-branch phi rows' coefficients (a1, b1), the gap-branch nodes G with their phi
    derivatives (da, db), the step's inputs and the right-hand side."""
    ap: np.ndarray
    ah: np.ndarray
    tsub: np.ndarray
    tdiag: np.ndarray
    a1: np.ndarray
    b1: np.ndarray
    G: np.ndarray
    da: np.ndarray
    db: np.ndarray
    st: Step
    rhs: np.ndarray


def fb_operator(S, sy: FBSystem):
    """The matrix of the reduced Fischer-Burmeister Newton system as a product (unscaled rows;
    deflection by FFT)."""
    ap, ah, tsub, tdiag, a1, b1, G, da, db, st = sy.ap, sy.ah, sy.tsub, sy.tdiag, sy.a1, sy.b1, sy.G, sy.da, sy.db, sy.st
    grid, n, dx = S.grid, S.grid.n, S.grid.dx
    ps, hs, hc = S.p_scale, S.h_scale, CONTACT_FILM_M
    k = G.shape[0]
    m = n + k + 1

    def mv(v):
        t, w, z = v[:n], v[n:n + k], v[-1]
        dp = ps * b1 * t
        dth = a1 * t
        if k:
            dth[G] = w
        Kdp = grid.deflect(dp)
        y = np.empty(m)
        y[:n] = kern.band_apply(ap, dp) + kern.band_apply(ah, Kdp + z * hs) + theta_apply(tsub, tdiag, dth)
        if k:
            y[n:n + k] = da[G] / hc * (Kdp[G] + z * hs) - db[G] * w
        y[-1] = dx / st.w * dp.sum()
        return y
    return mv


def inexact_rtol(S, ceiling: float) -> float:
    """Inexact Newton: a loose linear solve while the Newton steps are large (up to `ceiling`), tight
    near convergence."""
    return min(ceiling, max(S.tuning.krylov_rtol, 1e-2 * S.last_step))
