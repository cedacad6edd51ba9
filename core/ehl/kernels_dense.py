"""Numba kernels of the dense linear solvers: bordered and banded Jacobians, the Fischer-Burmeister
dense step with cavitated runs eliminated, and the whole dense Newton iteration of small grids."""
from __future__ import annotations

import numpy as np

from .jit import kernel
from .kernels import expand_step, fb_bands, fb_fields, project_trial, reduce_system, reduced_rhs


@kernel()
def bordered_jacobian(ap, ah, kern, dx_over_w, p_scale, h_scale, out):
    """Row-scaled bordered Jacobian of the discrete Reynolds system, in one pass.

    out[i, j] = p_scale * (A_p[i, j] + sum_k A_h[i, k] K[k, j]) for j < n (A_p, A_h tridiagonal as
    (sub, diag, sup) rows, K[k, j] = kern[|k - j|]), out[i, n] = h_scale * sum_k A_h[i, k],
    out[n, j] = p_scale * dx / w, out[n, n] = 0; then every row is divided by its largest
    magnitude. Returns the row scales."""
    n = kern.shape[0]
    rs = np.empty(n + 1)
    for i in range(n):
        a0, a1, a2 = ah[0, i], ah[1, i], ah[2, i]
        big = 0.0
        for j in range(n):
            v = a1 * kern[abs(i - j)]
            if i > 0:
                v += a0 * kern[abs(i - 1 - j)]
            if i < n - 1:
                v += a2 * kern[abs(i + 1 - j)]
            out[i, j] = v
        out[i, i] += ap[1, i]
        if i > 0:
            out[i, i - 1] += ap[0, i]
        if i < n - 1:
            out[i, i + 1] += ap[2, i]
        for j in range(n):
            out[i, j] *= p_scale
            a = abs(out[i, j])
            if a > big:
                big = a
        out[i, n] = (a0 + a1 + a2) * h_scale
        if abs(out[i, n]) > big:
            big = abs(out[i, n])
        s = 1.0 / big if big > 0 else 1.0
        rs[i] = s
        for j in range(n + 1):
            out[i, j] *= s
    big = abs(dx_over_w * p_scale)
    s = 1.0 / big if big > 0 else 1.0
    for j in range(n):
        out[n, j] = dx_over_w * p_scale * s
    out[n, n] = 0.0
    rs[n] = s
    return rs


@kernel()
def banded_jacobian(ap, ah, kern, q, p_scale, h_scale, ab, col, rs):
    """The part |i - j| <= q of the scaled Reynolds Jacobian p_scale (A_p + A_h K), in LAPACK band
    storage for dgbtrf (ab[2q + i - j, j] = J[i, j], kl = ku = q), its h0 column h_scale A_h 1
    (`col`), and the row scales rs (1 / largest magnitude of the band row and the column entry),
    applied to ab and col. The preconditioner of the Krylov Newton step: the log kernel's near field
    carries the stiff part of the elastic coupling; the far field is left to GMRES."""
    n = kern.shape[0]
    for i in range(n):
        a0, a1, a2 = ah[0, i], ah[1, i], ah[2, i]
        lo = max(0, i - q)
        hi = min(n - 1, i + q)
        big = 0.0
        for j in range(lo, hi + 1):
            v = a1 * kern[abs(i - j)]
            if i > 0:
                v += a0 * kern[abs(i - 1 - j)]
            if i < n - 1:
                v += a2 * kern[abs(i + 1 - j)]
            if j == i:
                v += ap[1, i]
            elif j == i - 1:
                v += ap[0, i]
            elif j == i + 1:
                v += ap[2, i]
            v *= p_scale
            ab[2 * q + i - j, j] = v
            if abs(v) > big:
                big = abs(v)
        c = (a0 + a1 + a2) * h_scale
        if abs(c) > big:
            big = abs(c)
        s = 1.0 / big if big > 0 else 1.0
        rs[i] = s
        for j in range(lo, hi + 1):
            ab[2 * q + i - j, j] *= s
        col[i] = c * s


@kernel()
def fb_jacobian(ap, ah, kern, tsub, tdiag, a1, b1, G, da, db, col_of, dx_over_w, p_scale, h_scale, gap_scale,
                out, sdiag, ssub):
    """Row-scaled Jacobian of the Fischer-Burmeister Newton step (fischer_burmeister.fb_step) in the
    unknowns (t, dtheta of the gap-branch nodes G, dh0 / h_s), m = n + k + 1:
      Reynolds rows: p_s (A_p + A_h K) D_b1 + A_theta D_a1 (t), A_theta columns of G, h_s A_h 1;
      phi rows of G: (da / gap_scale) p_s K[G] D_b1, -db, da h_s / gap_scale;
      load row: p_s dx / w b1.
    col_of[j] is the column of t_j in out (m x m_r), or -1 for a node whose column has no dense part
    (b1 = 0: cavitated at p = 0): its two entries, A_theta a1 at rows j and j + 1, go to sdiag[j] and
    ssub[j] (scaled with their rows). Returns the row scales (1 / largest magnitude of each row)."""
    n = kern.shape[0]
    k = G.shape[0]
    m = n + k + 1
    mr = out.shape[1]
    nd = mr - k - 1
    rs = np.empty(m)
    for i in range(n):
        sdiag[i] = 0.0
        ssub[i] = 0.0
    keep = np.empty(nd, dtype=np.int64)
    for j in range(n):
        if col_of[j] >= 0:
            keep[col_of[j]] = j
    bk = np.empty(nd)
    for c in range(nd):
        bk[c] = p_scale * b1[keep[c]]
    # rows i - 1, i, i + 1 of K[:, keep], each gathered once (rolling buffers), then combined
    # contiguously: A_h K is tridiagonal in rows of K. Each Reynolds row is completed, scaled by its
    # largest magnitude and written in one pass (the matrix is a few MB: passes over it cost)
    rows = np.empty((3, nd))
    for c in range(nd):
        rows[0, c] = kern[keep[c]]                                  # row 0
        rows[1, c] = kern[abs(1 - keep[c])] if n > 1 else 0.0       # row 1
        rows[2, c] = 0.0                                            # row -1 (a0 = 0 there)
    for i in range(n):
        a0 = ah[0, i] if i > 0 else 0.0
        a1_ = ah[1, i]
        a2 = ah[2, i] if i < n - 1 else 0.0
        lo, mid, hi = (i + 2) % 3, i % 3, (i + 1) % 3      # buffers of rows i - 1, i, i + 1
        if i > 0:
            # the buffer of row i - 2 becomes row i + 1
            nxt = min(i + 1, n - 1)
            for c in range(nd):
                rows[hi, c] = kern[abs(nxt - keep[c])]
        for c in range(nd):
            out[i, c] = (a0 * rows[lo, c] + a1_ * rows[mid, c] + a2 * rows[hi, c]) * bk[c]
        for c in range(nd, mr):
            out[i, c] = 0.0
        for o in range(3):
            j = i - 1 + o
            if 0 <= j < n and col_of[j] >= 0:
                out[i, col_of[j]] += p_scale * ap[o, i] * b1[j]
        if col_of[i] >= 0:
            out[i, col_of[i]] += tdiag[i] * a1[i]
        else:
            sdiag[i] = tdiag[i] * a1[i]
        if i > 0:
            if col_of[i - 1] >= 0:
                out[i, col_of[i - 1]] += tsub[i] * a1[i - 1]
            else:
                ssub[i - 1] = tsub[i] * a1[i - 1]
        out[i, mr - 1] = (ah[0, i] + ah[1, i] + ah[2, i]) * h_scale
        # the theta columns of the gap-branch nodes G (sorted): rows g and g + 1
        for r in range(k):
            g = G[r]
            if g == i:
                out[i, nd + r] = tdiag[g]
            elif g + 1 == i:
                out[i, nd + r] = tsub[i]
        big = abs(sdiag[i])
        if i > 0:
            big = max(big, abs(ssub[i - 1]))
        sc = _scale_row(out, i, mr, big)
        rs[i] = sc
        sdiag[i] *= sc
        if i > 0:
            ssub[i - 1] *= sc
    for i in range(n, m):
        for c in range(mr):
            out[i, c] = 0.0
    for r in range(k):
        g = G[r]
        c0 = da[g] / gap_scale * p_scale
        for j in range(n):
            if col_of[j] >= 0:
                out[n + r, col_of[j]] = c0 * kern[abs(g - j)] * b1[j]
        out[n + r, nd + r] = -db[g]
        out[n + r, mr - 1] = da[g] * h_scale / gap_scale
    for j in range(n):
        if col_of[j] >= 0:
            out[m - 1, col_of[j]] = dx_over_w * p_scale * b1[j]
    for i in range(n, m):
        rs[i] = _scale_row(out, i, mr, 0.0)
    return rs


@kernel(inline="always")
def _scale_row(out, i, mr, big):
    """Divide row i of out by its largest magnitude (at least `big`); return the scale."""
    for c in range(mr):
        a = abs(out[i, c])
        if a > big:
            big = a
    sc = 1.0 / big if big > 0 else 1.0
    for c in range(mr):
        out[i, c] *= sc
    return sc


@kernel()
def eliminate_runs(J, b, S, sdiag, ssub):
    """In place, for linear_dense.DenseLU.fb_assemble: rows S of [J | b] become those of L^-1 [J_S | b_S]
    (L lower bidiagonal: sdiag on the diagonal, ssub between consecutive nodes of S), and the row
    after each run of S loses its ssub entry by substituting the run's last t."""
    ns = S.shape[0]
    mr = J.shape[1]
    n = sdiag.shape[0]
    for q in range(ns):
        i = S[q]
        if q > 0 and S[q - 1] == i - 1:
            c = ssub[i - 1]
            for j in range(mr):
                J[i, j] -= c * J[i - 1, j]
            b[i] -= c * b[i - 1]
        d = sdiag[i]
        for j in range(mr):
            J[i, j] /= d
        b[i] /= d
        if (q == ns - 1 or S[q + 1] != i + 1) and i + 1 < n:
            c = ssub[i]
            for j in range(mr):
                J[i + 1, j] -= c * J[i, j]
            b[i + 1] -= c * b[i]


@kernel()
def _fb_film(K, p, h0, parabola, rough):
    """Film (Eq. 6) on a small grid: h0 + x^2 / 2R + K p - (S1 + S2), K the dense influence matrix."""
    return h0 + parabola + np.dot(K, p) - rough


@kernel()
def _fb_dense_step(p, resid, da, db, gap, bands, K, kern, dx, w, p_scale, h_scale, gap_h, eliminate_b1):
    """One Newton step (dp, dtheta, dh0 / h_s, merit row scales) of the Fischer-Burmeister system by
    dense LU: fischer_burmeister.fb_step and the dense solve in one kernel (the pressure-branch nodes' phi rows
    eliminated, the nodes cavitated at p = 0 eliminated by their bidiagonal runs, the rest by LU)."""
    ap, ah, tsub, tdiag = bands
    n = p.shape[0]
    G, _, a1, b1, a_part, t_part = reduce_system(resid, da, db, gap)
    k = G.shape[0]
    m = n + k + 1
    dp_part = p_scale * a_part
    Kdp = np.dot(K, dp_part)
    rhs = reduced_rhs(resid, ap, ah, tsub, tdiag, dp_part, Kdp, t_part, G, da, gap_h, dx / w)
    # the nodes cavitated at p = 0: their columns have no dense part (see _fb_dense)
    drop = np.zeros(n, dtype=np.bool_)
    for i in range(1, n - 1):
        drop[i] = b1[i] <= eliminate_b1 and a1[i] > 0.5 and tdiag[i] != 0.0
    S = np.nonzero(drop)[0]
    keep = np.nonzero(~drop)[0]
    ns, nk = S.shape[0], keep.shape[0]
    col_of = np.full(n, -1, dtype=np.int64)
    col_of[keep] = np.arange(nk)
    mr = nk + k + 1
    J = np.empty((m, mr))
    sdiag, ssub = np.empty(n), np.empty(n)
    rs = fb_jacobian(ap, ah, kern, tsub, tdiag, a1, b1, G, da, db, col_of, dx / w, p_scale, h_scale, gap_h,
                     J, sdiag, ssub)
    b = rhs * rs
    eliminate_runs(J, b, S, sdiag, ssub)
    A = np.empty((mr, mr))
    bb = np.empty(mr)
    for c in range(nk):
        A[c] = J[keep[c]]
        bb[c] = b[keep[c]]
    for c in range(nk, mr):
        A[c] = J[n + c - nk]
        bb[c] = b[n + c - nk]
    x = np.linalg.solve(A, bb)
    d = np.empty(m)
    for c in range(nk):
        d[keep[c]] = x[c]
    for c in range(nk, mr):
        d[n + c - nk] = x[c]
    for q in range(ns):
        i = S[q]
        d[i] = b[i] - np.dot(J[i], x)
    dp, dth, merit_scale = expand_step(d, a1, b1, a_part, t_part, G, p_scale, rs)
    return dp, dth, d[m - 1] * h_scale, merit_scale


@kernel(nogil=True)   # a whole time step: the ROS node's heartbeat thread runs meanwhile
def fb_newton_dense(p, h0, theta, K, kern, parabola, rough, m_old, inv_dt, ur, us, dx, w, p_scale, h_scale,
                    max_iter, h_c, gap_scale, open_width, eliminate_b1, max_step, tol_dp, tol_load,
                    line_search, nonmonotone, eta0, ln_term, z, p0, rho0, tau0, project_contact_fill,
                    project_fill_bound):
    """fischer_burmeister.fb_newton on a small grid (dense deflection, dense LU), the whole Newton
    iteration in one kernel: on the reduced grids (N ~ 128) the Python loop's calls, not the
    arithmetic, were ~90 % of a step (measured: 1.1 ms a Newton iteration at N = 128). The same
    iteration: capped steps, a backtracking line search with the nonmonotone acceptance against the
    largest of the last `nonmonotone` merits, the contact nodes' fill fractions projected
    (during the first project_contact_fill iterations) and, with project_fill_bound, the other nodes'
    at theta <= 1, convergence on max|dp| / p_H, the step and the load.
    Returns (converged, p, theta, h0, iterations, last max step, load error, field evaluations);
    p and theta unclipped (the caller clips the round-off as _fb_newton does)."""
    n = p.shape[0]
    gap_h = gap_scale * h_c
    pmax = p.max()
    cap = max_step * max(1.0, pmax / p_scale)
    h = _fb_film(K, p, h0, parabola, rough)
    mo = m_old if inv_dt != 0.0 else h
    (rho, drho, eta, dln, etas, f, fh, fp, contact, mm, op, dop, resid, da, db, gap) = fb_fields(
        p, h, theta, mo, inv_dt, ur, us, dx, w, p_scale, h_c, gap_scale, open_width, eta0, ln_term, z, p0, rho0, tau0)
    n_sys = 1
    mx = np.inf
    merits = np.zeros(max_iter)
    for it in range(max_iter):
        bands = fb_bands(p, h, f, fh, fp, rho, drho, mm, theta, op, dop, ur, inv_dt, dx, h_c)
        dp, dth, dh0, rsm = _fb_dense_step(p, resid, da, db, gap, bands, K, kern, dx, w, p_scale, h_scale,
                                           gap_h, eliminate_b1)
        mx = max(np.abs(dp).max() / p_scale, np.abs(dth).max())
        lam = 1.0 if mx < cap else cap / mx
        gap0 = gap.copy()
        merits[it] = np.sqrt(np.sum((resid * rsm) ** 2))
        mref = merits[max(0, it - nonmonotone + 1):it + 1].max()
        for trial in range(line_search):
            if trial:
                lam *= 0.5
            pt, tt, ht = p + lam * dp, theta + lam * dth, h0 + lam * dh0
            project_trial(tt, theta, dth, gap0, it, project_contact_fill, project_fill_bound)
            h = _fb_film(K, pt, ht, parabola, rough)
            mo = m_old if inv_dt != 0.0 else h
            (rho, drho, eta, dln, etas, f, fh, fp, contact, mm, op, dop, resid, da, db, gap) = fb_fields(
                pt, h, tt, mo, inv_dt, ur, us, dx, w, p_scale, h_c, gap_scale, open_width, eta0, ln_term, z, p0,
                rho0, tau0)
            n_sys += 1
            if np.sqrt(np.sum((resid * rsm) ** 2)) <= (1.0 - 1e-4 * lam) * mref or mx * lam < tol_dp:
                break
        p, theta, h0 = pt, tt, ht
        eload = abs(resid[2 * n])
        if mx * lam < tol_dp and mx < 10.0 * tol_dp and eload < tol_load:
            return True, p, theta, h0, it + 1, mx, eload, n_sys
    return False, p, theta, h0, max_iter, mx, abs(resid[2 * n]), n_sys
