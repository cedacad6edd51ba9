"""Numba kernels of the discrete model: fields, residual rows and bands of the Fischer-Burmeister
system, the carried mass of the active set (few and flat, cache=True)."""
from __future__ import annotations

import numpy as np

from .distributive_krylov import deflect_sparse, film, total
from .jit import kernel
from .vmath import exp_v, log_v


@kernel()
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


@kernel()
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



@kernel(inline="always")
def _fb_arguments(pi, hi, thi, inv_ps, h_c, inv_gap):
    """A node's Fischer-Burmeister arguments: (gap branch?, a = min(p / p_H, (h - h_c) / h_c), b = 1 - theta,
    sqrt(a^2 + b^2)); |a|, |b| are O(1-100): no overflow for hypot to guard."""
    a_p = pi * inv_ps
    a_g = (hi - h_c) * inv_gap
    on_gap = a_g < a_p
    a = a_g if on_gap else a_p
    b = 1.0 - thi
    return on_gap, a, b, np.sqrt(a * a + b * b)


@kernel()
def fb_fields(p, h, theta, m_old, inv_dt, ur, us, dx, w, p_scale, h_c, gap_scale, open_width,
              eta0, ln_term, z, p0, rho0, tau0):
    """Fields, residual rows and Fischer-Burmeister partials of the mass-conserving system at
    (p, h, theta) in one kernel: the same formulas as fields.fields (theta given), fields.residual and
    fields.fischer_burmeister, which stay the reference (a test compares them). One kernel instead of
    ~60 numpy calls: a small grid's Newton iteration was dominated by their call overhead.
    Returns (rho, drho, eta, dlneta, etas, f, fh, fp, contact, m, open, dopen, resid, da, db, gap);
    resid = [Reynolds rows, phi rows, load row]."""
    n = p.shape[0]
    rho, drho, eta, dln = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    etas, f, fh, fp = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    m, op, dop = np.empty(n), np.empty(n), np.empty(n)
    contact, gap = np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_)
    da, db = np.empty(n), np.empty(n)
    resid = np.empty(2 * n + 1)
    hc3 = h_c ** 3
    deg = 1.0 - np.sqrt(0.5)
    # reciprocals once: the loops below were bound by their divisions as much as by exp and log
    inv_p0 = 1.0 / p0
    shear = abs(us) / tau0
    inv_open = 1.0 / (open_width * h_c)
    inv_gap = 1.0 / (gap_scale * h_c)
    inv_ps = 1.0 / p_scale
    # the viscosity in a loop of its own; exp_v and log_v (vmath) vectorise where np.exp and np.log
    # are a libm call a node
    for i in range(n):
        pi = p[i]
        pp = pi if pi > 0.0 else 0.0
        q = 1.0 + pp * inv_p0
        qz = exp_v(z * log_v(q))           # = q ** z
        eta[i] = eta0 * exp_v(ln_term * (qz - 1.0))
        dln[i] = ln_term * z * qz / q * inv_p0 if pi >= 0.0 else 0.0
    # The rest in loops that each write one to three arrays: LLVM vectorises a loop only where it can
    # check at run time that its arrays do not overlap, and it gives up beyond a few such checks (one
    # loop writing all thirteen ran a node at a time: fb_fields 36 -> 24 us at N 1024, bit for bit)
    for i in range(n):
        pi = p[i]
        pp = pi if pi > 0.0 else 0.0
        den = 5.9e8 + pp
        rho[i] = rho0 * (5.9e8 + 1.34 * pp) / den
        drho[i] = rho0 * 0.34 * 5.9e8 / (den * den) if pi >= 0.0 else 0.0
    for i in range(n):
        hi = h[i]
        contact[i] = hi <= h_c
        t = (hi - h_c) * inv_open
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        op[i] = t * t * (3.0 - 2.0 * t)
        dop[i] = 6.0 * t * (1.0 - t) * inv_open
    # Eyring: s = eta |us| / (h tau0), eta* = eta / sqrt(1 + s^2) (the film at least h_c)
    for i in range(n):
        hp = max(h[i], h_c)
        s = eta[i] * shear / hp
        etas[i] = eta[i] / np.sqrt(1.0 + s * s)
    for i in range(n):
        hp = max(h[i], h_c)
        f[i] = rho[i] / (12.0 * etas[i]) * (hp * hp * hp - hc3)
        m[i] = rho[i] * theta[i] * hp
    for i in range(n):
        hi = h[i]
        hp = max(hi, h_c)
        s = eta[i] * shear / hp
        s2 = s * s
        h3 = hp * hp * hp - hc3
        fh[i] = 0.0 if hi <= h_c else rho[i] / (12.0 * etas[i]) * (3.0 * hp * hp - h3 * s2 / ((1.0 + s2) * hp))
    for i in range(n):
        s = eta[i] * shear / max(h[i], h_c)
        fp[i] = f[i] * (drho[i] / rho[i] - dln[i] / (1.0 + s * s))
    # complementarity rows: the gap branch near contact, the pressure branch elsewhere
    for i in range(n):
        on_gap, a, b, r = _fb_arguments(p[i], h[i], theta[i], inv_ps, h_c, inv_gap)
        gap[i] = on_gap
        resid[n + i] = a + b - r
    for i in range(n):
        on_gap, a, b, r = _fb_arguments(p[i], h[i], theta[i], inv_ps, h_c, inv_gap)
        da[i] = deg if r == 0.0 else 1.0 - a / r
        db[i] = deg if r == 0.0 else 1.0 - b / r
    dx2 = dx * dx
    resid[0] = p[0]
    resid[n - 1] = p[n - 1]
    for i in range(1, n - 1):
        fe = 0.5 * (f[i] + f[i + 1]) * op[i] * op[i + 1]
        fw = 0.5 * (f[i - 1] + f[i]) * op[i - 1] * op[i]
        r = (fe * (p[i + 1] - p[i]) - fw * (p[i] - p[i - 1])) / dx2 - ur * (m[i] - m[i - 1]) / dx
        if inv_dt != 0.0:
            r -= (m[i] - m_old[i]) * inv_dt
        resid[i] = r
    resid[n] = theta[0] - 1.0
    resid[2 * n - 1] = theta[n - 1] - 1.0
    # the load's sum apart: a running sum kept the loop above from vectorising (distributive_krylov.total)
    resid[2 * n] = (dx * total(p) - w) / w
    return rho, drho, eta, dln, etas, f, fh, fp, contact, m, op, dop, resid, da, db, gap


@kernel()
def fb_bands(p, h, f, fh, fp, rho, drho, m, theta, op, dop, ur, inv_dt, dx, h_c):
    """Tridiagonal rows (sub, diag, sup) of d R / d p at fixed h (ap) and d R / d h (ah) of the
    mass-conserving Reynolds rows, and their fill-fraction bands (tsub, tdiag): the same as
    fields.bands (theta given, end rows fixed) and fields.theta_bands, which stay the reference."""
    n = p.shape[0]
    ap, ah = np.zeros((3, n)), np.zeros((3, n))
    tsub, tdiag = np.zeros(n), np.zeros(n)
    dx2 = dx * dx
    up = ur / dx
    c = up + inv_dt
    # three loops, one a band: one loop writing all four ran a node at a time (fb_fields' comment;
    # 16 -> 7 us at N 1024, bit for bit)
    for i in range(1, n - 1):
        dpe = (p[i + 1] - p[i]) / dx2
        dpw = (p[i] - p[i - 1]) / dx2
        we = 0.5 * op[i] * op[i + 1]
        ww = 0.5 * op[i - 1] * op[i]
        fe = 0.5 * (f[i] + f[i + 1]) * op[i] * op[i + 1]
        fw = 0.5 * (f[i - 1] + f[i]) * op[i - 1] * op[i]
        ap[0, i] = fw / dx2 - ww * fp[i - 1] * dpw + up * m[i - 1] / rho[i - 1] * drho[i - 1]
        ap[1, i] = -(fe + fw) / dx2 + fp[i] * (we * dpe - ww * dpw) - c * m[i] / rho[i] * drho[i]
        ap[2, i] = fe / dx2 + we * fp[i + 1] * dpe
    for i in range(1, n - 1):
        dpe = (p[i + 1] - p[i]) / dx2
        dpw = (p[i] - p[i - 1]) / dx2
        we = 0.5 * op[i] * op[i + 1]
        ww = 0.5 * op[i - 1] * op[i]
        se = 0.5 * (f[i] + f[i + 1])
        sw = 0.5 * (f[i - 1] + f[i])
        thw = theta[i - 1] if h[i - 1] > h_c else 0.0
        thi = theta[i] if h[i] > h_c else 0.0
        ah[0, i] = -ww * fh[i - 1] * dpw + up * rho[i - 1] * thw - sw * dop[i - 1] * op[i] * dpw
        ah[1, i] = (fh[i] * (we * dpe - ww * dpw) - c * rho[i] * thi
                    + se * dop[i] * op[i + 1] * dpe - sw * op[i - 1] * dop[i] * dpw)
        ah[2, i] = we * fh[i + 1] * dpe + se * op[i] * dop[i + 1] * dpe
    for i in range(1, n - 1):
        hw = h[i - 1] if h[i - 1] > h_c else h_c
        hi = h[i] if h[i] > h_c else h_c
        tsub[i] = up * rho[i - 1] * hw
        tdiag[i] = -c * rho[i] * hi
    ap[1, 0] = 1.0
    ap[1, n - 1] = 1.0
    return ap, ah, tsub, tdiag


@kernel()
def reduce_system(resid, da, db, gap):
    """The reduced Newton step's elimination of the pressure-branch phi rows (fischer_burmeister.fb_step):
    dp = p_H (b1 t + a_part), dtheta = a1 t + t_part (gap-branch nodes and the ends: a1 = 0, b1 = 1,
    dtheta their own unknown). Returns (G, isgap, a1, b1, a_part, t_part); isgap[i] is node i's index
    in G or -1."""
    n = da.shape[0]
    k = 0
    for i in range(1, n - 1):
        if gap[i]:
            k += 1
    G = np.empty(k, np.int64)
    isgap = np.full(n, -1, np.int64)
    r = 0
    for i in range(1, n - 1):
        if gap[i]:
            G[r] = i
            isgap[i] = r
            r += 1
    # a pressure-branch node's phi row is eliminated; the ends (theta = 1 kept) and the gap-branch
    # nodes keep theta as an unknown (a1 = 0, b1 = 1, no particular part). One array a loop, so that
    # they vectorise (fb_fields' comment).
    a1, b1 = np.empty(n), np.empty(n)
    a_part, t_part = np.zeros(n), np.zeros(n)
    a1[0] = a1[n - 1] = 0.0
    b1[0] = b1[n - 1] = 1.0
    for i in range(1, n - 1):
        a1[i] = 0.0 if gap[i] else da[i]
    for i in range(1, n - 1):
        b1[i] = 1.0 if gap[i] else db[i]
    for i in range(1, n - 1):
        a_part[i] = 0.0 if gap[i] else -resid[n + i] * a1[i] / (a1[i] * a1[i] + b1[i] * b1[i])
    for i in range(1, n - 1):
        t_part[i] = 0.0 if gap[i] else resid[n + i] * b1[i] / (a1[i] * a1[i] + b1[i] * b1[i])
    return G, isgap, a1, b1, a_part, t_part


@kernel()
def reduced_rhs(resid, ap, ah, tsub, tdiag, dp_part, Kdp, t_part, G, da, gap_h, dx_over_w):
    """Right-hand side of the reduced Newton step: the residual less the eliminated rows' particular
    part (dp_part = p_H a_part, Kdp = K dp_part, t_part)."""
    n = dp_part.shape[0]
    k = G.shape[0]
    m = n + k + 1
    jp = band_apply(ap, dp_part) + band_apply(ah, Kdp)
    jp[0] += tdiag[0] * t_part[0]
    for i in range(1, n):
        jp[i] += tdiag[i] * t_part[i] + tsub[i] * t_part[i - 1]
    rhs = np.empty(m)
    for i in range(n):
        rhs[i] = -resid[i] - jp[i]
    for r in range(k):
        g = G[r]
        rhs[n + r] = -resid[n + g] - da[g] / gap_h * Kdp[g]
    rhs[m - 1] = -resid[2 * n] - dx_over_w * dp_part.sum()
    return rhs


@kernel()
def project_trial(tt, theta, dth, gap0, it, project_contact_fill, project_fill_bound):
    """The fill-fraction projections of a line-search trial, in place (tuning.fb_project_contact_fill,
    fb_project_fill_bound): the roots are unchanged, the first iterations are not cut down."""
    n = tt.shape[0]
    if it < project_contact_fill:
        for i in range(n):
            if gap0[i] and tt[i] > 1.0 and dth[i] > 0.0:
                tt[i] = max(1.0, theta[i])
    if project_fill_bound:
        for i in range(n):
            if not gap0[i] and tt[i] > 1.0:
                tt[i] = 1.0


@kernel()
def expand_step(d, a1, b1, a_part, t_part, G, p_scale, rs):
    """(dp, dtheta, merit row scales) from the reduced step d (unknowns t, the gap-branch dtheta,
    z): the eliminated rows' dp = p_H (b1 t + a_part), dtheta = a1 t + t_part; theta = 1 kept at the
    ends. Merit scales: the Reynolds and load rows' scales rs, 1 for the phi rows."""
    n = a1.shape[0]
    k = G.shape[0]
    m = n + k + 1
    dp = np.empty(n)
    dth = np.empty(n)
    for i in range(n):                 # one array a loop: so they vectorise (fb_fields' comment)
        dp[i] = p_scale * (b1[i] * d[i] + a_part[i])
    for i in range(n):
        dth[i] = a1[i] * d[i] + t_part[i]
    for r in range(k):
        dth[G[r]] = d[n + r]
    dth[0] = 0.0
    dth[n - 1] = 0.0
    merit_scale = np.ones(2 * n + 1)
    merit_scale[:n] = rs[:n]
    merit_scale[2 * n] = rs[m - 1]
    return dp, dth, merit_scale


# ---------------------------------------------------------------------------------------------
# the predictor of a rough time step (fischer_burmeister.fb_cold)

DIRECT_DEFLECTION_MAX_K = 16    # close_gaps: K dp summed over dp's k nonzero columns up to this k, else by FFT

@kernel()
def transport(a, nodes):
    """a carried downstream by `nodes` grid nodes by linear interpolation, the end values held:
    numpy.interp(i - nodes, i, a) term by term (the same formula, so the same numbers)."""
    n = a.shape[0]
    out = np.empty(n)
    for i in range(n):
        x = i - nodes
        if x < 0.0:
            out[i] = a[0]
            continue
        j = int(np.floor(x))
        if j >= n - 1:
            out[i] = a[n - 1]
        elif x == j:
            out[i] = a[j]
        else:
            out[i] = (a[j + 1] - a[j]) * (x - j) + a[j]
    return out


@kernel()
def fitted_weight(got, base, e):
    """The least-squares weight of the last step e that would have predicted got from base, in
    [0, 1]; 0 where e is empty or zero (numpy's dot: the same sums as the Python it replaces)."""
    if e.shape[0] == 0:
        return 0.0
    ee = np.dot(e, e)
    if not ee > 0.0:
        return 0.0
    return min(1.0, max(0.0, np.dot(got - base, e) / ee))


@kernel()
def extrapolated_start(pt, tt, last_p, last_theta, travel, got_p, got_theta, base_p, base_theta, e_p, e_theta, fit):
    """fischer_burmeister.extrapolate's arrays in one call: the moving-frame steps s = (pt - T last_p,
    tt - T last_theta), T the transport by `travel` nodes; their weights (fit: fitted_weight of the
    last step's e_p, e_theta against got - base; else 1); and the start pe = max(pt + a_p s_p, 0),
    te = clip(tt + a_t s_t, 0, 1), the ends at 0 and 1. Returns (pe, te, s_p, s_t, a_p, a_t)."""
    s_p = pt - transport(last_p, travel)
    s_t = tt - transport(last_theta, travel)
    a_p = fitted_weight(got_p, base_p, e_p) if fit else 1.0
    a_t = fitted_weight(got_theta, base_theta, e_theta) if fit else 1.0
    pe = np.maximum(pt + a_p * s_p, 0.0)
    te = np.minimum(np.maximum(tt + a_t * s_t, 0.0), 1.0)
    n = pe.shape[0]
    pe[0] = pe[n - 1] = 0.0
    te[0] = te[n - 1] = 1.0
    return pe, te, s_p, s_t, a_p, a_t


@kernel()
def close_gaps(p, h0, parabola, rough, kern, kf, nfft, h_c, rounds):
    """The contact pressure dp >= 0 that brings the nodes below the contact film h_c back to it under
    p: the small elastic contact problem K_AA dp_A = h_c - h_A on the set A, re-formed up to `rounds`
    times (nodes with dp < 0 leave A, nodes the deflection closes join it; the ends never).
    Returns (p + max(dp, 0), or p itself where no gap is closed; deflections evaluated)."""
    n = p.shape[0]
    Kp, h = np.empty(n), np.empty(n)
    film(p, h0, parabola, rough, kf, nfft, Kp, h)
    n_fft = 1
    act = np.zeros(n, np.bool_)
    for i in range(1, n - 1):
        act[i] = h[i] < h_c
    if not act.any():
        return p, n_fft
    dp, Kd = np.zeros(n), np.empty(n)
    for _ in range(rounds):
        A = np.nonzero(act)[0]
        k = A.shape[0]
        M, r = np.empty((k, k)), np.empty(k)
        for a in range(k):
            r[a] = h_c - h[A[a]]
            for b in range(k):
                M[a, b] = kern[abs(A[a] - A[b])]
        dA = np.linalg.solve(M, r)
        dp[:] = 0.0
        leave = False
        for a in range(k):
            dp[A[a]] = dA[a]
            leave = leave or dA[a] < 0.0
        n_fft += deflect_sparse(dp, kern, kf, nfft, Kd, DIRECT_DEFLECTION_MAX_K)
        join = False
        for i in range(1, n - 1):
            if not act[i] and h[i] + Kd[i] < h_c * (1.0 - 1e-9):
                act[i] = join = True
        if not leave and not join:
            break
        for a in range(k):
            if dA[a] < 0.0:
                act[A[a]] = False
        if not act.any():
            return p, n_fft
    out = np.empty(n)
    for i in range(n):
        out[i] = p[i] + max(dp[i], 0.0)
    return out, n_fft


@kernel()
def converged_fields(p, h0, theta, parabola, rough, kf, nfft, m_old, inv_dt, ur, us, dx, w, p_scale, h_c,
                     gap_scale, open_width, eta0, ln_term, z, p0, rho0, tau0):
    """fischer_burmeister.solution's arithmetic on an FFT grid in one call: p >= 0 and theta <= 1
    clipped, the film, then fb_fields (the same operations, so the same numbers; one call instead of
    numpy's clips, the deflection's call and fb_fields').
    m_old: unused where inv_dt is 0 (any array of the grid's length).
    Returns (p, theta, h, rho, drho, eta, dlneta, etas, f, fh, fp, contact, m, open, dopen)."""
    n = p.shape[0]
    pc, tc = np.empty(n), np.empty(n)
    for i in range(n):
        pc[i] = max(p[i], 0.0)
    for i in range(n):
        tc[i] = min(theta[i], 1.0)
    Kp, h = np.empty(n), np.empty(n)
    film(pc, h0, parabola, rough, kf, nfft, Kp, h)
    (rho, drho, eta, dln, etas, f, fh, fp, contact, m, op, dop, resid, da, db, gap) = fb_fields(
        pc, h, tc, m_old, inv_dt, ur, us, dx, w, p_scale, h_c, gap_scale, open_width, eta0, ln_term, z, p0,
        rho0, tau0)
    return pc, tc, h, rho, drho, eta, dln, etas, f, fh, fp, contact, m, op, dop
