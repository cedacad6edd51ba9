"""Numba kernels of the EHL solver (few and flat, cache=True)."""
from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def carried_mass(m, mfloor, cav):
    """Mass per area (rho h) carried by the flow, node by node in the rolling direction.

    Outside cavitation it is the full film m_i. Through a cavitated stretch (Reynolds / Swift-Stieber
    condition, p = 0) the film is partial: the flow carries what left the last full-film node, and
    the film refills where the gap becomes smaller than that: carry_i = min(carry_(i-1), m_i).
    The carried mass never falls below mfloor (rho h_c, the film at asperity contact): a node with an
    interpenetrating gap (h < h_c, only during the iterations) passes on the contact film."""
    n = m.shape[0]
    out = np.empty(n)
    out[0] = max(m[0], mfloor[0])
    for i in range(1, n):
        if cav[i]:
            out[i] = max(min(out[i - 1], m[i]), mfloor[i])
        else:
            out[i] = max(m[i], mfloor[i])
    return out


@nb.njit(cache=True)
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


@nb.njit(cache=True)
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


@nb.njit(cache=True)
def band_apply(a, x):
    """y = T x for a tridiagonal T given as (sub, diag, sup) rows."""
    n = x.shape[0]
    y = np.empty(n)
    for i in range(n):
        v = a[1, i] * x[i]
        if i > 0:
            v += a[0, i] * x[i - 1]
        if i < n - 1:
            v += a[2, i] * x[i + 1]
        y[i] = v
    return y



@nb.njit(cache=True)
def fb_jacobian(ap, ah, kern, tsub, tdiag, a1, b1, G, da, db, col_of, dx_over_w, p_scale, h_scale, gap_scale,
                out, sdiag, ssub):
    """Row-scaled Jacobian of the Fischer-Burmeister Newton step (core.ehl._Solver._fb_step) in the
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
    for i in range(m):
        for j in range(mr):
            out[i, j] = 0.0
    for i in range(n):
        sdiag[i] = 0.0
        ssub[i] = 0.0
    keep = np.empty(nd, dtype=np.int64)
    for j in range(n):
        if col_of[j] >= 0:
            keep[col_of[j]] = j
    for i in range(n):
        a0 = ah[0, i] if i > 0 else 0.0
        a1_ = ah[1, i]
        a2 = ah[2, i] if i < n - 1 else 0.0
        im, ip = max(i - 1, 0), min(i + 1, n - 1)
        for c in range(nd):
            j = keep[c]
            v = a0 * kern[abs(im - j)] + a1_ * kern[abs(i - j)] + a2 * kern[abs(ip - j)]
            out[i, c] = p_scale * v * b1[j]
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
    for r in range(k):
        g = G[r]
        out[g, nd + r] = tdiag[g]
        if g + 1 < n:
            out[g + 1, nd + r] = tsub[g + 1]
        c = da[g] / gap_scale * p_scale
        for j in range(n):
            if col_of[j] >= 0:
                out[n + r, col_of[j]] = c * kern[abs(g - j)] * b1[j]
        out[n + r, nd + r] = -db[g]
        out[n + r, mr - 1] = da[g] * h_scale / gap_scale
    for j in range(n):
        if col_of[j] >= 0:
            out[m - 1, col_of[j]] = dx_over_w * p_scale * b1[j]
    for i in range(m):
        big = 0.0
        for j in range(mr):
            a = abs(out[i, j])
            if a > big:
                big = a
        if i < n:
            big = max(big, abs(sdiag[i]))
            if i > 0:
                big = max(big, abs(ssub[i - 1]))
        s = 1.0 / big if big > 0 else 1.0
        rs[i] = s
        for j in range(mr):
            out[i, j] *= s
        if i < n:
            sdiag[i] *= s
            if i > 0:
                ssub[i - 1] *= s
    return rs


@nb.njit(cache=True)
def eliminate_runs(J, b, S, sdiag, ssub):
    """In place, for core.ehl._Solver._fb_dense: rows S of [J | b] become those of L^-1 [J_S | b_S]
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
