"""The linear algebra of the distributive Newton-Krylov step (distributive.py): the deflection by FFT
(rocket-fft's numba-callable pocketfft), band LU with partial pivoting, the reduced system's
matrix-free operator, the distributive band preconditioner with its exact border, and GMRES."""
from __future__ import annotations

import numba as nb
import numpy as np
import rocket_fft  # noqa: F401  (registers numpy.fft / scipy.fft for numba)

from .jit import kernel


def workspace(n: int, maxit: int, band_q: int):
    """(V, Z, H, AB, ipiv, top, KZ): the step kernel's arrays for a grid of n nodes (m <= 2 n + 1
    unknowns), allocated once a solver instead of once a Newton step. KZ[j]: the deflection part
    of the operator applied to Z[j] (gmres)."""
    kl = 2 * band_q + 1
    return (np.empty((maxit + 1, 2 * n + 1)), np.empty((maxit, 2 * n + 1)), np.zeros((maxit + 1, maxit)),
            np.empty((2 * n, 3 * kl + 1)), np.empty(2 * n, np.int64), np.empty(2 * n, np.int64),
            np.empty((maxit, n)))


def kernel_spectrum(kern: np.ndarray, nfft: int) -> np.ndarray:
    """The real spectrum of K's circulant embedding of length nfft >= 2 n - 1 (K symmetric: real)."""
    n = kern.shape[0]
    circ = np.zeros(nfft)
    circ[:n] = kern
    circ[nfft - n + 1:] = kern[:0:-1]
    return np.ascontiguousarray(np.fft.rfft(circ).real)


# Reductions in eight partial sums. numba keeps floating-point additions in program order, so a
# plain `s += a[l] * b[l]` loop is one chain of dependent additions (about 4 cycles each) and keeps
# the loop around it from vectorising; eight chains run side by side. The sums differ from the
# sequential ones by round-off only; the step kernel gained 1.08x (docs/performance.md). Inlined:
# as calls they kept only a third of the gain.

@kernel(inline="always")
def dot(a, b, m):
    """sum of a[l] b[l] over l < m."""
    s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = 0.0
    m8 = m - m % 8
    for l in range(0, m8, 8):
        s0 += a[l] * b[l]
        s1 += a[l + 1] * b[l + 1]
        s2 += a[l + 2] * b[l + 2]
        s3 += a[l + 3] * b[l + 3]
        s4 += a[l + 4] * b[l + 4]
        s5 += a[l + 5] * b[l + 5]
        s6 += a[l + 6] * b[l + 6]
        s7 += a[l + 7] * b[l + 7]
    for l in range(m8, m):
        s0 += a[l] * b[l]
    return ((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7))


@kernel(inline="always")
def total(a):
    """sum of a."""
    m = a.shape[0]
    s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = 0.0
    m8 = m - m % 8
    for l in range(0, m8, 8):
        s0 += a[l]
        s1 += a[l + 1]
        s2 += a[l + 2]
        s3 += a[l + 3]
        s4 += a[l + 4]
        s5 += a[l + 5]
        s6 += a[l + 6]
        s7 += a[l + 7]
    for l in range(m8, m):
        s0 += a[l]
    return ((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7))


@kernel(inline="always")
def scaled_norm(r, s):
    """|r * s| (Euclidean) without a temporary array."""
    m = r.shape[0]
    s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = 0.0
    m8 = m - m % 8
    for l in range(0, m8, 8):
        t0, t1, t2, t3 = r[l] * s[l], r[l + 1] * s[l + 1], r[l + 2] * s[l + 2], r[l + 3] * s[l + 3]
        t4, t5, t6, t7 = r[l + 4] * s[l + 4], r[l + 5] * s[l + 5], r[l + 6] * s[l + 6], r[l + 7] * s[l + 7]
        s0 += t0 * t0
        s1 += t1 * t1
        s2 += t2 * t2
        s3 += t3 * t3
        s4 += t4 * t4
        s5 += t5 * t5
        s6 += t6 * t6
        s7 += t7 * t7
    for l in range(m8, m):
        t0 = r[l] * s[l]
        s0 += t0 * t0
    return np.sqrt(((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7)))


@kernel()
def deflect(p, kf, nfft, out):
    """out = K p (Toeplitz) by the circulant convolution of length nfft with spectrum kf."""
    n = p.shape[0]
    x = np.zeros(nfft)
    x[:n] = p
    X = np.fft.rfft(x)
    for i in range(X.shape[0]):
        X[i] *= kf[i]
    y = np.fft.irfft(X, nfft)
    for i in range(n):
        out[i] = y[i]


@kernel()
def deflect_sparse(x, kern, kf, nfft, out, max_direct):
    """out = K x: from x's nonzero columns where it has at most max_direct of them (exact, and a few
    columns cost less than the FFT), else by deflect. Returns whether the FFT ran."""
    n = x.shape[0]
    count = 0
    for i in range(n):
        count += x[i] != 0.0
    if count > max_direct:
        deflect(x, kf, nfft, out)
        return True
    out[:] = 0.0
    for j in range(n):
        xj = x[j]
        if xj != 0.0:
            for i in range(j):
                out[i] += kern[j - i] * xj
            for i in range(j, n):
                out[i] += kern[i - j] * xj
    return False


@kernel()
def film(p, h0, parabola, rough, kf, nfft, Kp, h):
    """Film (Eq. 6): h = h0 + x^2 / 2R + K p - (S1 + S2); Kp gets K p."""
    deflect(p, kf, nfft, Kp)
    for i in range(p.shape[0]):
        h[i] = h0 + parabola[i] + Kp[i] - rough[i]


# ---------------------------------------------------------------------------------------------
# banded LU with threshold pivoting; row c of AB holds column c of the band: AB[c, kl + ku + i - c] = A[i, c]

@kernel()
def band_factor(AB, m, kl, ku, ipiv, top, tau):
    """In place LU with threshold partial pivoting: rows are exchanged only where the diagonal is
    below tau x the column's largest entry below it (tau = 1: partial pivoting, dgbtf2). U's diagonal
    is stored as its reciprocal; top[c] is the first row of U's column c (c - ku unless a row exchange
    at a column j <= c brought row j's entries of columns j .. ju into U: then j; eliminations fill
    only below it), so that the solve skips the zeros above. Returns U's upper bandwidth, ku while no
    row was exchanged, up to kl + ku after an exchange; -1 if singular.
    The inner loops run over contiguous row slices of AB: indexed as AB[c, o + r] they paid numba's
    negative-index checks per entry and did not vectorise (2.2x slower, the same factors bit for bit).
    A column's multipliers end at its last nonzero entry (the distributive band is half empty away
    from gap nodes: node distance Q in a band of 2 Q + 1 places); at kl = 9 a full column's nine stay
    in scalars and U's columns are updated through flat unsigned offsets (1.24x on captured factors
    at N 1024, the same factors)."""
    kv = ku + kl
    rowlen = AB.shape[1]
    flat = AB.reshape(AB.shape[0] * rowlen)
    for c in range(m):
        top[c] = c - ku if c > ku else 0
    ju = 0
    reach = ku
    for j in range(m):
        km = min(kl, m - 1 - j)
        colj = AB[j]
        jp = 0
        big = 0.0
        for r in range(1, km + 1):
            a = abs(colj[kv + r])
            if a > big:
                big, jp = a, r
        if abs(colj[kv]) >= tau * big:
            jp = 0
        ipiv[j] = j + jp
        if colj[kv + jp] == 0.0:
            return -1
        ju = max(ju, min(j + ku + jp, m - 1))
        if jp != 0:
            reach = max(reach, ku + jp)
            for c in range(j, ju + 1):
                if j < top[c]:
                    top[c] = j
                cc = AB[c]
                o = kv + j - c
                t = cc[o]
                cc[o] = cc[o + jp]
                cc[o + jp] = t
        piv = colj[kv]
        lj = colj[kv + 1:kv + 1 + km]
        kj = km
        while kj > 0 and lj[kj - 1] == 0.0:
            kj -= 1
        for r in range(kj):
            lj[r] /= piv
        colj[kv] = 1.0 / piv          # no later column reads it; the solve multiplies
        if kj == 0:
            continue
        # row j of column c sits at flat c * rowlen + kv + j - c
        if kj == 9:
            l0, l1, l2, l3, l4, l5, l6, l7, l8 = lj[0], lj[1], lj[2], lj[3], lj[4], lj[5], lj[6], lj[7], lj[8]
            for c in range(j + 1, ju + 1):
                b = nb.uint64(c * (rowlen - 1) + kv + j)
                u = flat[b]
                if u != 0.0:
                    flat[b + nb.uint64(1)] -= l0 * u
                    flat[b + nb.uint64(2)] -= l1 * u
                    flat[b + nb.uint64(3)] -= l2 * u
                    flat[b + nb.uint64(4)] -= l3 * u
                    flat[b + nb.uint64(5)] -= l4 * u
                    flat[b + nb.uint64(6)] -= l5 * u
                    flat[b + nb.uint64(7)] -= l6 * u
                    flat[b + nb.uint64(8)] -= l7 * u
                    flat[b + nb.uint64(9)] -= l8 * u
        else:
            for c in range(j + 1, ju + 1):
                b = nb.uint64(c * (rowlen - 1) + kv + j)
                u = flat[b]
                if u != 0.0:
                    for r in range(kj):
                        flat[b + nb.uint64(r + 1)] -= lj[r] * u
    return reach


@kernel()
def band_solve(AB, m, kl, ku, ipiv, top, b):
    """b := A^-1 b with band_factor's factors, each column of U from its top row. No division and no
    test on the back substitution's chain of dependent entries (a division there and a zero test a
    column made the solve 1.4x slower). For kl = ku = 9 (the distributive preconditioner, half-width
    4) the next nine entries of each substitution's chain stay in scalars (registers): each column
    then waits on one multiply-subtract instead of a store and a reload (1.5-1.6x on captured factors
    at N 1024, bit for bit); row exchanges (10-115 a factor there) and U's fill above its band go
    through memory, off the chain."""
    kv = ku + kl
    if kl != 9 or ku != 9 or m < 20:
        _forward_columns(AB, m, kl, kv, ipiv, b, 0)
        _backward_columns(AB, kv, top, b, m - 1)
        return
    kv = 18                          # a constant for the unrolled offsets below
    # forward: L (unit diagonal), multipliers AB[j, kv + 1 : kv + 10]; b[j + 1 .. j + 9] in w0 .. w8
    bj = b[0]
    w0, w1, w2, w3, w4, w5, w6, w7, w8 = b[1], b[2], b[3], b[4], b[5], b[6], b[7], b[8], b[9]
    for j in range(m - 10):
        l = ipiv[j]
        if l != j:
            b[j] = bj
            b[j + 1], b[j + 2], b[j + 3], b[j + 4], b[j + 5] = w0, w1, w2, w3, w4
            b[j + 6], b[j + 7], b[j + 8], b[j + 9] = w5, w6, w7, w8
            t = b[l]
            b[l] = b[j]
            b[j] = t
            bj = b[j]
            w0, w1, w2, w3, w4 = b[j + 1], b[j + 2], b[j + 3], b[j + 4], b[j + 5]
            w5, w6, w7, w8 = b[j + 6], b[j + 7], b[j + 8], b[j + 9]
        c = AB[j]
        b[j] = bj
        bn = w0 - c[kv + 1] * bj
        w0 = w1 - c[kv + 2] * bj
        w1 = w2 - c[kv + 3] * bj
        w2 = w3 - c[kv + 4] * bj
        w3 = w4 - c[kv + 5] * bj
        w4 = w5 - c[kv + 6] * bj
        w5 = w6 - c[kv + 7] * bj
        w6 = w7 - c[kv + 8] * bj
        w7 = w8 - c[kv + 9] * bj
        w8 = b[j + 10]
        bj = bn
    j0 = m - 10
    b[j0] = bj
    b[j0 + 1], b[j0 + 2], b[j0 + 3], b[j0 + 4], b[j0 + 5] = w0, w1, w2, w3, w4
    b[j0 + 6], b[j0 + 7], b[j0 + 8], b[j0 + 9] = w5, w6, w7, w8
    _forward_columns(AB, m, 9, kv, ipiv, b, j0)
    # backward: U's reciprocal diagonal AB[j, kv], its column above it AB[j, kv - (j - i)] for rows
    # i >= top[j]; b[j - 9 .. j - 1] in v0 .. v8, the fill rows below j - 9 in memory
    bc = b[m - 1]
    v0, v1, v2, v3, v4 = b[m - 10], b[m - 9], b[m - 8], b[m - 7], b[m - 6]
    v5, v6, v7, v8 = b[m - 5], b[m - 4], b[m - 3], b[m - 2]
    for j in range(m - 1, 9, -1):
        u = AB[j]
        bj = bc * u[kv]
        b[j] = bj
        for i in range(top[j], j - 9):
            b[i] -= u[kv - j + i] * bj
        bc = v8 - u[kv - 1] * bj
        v8 = v7 - u[kv - 2] * bj
        v7 = v6 - u[kv - 3] * bj
        v6 = v5 - u[kv - 4] * bj
        v5 = v4 - u[kv - 5] * bj
        v4 = v3 - u[kv - 6] * bj
        v3 = v2 - u[kv - 7] * bj
        v2 = v1 - u[kv - 8] * bj
        v1 = v0 - u[kv - 9] * bj
        v0 = b[j - 10]                 # j >= 10 in this loop
    b[9] = bc
    b[0], b[1], b[2], b[3], b[4] = v0, v1, v2, v3, v4
    b[5], b[6], b[7], b[8] = v5, v6, v7, v8
    _backward_columns(AB, kv, top, b, 9)


@kernel()
def _forward_columns(AB, m, kl, kv, ipiv, b, j0):
    """The forward substitution (unit L, row exchanges) from column j0 on, over contiguous slices."""
    for j in range(j0, m):
        km = min(kl, m - 1 - j)
        l = ipiv[j]
        if l != j:
            t = b[l]
            b[l] = b[j]
            b[j] = t
        bj = b[j]
        lj = AB[j, kv + 1:kv + 1 + km]
        seg = b[j + 1:j + 1 + km]
        for r in range(km):
            seg[r] -= lj[r] * bj


@kernel()
def _backward_columns(AB, kv, top, b, j1):
    """The back substitution from column j1 down to 0, each column of U from its top row."""
    for j in range(j1, -1, -1):
        bj = b[j] * AB[j, kv]
        b[j] = bj
        i0 = top[j]
        cnt = j - i0
        uj = AB[j, kv - cnt:kv]
        seg = b[i0:j]
        for r in range(cnt):
            seg[r] -= uj[r] * bj


# ---------------------------------------------------------------------------------------------
# the Newton system of one iterate (unknowns t (n), w (the k gap-branch nodes G), z = dh0 / h_s)

@kernel()
def jacobian_apply(v, G, ap, ah, tsub, tdiag, a1, b1, da, db, ps, hs, hc, dxw, kf, nfft, rs, y, Kdp):
    """y = rs * (J v), J the reduced Newton matrix (gmres.fb_operator), K by FFT; Kdp gets the
    deflection K dp of the pressure part dp = p_H b1 v[:n] (gmres sums them into the step's)."""
    n = ap.shape[1]
    k = G.shape[0]
    zh = v[n + k] * hs
    dp = np.empty(n)
    for i in range(n):
        dp[i] = ps * b1[i] * v[i]
    deflect(dp, kf, nfft, Kdp)
    sdp = total(dp)
    # the interior rows without the end tests, so that the loop vectorises; the end rows after
    for i in range(1, n - 1):
        acc = ap[1, i] * dp[i] + ah[1, i] * (Kdp[i] + zh) + tdiag[i] * a1[i] * v[i]
        acc += ap[0, i] * dp[i - 1] + ah[0, i] * (Kdp[i - 1] + zh) + tsub[i] * a1[i - 1] * v[i - 1]
        acc += ap[2, i] * dp[i + 1] + ah[2, i] * (Kdp[i + 1] + zh)
        y[i] = acc
    for i in (0, n - 1):
        acc = ap[1, i] * dp[i] + ah[1, i] * (Kdp[i] + zh) + tdiag[i] * a1[i] * v[i]
        if i > 0:
            acc += ap[0, i] * dp[i - 1] + ah[0, i] * (Kdp[i - 1] + zh) + tsub[i] * a1[i - 1] * v[i - 1]
        if i < n - 1:
            acc += ap[2, i] * dp[i + 1] + ah[2, i] * (Kdp[i + 1] + zh)
        y[i] = acc
    for r in range(k):
        g = G[r]
        y[g] += tdiag[g] * v[n + r]
        if g + 1 < n:
            y[g + 1] += tsub[g + 1] * v[n + r]
        y[n + r] = da[g] / hc * (Kdp[g] + zh) - db[g] * v[n + r]
    y[n + k] = dxw * sdp
    for i in range(n + k + 1):
        y[i] *= rs[i]


@kernel()
def band_rows(ap, ah, kern, tsub, tdiag, a1, b1, ps, W, Jt):
    """Jt[i, W + d] = J[i, t_(i+d)] (unscaled Reynolds rows) for |d| <= W. The kernel values of each
    offset are gathered once and a row is filled over contiguous slices without branches (the
    per-entry kern[abs(d)] lookups and tests made it 3x slower, with the same entries bit for bit)."""
    n = kern.shape[0]
    nd = 2 * W + 1
    k0, km, kp = np.empty(nd), np.empty(nd), np.empty(nd)
    for c in range(nd):
        d = c - W
        k0[c] = kern[abs(d)]
        km[c] = kern[abs(d + 1)]
        kp[c] = kern[abs(d - 1)]
    for i in range(n):
        a0 = ah[0, i] if i > 0 else 0.0
        a1_ = ah[1, i]
        a2 = ah[2, i] if i < n - 1 else 0.0
        row = Jt[i]
        lo = max(0, W - i)              # the columns of nodes j = i + c - W inside the grid
        hi = min(nd, n + W - i)
        for c in range(lo):
            row[c] = 0.0
        for c in range(hi, nd):
            row[c] = 0.0
        cnt = hi - lo
        bj = b1[i - W + lo:i - W + hi]
        seg, s0, sm, sp = row[lo:hi], k0[lo:hi], km[lo:hi], kp[lo:hi]
        for c in range(cnt):
            seg[c] = ps * bj[c] * (a1_ * s0[c] + a0 * sm[c] + a2 * sp[c])
        # the tridiagonal part of d = -1, 0, 1 (the same expressions as the entries above, plus it)
        for d in range(-1, 2):
            j = i + d
            if j < 0 or j >= n:
                continue
            c = W + d
            e = a1_ * k0[c] + a0 * km[c] + a2 * kp[c] + ap[d + 1, i]
            v = ps * b1[j] * e
            if d == 0:
                v += tdiag[i] * a1[j]
            elif d == -1:
                v += tsub[i] * a1[j]
            row[c] = v


@kernel()
def row_scales(ah, kern, tsub, tdiag, G, da, db, ps, hs, hc, dxw, Jt, W, rs):
    """rs = 1 / (largest magnitude of each row), estimated from the near band (|i - j| <= 3, where the
    log kernel is largest), the bordering entries and the gap nodes' theta columns."""
    n = kern.shape[0]
    k = G.shape[0]
    for i in range(n):
        big = abs((ah[0, i] + ah[1, i] + ah[2, i]) * hs)
        for d in range(-3, 4):
            a = abs(Jt[i, W + d])
            if a > big:
                big = a
        rs[i] = 1.0 / big if big > 0 else 1.0
    for r in range(k):
        g = G[r]
        big = max(abs(da[g] / hc * ps * kern[0]), abs(db[g]), abs(da[g] * hs / hc))
        rs[n + r] = 1.0 / big if big > 0 else 1.0
    rs[n + k] = 1.0 / abs(dxw * ps)
    for r in range(k):
        g = G[r]
        if abs(tdiag[g]) * rs[g] > 1.0:
            rs[g] = 1.0 / abs(tdiag[g])
        if g + 1 < n and abs(tsub[g + 1]) * rs[g + 1] > 1.0:
            rs[g + 1] = 1.0 / abs(tsub[g + 1])


@kernel()
def distribution(b1, G, n):
    """(elig, pos): the nodes whose unknown is distributed (interior, b1 > 1/2: full film or gap
    branch; not the cavitated ones, whose t is a fill fraction) and each node's place in the
    expanded ordering (a gap node's w and phi row right after its t)."""
    elig = np.zeros(n, np.bool_)
    for i in range(1, n - 1):
        elig[i] = b1[i] > 0.5
    isg = np.zeros(n, np.bool_)
    for r in range(G.shape[0]):
        isg[G[r]] = True
    pos = np.empty(n, np.int64)
    e = 0
    for i in range(n):
        pos[i] = e
        e += 2 if isg[i] else 1
    return elig, pos


@kernel()
def distribution_weights(elig):
    """(cl, cr): column j of D is e_j - cl_j e_(j-1) - cr_j e_(j+1), 1/2 where j and its neighbour are
    both distributed, else 0 (the one definition of D: the band, its border and the solve use it)."""
    n = elig.shape[0]
    cl, cr = np.zeros(n), np.zeros(n)
    for j in range(1, n - 1):
        if elig[j]:
            if elig[j - 1]:
                cl[j] = 0.5
            if elig[j + 1]:
                cr[j] = 0.5
    return cl, cr


@kernel()
def preconditioner_band(ah, kern, tsub, tdiag, b1, G, isgap, da, db, rs, ps, hc, Q, cl, cr, pos, Jt, W, AB):
    """The band |node i - node j| <= Q of rs * (J D) in the expanded ordering, into AB (band storage,
    kl = ku = 2 Q + 1: a gap node takes two places). h0 column and load row not included.
    (J D)[i, j] = J[i, j] - cl_j J[i, j - 1] - cr_j J[i, j + 1], from the band rows Jt (W > Q)."""
    n = kern.shape[0]
    kl = 2 * Q + 1
    kv = 2 * kl
    AB[:, :] = 0.0
    for j in range(n):
        cj = pos[j]
        a, b = cl[j], cr[j]
        col = AB[cj]
        base = kv - cj
        for i in range(max(0, j - Q), min(n, j + Q + 1)):
            # unsigned indices: numba's wraparound test on these data-dependent signed indices made
            # this loop 1.6x slower (the same entries bit for bit)
            d = W + j - i
            row = Jt[i]
            col[nb.uint64(base + pos[i])] = (row[nb.uint64(d)] - a * row[nb.uint64(d - 1)]
                                             - b * row[nb.uint64(d + 1)]) * rs[nb.uint64(i)]
    for r in range(G.shape[0]):
        # the phi row of gap node i: (da / hc) p_s K[i, .] b1 (D e_j)
        i = G[r]
        c0 = da[i] / hc * ps * rs[n + r]
        for j in range(max(0, i - Q), min(n, i + Q + 1)):
            w = kern[abs(i - j)] * b1[j]
            if cl[j] != 0.0:
                w -= 0.5 * kern[abs(i - j + 1)] * b1[j - 1]
            if cr[j] != 0.0:
                w -= 0.5 * kern[abs(i - j - 1)] * b1[j + 1]
            cj = pos[j]
            AB[cj, kv + pos[i] + 1 - cj] = w * c0
    # w columns: Reynolds rows g (tdiag) and g + 1 (tsub), and -db in the node's own phi row
    for r in range(G.shape[0]):
        g = G[r]
        c = pos[g] + 1
        AB[c, kv + pos[g] - c] = tdiag[g] * rs[g]
        if g + 1 < n:
            AB[c, kv + pos[g + 1] - c] = tsub[g + 1] * rs[g + 1]
        AB[c, kv] = -db[g] * rs[n + r]


@kernel()
def border(ah, b1, G, da, rs, hs, hc, ps, dxw, cl, cr, pos):
    """The exact h0 column c and load row r of rs * (J D), expanded ordering."""
    n = ah.shape[1]
    k = G.shape[0]
    me = n + k
    c = np.zeros(me)
    for i in range(1, n - 1):
        c[pos[i]] = (ah[0, i] + ah[1, i] + ah[2, i]) * hs * rs[i]
    for r in range(k):
        c[pos[G[r]] + 1] = da[G[r]] * hs / hc * rs[n + r]
    row = np.zeros(me)
    for j in range(n):
        v = b1[j]
        if cl[j] != 0.0:
            v -= cl[j] * b1[j - 1]
        if cr[j] != 0.0:
            v -= cr[j] * b1[j + 1]
        row[pos[j]] = dxw * ps * v * rs[n + k]
    return c, row


@kernel()
def precondition(v, G, pos, cl, cr, AB, kl, ipiv, top, u, row, row_u, out):
    """out = D M^-1 v, M = [B c; r^T 0] the bordered band (u = B^-1 c, row_u = r . u): the Schur
    complement of the corner gives z = (r . B^-1 f - g) / (r . u), then x = B^-1 f - z u."""
    n = pos.shape[0]
    k = G.shape[0]
    me = n + k
    work = np.empty(me)
    # The expanded ordering in segments: the nodes after gap node r - 1 up to gap node r sit at
    # pos[i] = i + r (G ascending), gap node r's w right after it. Scatter and gather run over each
    # segment's contiguous slices (through pos a node at a time they were half the time of this
    # function); the nodes next to a w place are gathered through pos after (the same arithmetic).
    a = 0
    for r in range(k + 1):
        b = G[r] + 1 if r < k else n
        dst, src = work[a + r:b + r], v[a:b]
        for i in range(b - a):
            dst[i] = src[i]
        if r < k:
            work[G[r] + r + 1] = v[n + r]
        a = b
    band_solve(AB, me, kl, kl, ipiv, top, work)
    z = (dot(row, work, me) - v[me]) / row_u
    for i in range(me):
        work[i] -= z * u[i]
    a = 0
    for r in range(k + 1):
        b = G[r] + 1 if r < k else n
        lo, hi = max(a, 1), min(b, n - 1)            # cl and cr are 0 at the ends (distribution_weights)
        if hi > lo:
            cnt = hi - lo
            dst, c_l, c_r = out[lo:hi], cl[lo:hi], cr[lo:hi]
            w0, wm, wp = work[lo + r:hi + r], work[lo + r - 1:hi + r - 1], work[lo + r + 1:hi + r + 1]
            for i in range(cnt):
                dst[i] = w0[i] - c_l[i] * wm[i] - c_r[i] * wp[i]
        a = b
    # the segments' ends, whose neighbour is across a w place, and the grid's ends
    out[0] = work[pos[0]]
    out[n - 1] = work[pos[n - 1]]
    for r in range(k):
        for i in (G[r], G[r] + 1):
            if 0 < i < n - 1:
                out[i] = work[pos[i]] - cl[i] * work[pos[i - 1]] - cr[i] * work[pos[i + 1]]
    for r in range(k):
        out[n + r] = work[G[r] + r + 1]
    out[me] = z


@kernel()
def krylov_coefficients(H, g, done):
    """y, the least-squares solution of GMRES's triangular system H[:done, :done] y = g[:done]
    (after the Givens rotations), by back substitution."""
    y = np.zeros(done)
    for i in range(done - 1, -1, -1):
        s = g[i]
        for l in range(i + 1, done):
            s -= H[i, l] * y[l]
        y[i] = s / H[i, i]
    return y


@kernel()
def krylov_update(H, g, Z, done, m, x):
    """x += Z[:done]^T y, y = krylov_coefficients(H, g, done); returns y."""
    y = krylov_coefficients(H, g, done)
    for i in range(done):
        for l in range(m):
            x[l] += y[i] * Z[i, l]
    return y


@kernel()
def gmres(b, x, Kx, rtol, maxit, cycles, G, ap, ah, tsub, tdiag, a1, b1, da, db, ps, hs, hc, dxw, kf, nfft, rs,
          pos, cl, cr, AB, kl, ipiv, top, u, row, row_u, V, Z, H, KZ):
    """Right-preconditioned restarted GMRES(maxit) from x = 0 (modified Gram-Schmidt, Givens rotations).
    V (maxit + 1 rows), Z (maxit rows) of at least len(b) columns, H (maxit + 1, maxit) and KZ (maxit
    rows of n): workspace (workspace(); allocated once: fresh arrays of this size cost ~70 us of page
    faults a call). Kx gets K (p_H b1 x[:n]), the solution's deflection, summed from the operator's
    deflections of the Krylov vectors (the step's film without an FFT of its own).
    Returns (iterations, converged to |b - J x| <= rtol |b|)."""
    m = b.shape[0]
    n = ap.shape[1]
    cs, sn, g = np.zeros(maxit), np.zeros(maxit), np.zeros(maxit + 1)
    w = np.empty(m)
    r = b.copy()
    x[:] = 0.0
    Kx[:] = 0.0
    bnorm = np.sqrt(dot(b, b, m))
    if bnorm == 0.0:
        return 0, True
    its = 0
    for cycle in range(cycles):
        beta = np.sqrt(dot(r, r, m))
        if beta <= rtol * bnorm:
            return its, True
        for l in range(m):
            V[0, l] = r[l] / beta
        g[:] = 0.0
        g[0] = beta
        H[:, :] = 0.0
        done = 0
        for j in range(maxit):
            precondition(V[j], G, pos, cl, cr, AB, kl, ipiv, top, u, row, row_u, Z[j])
            jacobian_apply(Z[j], G, ap, ah, tsub, tdiag, a1, b1, da, db, ps, hs, hc, dxw, kf, nfft, rs, w, KZ[j])
            for i in range(j + 1):
                h = dot(w, V[i], m)
                H[i, j] = h
                for l in range(m):
                    w[l] -= h * V[i, l]
            hn = np.sqrt(dot(w, w, m))
            H[j + 1, j] = hn
            if hn > 0.0:
                for l in range(m):
                    V[j + 1, l] = w[l] / hn
            for i in range(j):
                t = cs[i] * H[i, j] + sn[i] * H[i + 1, j]
                H[i + 1, j] = -sn[i] * H[i, j] + cs[i] * H[i + 1, j]
                H[i, j] = t
            den = np.hypot(H[j, j], H[j + 1, j])
            if den == 0.0:
                break
            cs[j] = H[j, j] / den
            sn[j] = H[j + 1, j] / den
            H[j, j] = den
            H[j + 1, j] = 0.0
            g[j + 1] = -sn[j] * g[j]
            g[j] = cs[j] * g[j]
            done = j + 1
            its += 1
            if abs(g[j + 1]) <= rtol * bnorm or hn == 0.0:
                break
        y = krylov_update(H, g, Z, done, m, x)
        for i in range(done):
            for l in range(n):
                Kx[l] += y[i] * KZ[i, l]
        if done and abs(g[done]) <= rtol * bnorm:
            return its, True
        # restart from the true residual
        jacobian_apply(x, G, ap, ah, tsub, tdiag, a1, b1, da, db, ps, hs, hc, dxw, kf, nfft, rs, w, Kx)
        for l in range(m):
            r[l] = b[l] - w[l]
    return its, np.sqrt(dot(r, r, m)) <= rtol * bnorm
