"""Newton-Krylov time step of the Fischer-Burmeister (rough) EHL system with a distributive band
preconditioner: the same discrete equations, Newton control and convergence test as
kernels_dense.fb_newton_dense, O(N log N) a linear iteration instead of a dense LU.

Method (one numba call a time step, fb_newton_krylov):
- Equations: the Fischer-Burmeister system of fischer_burmeister.py (Reynolds with the JFO mass
  rho theta h, one phi(min(p / p_H, (h - h_c) / h_c), 1 - theta) row a node, the load balance; the
  semismooth Newton of Woloszynski, Podsiadlo & Stachowiak, Tribol. Lett. 59 (2015)). Fields, rows
  and bands come from the project's kernels (kernels.fb_fields, fb_bands); the Newton step is the reduced system of
  fischer_burmeister.fb_step (pressure-branch phi rows eliminated; unknowns t, the gap-branch nodes'
  dtheta w, z = dh0 / h_s; m = n + k + 1).
- Linear solve: right-preconditioned GMRES (Saad & Schultz, SIAM J. Sci. Stat. Comput. 7, 1986;
  Saad, Iterative Methods for Sparse Linear Systems, 2nd ed. 2003, §9.3), matrix-free: the deflection
  K v by FFT (circulant embedding of the Toeplitz K, rocket-fft's numba-callable pocketfft).
  Inexact Newton: relative residual 1e-2 x the last step (in p_H), between 1e-7 and
  tuning.distributive_rtol_max (1e-4).
- Preconditioner: the band |node i - node j| <= Q of the row-scaled Jacobian written in distributed
  unknowns t = D s, D the second-difference distribution t_i = s_i - (s_(i-1) + s_(i+1)) / 2 on the
  pressure-branch and gap nodes. This is Venner & Lubrecht's distributive relaxation (Multilevel
  Methods in Lubrication, Elsevier 2000, ch. 5) used as a change of variables: the log kernel K is
  close to the inverse of a second difference, so K D is nearly local and a band of half-width 4
  captures the elastic coupling (measured on rough Newton systems, N = 1024: 17-25 GMRES iterations
  to 1e-6 against 35-56 for the band of J itself). The gap-branch unknowns sit next to their node
  (expanded ordering), so their rows and columns are inside the band; the h0 column and the load row
  are bordered exactly (a Schur complement of size one). Band LU (dgbtf2's algorithm, column-major
  band rows) with threshold pivoting: rows are exchanged only where the diagonal is below
  PIVOT_THRESHOLD x the column's largest entry, which keeps U's bandwidth near ku (Duff, Erisman &
  Reid, Direct Methods for Sparse Matrices, 1986, §5.4: thresholds 0.1-0.01 keep the LU stable).
  The solves take each column of U from its first nonzero row (fill only where a row was
  exchanged) and, at half-width 4, keep the substitutions' chains in registers (band_solve).
"""
from __future__ import annotations

import numpy as np

from ..errors import ConvergenceError
from .distributive_krylov import (band_factor, band_rows, band_solve, border, deflect_sparse, distribution,
                                  distribution_weights, film, gmres, preconditioner_band, row_scales,
                                  scaled_norm, workspace)
from .fields import CONTACT_FILM_M
from .jit import kernel
from .kernels import expand_step, fb_bands, fb_fields, project_trial, reduce_system, reduced_rhs

GMRES_MAX = 60       # Krylov vectors a cycle ...
GMRES_CYCLES = 3     # ... and restarted cycles before a Newton step's linear solve counts as failed
RTOL_MIN = 1e-7      # GMRES relative residual near convergence (its ceiling: tuning.distributive_rtol_max)
PIVOT_THRESHOLD = 0.1  # band LU: rows exchanged only where the diagonal is below this x the column's largest (module doc)
# the eliminated rows' particular part dp_part is nonzero only where a phi row has a residual (0-23
# nodes a Newton step on the 3000 Hz engagement): its deflection from its columns up to this many
DIRECT_DEFLECTION_MAX = 32
# tuning.distributive_reuse_preconditioner: the last factored preconditioner serves the next Newton
# step while the last step was below this (in p_H) and no node changed branch, at most
# REUSE_MAX steps in a row (measured: the factor, its band and border are a quarter of a Newton step;
# reused there, GMRES takes 1 % more iterations)
REUSE_BELOW = 3e-2
REUSE_MAX = 2


@kernel(nogil=True)   # a whole time step: the ROS node's heartbeat thread runs meanwhile
def fb_newton_krylov(p, h0, theta, kern, kf, nfft, parabola, rough, m_old, inv_dt, ur, us, dx, w, p_scale, h_scale,
                     max_iter, h_c, gap_scale, open_width, max_step, tol_dp, tol_load, line_search, nonmonotone,
                     eta0, ln_term, z, p0, rho0, tau0, project_contact_fill, project_fill_bound, band_q,
                     monotone_from, rtol_max, error_estimate, reuse_below, work, stop_on_linear_failure=False):
    """fischer_burmeister.fb_newton (the iteration of kernels_dense.fb_newton_dense: capped steps,
    backtracking over `line_search` trials with nonmonotone acceptance against the largest of the last
    `nonmonotone` merits, the fill-fraction projections, convergence on max|dp| / p_H, the step and the
    load) with each Newton step solved by GMRES preconditioned by the distributive band (module doc).
    From Newton iteration `monotone_from` on the acceptance is monotone (window 1). GMRES relative
    residual: 1e-2 x the last step (in p_H), between RTOL_MIN and rtol_max.
    error_estimate: also converged after a full step whose contraction theta = |step| / |last step|
    bounds the distance to the root, theta / (1 - theta) |step| < tol_dp, with no node changing branch
    in that step (the convergence test of Hairer & Wanner, Solving ODEs II, 2nd ed. 1996, IV.8: it
    saves the last Newton step, which only confirmed that the one before was small).
    reuse_below: the last preconditioner (band, factor, border) serves a Newton step while the last
    step was below this (p_H) and the gap-branch set is the one it was built for, up to REUSE_MAX
    steps in a row; where GMRES does not converge with it, it is rebuilt and the step solved again.
    0: built every Newton step.
    kern: K[|i - j|]; kf, nfft: its circulant spectrum (kernel_spectrum) and length; work: the arrays
    of distributive_krylov.workspace. stop_on_linear_failure: not converged as soon as one Newton
    step's GMRES does not converge (the band does not capture this system: the caller's direct
    solver will).
    Returns (converged, p, theta, h0, iterations, last max step, load error, field evaluations,
    GMRES iterations, Newton steps whose GMRES did not converge, preconditioner factorisations); p and
    theta unclipped."""
    n = p.shape[0]
    hc = gap_scale * h_c
    ps, hs = p_scale, h_scale
    dxw = dx / w
    cap = max_step * max(1.0, p.max() / ps)
    Kp, h = np.empty(n), np.empty(n)
    film(p, h0, parabola, rough, kf, nfft, Kp, h)
    Kstep, Kt = np.empty(n), np.empty(n)
    (rho, drho, eta, dln, etas, f, fh, fp, contact, mm, op, dop, resid, da, db, gap) = fb_fields(
        p, h, theta, m_old, inv_dt, ur, us, dx, w, ps, h_c, gap_scale, open_width, eta0, ln_term, z, p0, rho0, tau0)
    n_sys, n_gm, n_fail = 1, 0, 0
    mx = np.inf
    last = 1.0
    full = False          # the last step was taken whole
    merits = np.zeros(max_iter)
    W = max(band_q + 1, 3)
    Jt = np.empty((n, 2 * W + 1))
    kl = 2 * band_q + 1
    dp_part, Kdp = np.empty(n), np.empty(n)
    pt, tt = np.empty(n), np.empty(n)
    Kx = np.empty(n)
    V, Z, H, AB_all, ipiv_all, top_all, KZ = work
    # the preconditioner, kept for reuse: built for the gap set G_pc, age steps ago
    n_factor, age = 0, 0
    G_pc = np.empty(0, np.int64)
    rs, pos, cl, cr = np.empty(1), np.empty(n, np.int64), np.empty(n), np.empty(n)
    AB, ipiv, top = AB_all[:1], ipiv_all[:1], top_all[:1]
    u, row, row_u = np.empty(1), np.empty(1), 0.0
    for it in range(max_iter):
        ap, ah, tsub, tdiag = fb_bands(p, h, f, fh, fp, rho, drho, mm, theta, op, dop, ur, inv_dt, dx, h_c)
        G, isgap, a1, b1, a_part, t_part = reduce_system(resid, da, db, gap)
        k = G.shape[0]
        m = n + k + 1
        # right-hand side: the residual less the particular part of the eliminated rows
        for i in range(n):
            dp_part[i] = ps * a_part[i]
        n_sys += deflect_sparse(dp_part, kern, kf, nfft, Kdp, DIRECT_DEFLECTION_MAX)
        rhs = reduced_rhs(resid, ap, ah, tsub, tdiag, dp_part, Kdp, t_part, G, da, hc, dxw)
        reuse = (n_factor > 0 and last < reuse_below and age < REUSE_MAX and k == G_pc.shape[0]
                 and np.array_equal(G, G_pc))
        while True:
            if reuse:
                age += 1
            else:
                # the preconditioner
                band_rows(ap, ah, kern, tsub, tdiag, a1, b1, ps, W, Jt)
                rs = np.empty(m)
                row_scales(ah, kern, tsub, tdiag, G, da, db, ps, hs, hc, dxw, Jt, W, rs)
                elig, pos = distribution(b1, G, n)
                cl, cr = distribution_weights(elig)
                me = n + k
                AB = AB_all[:me]
                preconditioner_band(ah, kern, tsub, tdiag, b1, G, isgap, da, db, rs, ps, hc, band_q, cl, cr, pos, Jt,
                                    W, AB)
                ipiv, top = ipiv_all[:me], top_all[:me]
                n_factor += 1
                if band_factor(AB, me, kl, kl, ipiv, top, PIVOT_THRESHOLD) < 0:
                    return False, p, theta, h0, it, mx, abs(resid[2 * n]), n_sys, n_gm, n_fail + 1, n_factor
                u, row = border(ah, b1, G, da, rs, hs, hc, ps, dxw, cl, cr, pos)
                band_solve(AB, me, kl, kl, ipiv, top, u)
                row_u = np.dot(row, u)
                G_pc = G.copy()
                age = 0
            # inexact Newton: loose while the steps are large, tight near convergence
            rtol = min(rtol_max, max(RTOL_MIN, 1e-2 * last))
            d = np.empty(m)
            gits, conv = gmres(rhs * rs, d, Kx, rtol, GMRES_MAX, GMRES_CYCLES, G, ap, ah, tsub, tdiag, a1, b1, da, db,
                               ps, hs, hc, dxw, kf, nfft, rs, pos, cl, cr, AB, kl, ipiv, top, u, row, row_u, V, Z, H,
                               KZ)
            n_gm += gits
            n_sys += gits
            if conv or not reuse:
                break
            reuse = False        # GMRES did not converge on the kept preconditioner: a fresh one
        if not conv:
            n_fail += 1
            if stop_on_linear_failure:
                return False, p, theta, h0, it + 1, mx, abs(resid[2 * n]), n_sys, n_gm, n_fail, n_factor
        dp, dth, rsm = expand_step(d, a1, b1, a_part, t_part, G, ps, rs)
        dh0 = d[m - 1] * hs
        # step control (as fb_newton_dense): the cap, then backtracking on the row-scaled merit
        mx = max(np.abs(dp).max() / ps, np.abs(dth).max())
        # K is linear: a trial's deflection is K p + lam K dp, and K dp = K (p_H b1 d) + K dp_part, the
        # first summed by GMRES from its Krylov vectors' deflections: no FFT of its own
        for i in range(n):
            Kstep[i] = Kx[i] + Kdp[i]
        lam = 1.0 if mx < cap else cap / mx
        gap0 = gap.copy()
        merits[it] = scaled_norm(resid, rsm)
        window = nonmonotone if it < monotone_from else 1
        mref = merits[max(0, it - window + 1):it + 1].max()
        for trial in range(line_search):
            if trial:
                lam *= 0.5
            # one array a loop: so they vectorise (kernels.fb_fields' comment)
            for i in range(n):
                pt[i] = p[i] + lam * dp[i]
            for i in range(n):
                tt[i] = theta[i] + lam * dth[i]
            ht = h0 + lam * dh0
            project_trial(tt, theta, dth, gap0, it, project_contact_fill, project_fill_bound)
            for i in range(n):
                Kt[i] = Kp[i] + lam * Kstep[i]
            for i in range(n):
                h[i] = ht + parabola[i] + Kt[i] - rough[i]
            (rho, drho, eta, dln, etas, f, fh, fp, contact, mm, op, dop, resid, da, db, gap) = fb_fields(
                pt, h, tt, m_old, inv_dt, ur, us, dx, w, ps, h_c, gap_scale, open_width, eta0, ln_term, z, p0,
                rho0, tau0)
            n_sys += 1
            if scaled_norm(resid, rsm) <= (1.0 - 1e-4 * lam) * mref or mx * lam < tol_dp:
                break
        p, theta, h0 = pt.copy(), tt.copy(), ht
        Kp[:] = Kt
        prev, last = last, mx
        prev_full, full = full, lam == 1.0
        eload = abs(resid[2 * n])
        # a step from an unconverged linear solve is no evidence of convergence
        if conv and mx * lam < tol_dp and mx < 10.0 * tol_dp and eload < tol_load:
            return True, p, theta, h0, it + 1, mx, eload, n_sys, n_gm, n_fail, n_factor
        if error_estimate and conv and full and prev_full and mx < 0.5 * prev and eload < tol_load:
            rate = mx / prev
            if rate / (1.0 - rate) * mx < tol_dp and np.array_equal(gap, gap0):
                return True, p, theta, h0, it + 1, mx, eload, n_sys, n_gm, n_fail, n_factor
    return False, p, theta, h0, max_iter, mx, abs(resid[2 * n]), n_sys, n_gm, n_fail, n_factor


# ---------------------------------------------------------------------------------------------
# the step solver's call (fischer_burmeister.fb_newton with ehl.linear_solver "distributive")

# Globalisations tried, in order, from both starts of a step that did not converge from either
# (fischer_burmeister.fb_cold): (GMRES ceiling, first monotone iteration (1 << 30: never), backtracking
# trials). Where semismooth Newton oscillates (a node pair closing a pressure pocket, a root at the edge
# of the contact film's openness band), exact steps with nonmonotone acceptance, or monotone acceptance
# with deeper backtracking, reach the root that the default does not. Without them such a step is
# split, and where its unsplit equations do not converge from the substeps' end either it keeps their
# backward-Euler solution, another discrete equation (a 2500 Hz, Rq 0.66 um coupled point: one such
# step a feedback; docs/performance.md).
FALLBACK_GLOBALISATIONS = ((1e-8, 1 << 30, 8), (1e-4, 0, 16))


def newton_step(S, p, h0, theta, st, where: str, max_iter: int, globalisation=None, stop_on_linear_failure=False):
    """fb_newton's iteration from (p, h0, theta) by fb_newton_krylov -> (p, h0, fields, iterations,
    last step, load error); ConvergenceError naming the step if it does not converge. globalisation:
    (GMRES ceiling, first monotone iteration, backtracking trials) instead of the tuning's;
    stop_on_linear_failure: give up at the first Newton step whose GMRES does not converge."""
    from .fischer_burmeister import GAP_SCALE, solution      # that module calls this one
    grid, lb, tu = S.grid, S.lb, S.tuning
    spec = grid.kf
    key = (grid.n, tu.distributive_band)
    if getattr(S, "distributive_work", (None,))[0] != key:
        S.distributive_work = (key, workspace(grid.n, GMRES_MAX, tu.distributive_band))
    work = S.distributive_work[1]
    parabola = grid.x * grid.x / (2.0 * st.req)
    m_old = st.m_old if st.inv_dt else parabola
    rtol_max, monotone_from, line_search = globalisation or (tu.distributive_rtol_max, tu.distributive_monotone_from,
                                                             tu.fb_line_search)
    ok, p, theta, h0, its, mx, eload, n_sys, n_gm, n_fail, n_factor = fb_newton_krylov(
        np.ascontiguousarray(p, dtype=float), float(h0), np.ascontiguousarray(theta, dtype=float), grid.kern, spec,
        int(grid.nfft), parabola, np.ascontiguousarray(st.rough, dtype=float), m_old, float(st.inv_dt), st.ur, st.us,
        grid.dx, st.w, S.p_scale, S.h_scale, int(max_iter), CONTACT_FILM_M, GAP_SCALE, S.open_width, tu.max_step,
        tu.tol_dp, tu.tol_load, int(line_search), tu.fb_nonmonotone, lb.eta0, lb.ln_term, lb.z, lb.p0, lb.rho0,
        lb.tau0, tu.fb_project_contact_fill, tu.fb_project_fill_bound, tu.distributive_band,
        int(monotone_from), float(rtol_max), tu.distributive_error_estimate,
        REUSE_BELOW if tu.distributive_reuse_preconditioner else 0.0, work, bool(stop_on_linear_failure))
    S.n_iter += its
    S.n_factor += n_factor
    S.n_gmres += n_gm
    S.n_fft += n_sys
    S.n_gmres_short += n_fail        # Newton steps whose GMRES did not converge (the step taken all the same)
    S.last_step = mx
    if not ok:
        raise ConvergenceError(where, mx, f"Newton (Fischer-Burmeister, JFO, distributive Krylov) did not converge "
                               f"in {max_iter} iterations; load error {eload:.2e}")
    return (*solution(S, p, h0, theta, st), its, mx, eload)
