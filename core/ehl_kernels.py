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
