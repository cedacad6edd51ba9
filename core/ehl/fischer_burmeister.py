"""Newton for one time step with mass-conserving (JFO) cavitation and asperity contact as one
Fischer-Burmeister complementarity (complementarity "fischer_burmeister"; docs/ehl.md)."""
from __future__ import annotations

import math

import numpy as np

from ..errors import ConvergenceError
from . import distributive
from . import kernels as kern
from . import kernels_dense as kd
from .fields import CONTACT_FILM_M, Fields, Step, film, theta_apply, transport
from .gmres import FBSystem
from .grid import DENSE_DEFLECTION_MAX_N

GAP_SCALE = 1.0     # the kernels' gap branch measures h - h_c in units of this many h_c
STEADY_DISTRIBUTIVE_MAX = 40   # Newton iterations the distributive kernel gets at a steady start (fb_newton)


def fb_system(S, p, h0, theta, st: Step):
    """Fields and rows of the Fischer-Burmeister system (see solve_fb) at (p, h0, theta), by one
    kernel (kernels.fb_fields: the same as fields.fields, residual and fischer_burmeister)."""
    grid, lb = S.grid, S.lb
    h = film(p, h0, st, grid)
    S.n_fft += 1
    m_old = st.m_old if st.inv_dt else h
    (rho, drho, eta, dlneta, etas, f, fh, fp, contact, m, op, dop, resid, da, db, gap) = kern.fb_fields(
        p, h, theta, m_old, float(st.inv_dt), st.ur, st.us, grid.dx, st.w, S.p_scale, CONTACT_FILM_M,
        GAP_SCALE, S.open_width, lb.eta0, lb.ln_term, lb.z, lb.p0, lb.rho0, lb.tau0)
    return fields_of(theta, h, rho, drho, eta, dlneta, etas, f, fh, fp, contact, m, op, dop), resid, da, db, gap


def fb_bands(S, p, F: Fields, st: Step):
    """fields.bands (end rows fixed) and theta_bands of the Fischer-Burmeister system, by one kernel."""
    return kern.fb_bands(p, F.h, F.f, F.fh, F.fp, F.rho, F.drho, F.m, F.theta, F.open, F.dopen, st.ur,
                         float(st.inv_dt), S.grid.dx, CONTACT_FILM_M)


def fb_step(S, p, F, resid, da, db, gap, st: Step, krylov: bool):
    """Newton step (dp, dtheta, dh0) of the Fischer-Burmeister system with the phi rows of the
    pressure-branch nodes eliminated: there phi is local, so the node's update is written as
    dp = p_H (db t + particular), dtheta = da t + particular with one unknown t (film: t = dp / p_H;
    cavitated: t = dtheta). Only the gap-branch nodes (near an asperity contact, phi depends on the
    gap and so on every pressure) keep dp and dtheta as unknowns and their phi rows. The system has
    n + k + 1 unknowns (k gap-branch nodes, typically a few) instead of 2 n + 1."""
    grid, n, dx = S.grid, S.grid.n, S.grid.dx
    ps, hs, hc = S.p_scale, S.h_scale, CONTACT_FILM_M
    ends = np.zeros(n, dtype=bool)
    ends[0] = ends[-1] = True
    G = np.nonzero(gap & ~ends)[0]
    k = G.shape[0]
    R, phi, eload = resid[:n], resid[n:2 * n].copy(), resid[-1]
    pb = ~gap | ends                                  # pressure-branch nodes (and the ends)
    a1, b1 = np.where(pb, da, 0.0), np.where(pb, db, 1.0)
    a1[ends], b1[ends] = 0.0, 1.0
    phi[ends] = 0.0                                    # theta = 1 at the ends (kept, not solved)
    den = np.where(pb, a1 * a1 + b1 * b1, 1.0)
    a_part = np.where(pb, -phi * a1 / den, 0.0)
    t_part = np.where(pb, phi * b1 / den, 0.0)
    ap, ah, tsub, tdiag = fb_bands(S, p, F, st)
    dp_part = ps * a_part
    Kdp = grid.deflect(dp_part)
    S.n_fft += 1
    jp = kern.band_apply(ap, dp_part) + kern.band_apply(ah, Kdp) + theta_apply(tsub, tdiag, t_part)
    m = n + k + 1
    rhs = np.empty(m)
    rhs[:n] = -R - jp
    rhs[n:n + k] = -phi[G] - da[G] / hc * Kdp[G] if k else 0.0
    rhs[-1] = -eload - dx / st.w * dp_part.sum()
    sy = FBSystem(ap, ah, tsub, tdiag, a1, b1, G, da, db, st, rhs)
    sol = S.krylov.fischer_burmeister(sy) if krylov else None
    if krylov and sol is None:
        S.n_fallback += 1          # GMRES failed: this step by the direct solver
    d, rs = sol if sol is not None else S.direct.fischer_burmeister(sy)
    t = d[:n]
    dp = ps * (b1 * t + a_part)
    dth = a1 * t + t_part
    if k:
        dth[G] = d[n:n + k]
    dth[ends] = 0.0
    # merit weights: the rows' scales (Reynolds, load) and 1 for phi
    S.row_scale = np.concatenate([rs[:n], np.ones(n), rs[-1:]])
    return dp, dth, d[-1] * hs


def solve_fb(S, p, h0, st: Step, where: str, max_iter: int | None = None, krylov: bool | None = None,
             theta=None, travel_nodes: float = 0.0, guess=None):
    """Newton for one step with mass-conserving (JFO) cavitation and asperity contact as one
    complementarity (complementarity "fischer_burmeister"). Unknowns: p, the fill fraction theta
    of every node and h0. Rows: Reynolds with the mass rho theta h; for every node
    phi(min(p / p_H, (h - h_c) / h_c), 1 - theta) = 0 (Fischer-Burmeister): a node is in full film
    (theta = 1, p >= 0, h >= h_c), cavitated (p = 0, theta <= 1) or an asperity contact (h = h_c,
    p >= 0, theta <= 1: the gap closed to the contact film, its fluid content from its own mass
    balance); and the load balance. No node classes switch: the discrete solution is a root of
    one semismooth system (Woloszynski et al. 2015 solve the JFO complementarity the same way)."""
    n = S.grid.n
    krylov = S.krylov_newton if krylov is None else krylov
    # semismooth Newton can wander for a while before it locks onto the solution's node branches
    max_iter = S.tuning.fb_max_newton if max_iter is None else max_iter
    # start from the fill fractions of the state p belongs to (None: a full film)
    theta = np.ones(n) if theta is None else np.minimum(theta, 1.0)
    theta[0] = theta[-1] = 1.0
    S.warm_used = False
    if guess is not None:
        gp, gh0, gth = guess
        try:
            out = fb_newton(S, gp, gh0, np.minimum(gth, 1.0), st, where, warm_budget(S), krylov)
            S.warm_used = True
            return out
        except ConvergenceError:
            S.n_warm_fail += 1
    out = fb_cold(S, p, h0, theta, st, where, max_iter, krylov, travel_nodes)
    if S.fb_history is not None:
        S.fb_history["out"] = out          # the step's solution: the next step may extrapolate from it
    S.cold_iterations += out[3]
    S.cold_steps += 1
    return out


def warm_budget(S) -> int:
    """Newton iterations allowed from a warm-start guess (see S.tuning.warm_max_newton_cap)."""
    mean = S.cold_iterations / S.cold_steps if S.cold_steps else 0.0
    return int(min(S.tuning.warm_max_newton_cap, max(S.tuning.warm_max_newton, round(mean))))


def fb_cold(S, p, h0, theta, st: Step, where: str, max_iter: int, krylov: bool, travel_nodes: float):
    """solve_fb from the transported, gap-closed previous state, or from that state itself; with the
    distributive kernel, then from both with its fallback globalisations."""
    starts = []
    if S.tuning.fb_predict:
        # the predicted start: the previous state carried with the surfaces' travel (roughness
        # features and their pressure move with them), its gaps closed; if Newton fails from it,
        # the previous state itself (a different path to the same root)
        pt, tt = transport(p, travel_nodes), transport(theta, travel_nodes)
        pt[0] = pt[-1] = 0.0
        tt[0] = tt[-1] = 1.0
        h0p = h0
        if S.tuning.fb_extrapolate or (S.tuning.fb_extrapolate is None and S.linear_solver == "distributive"):
            pt, tt, h0p = extrapolate(S, p, theta, h0, pt, tt, travel_nodes)
        starts.append((close_gaps(S, pt, h0p, st), h0p, tt))
        try:
            return fb_newton(S, *starts[0], st, where, max_iter, krylov)
        except ConvergenceError:
            S.n_predict_retry += 1
    starts.append((p, h0, theta))
    try:
        return fb_newton(S, p, h0, theta, st, where, max_iter, krylov)
    except ConvergenceError:
        if not by_distributive_kernel(S, st, krylov):
            raise
    # the distributive kernel's other globalisations from both starts, before the step is split
    for g in distributive.FALLBACK_GLOBALISATIONS:
        for start in starts:
            try:
                out = distributive.newton_step(S, *start, st, where, max_iter, globalisation=g)
                S.n_globalisation_fallback += 1
                return out
            except ConvergenceError as exc:
                err = exc
    raise err


def extrapolate(S, p, theta, h0, pt, tt, travel_nodes):
    """The transported start (pt, tt, h0) moved on by the last step's change in the frame travelling
    with the surfaces: q + alpha (T q_k - T^2 q_k-1) for p, theta and h0, where the previous step
    was solved from q_k-1 (S.fb_history) and p is its solution. alpha (in [0, 1], each quantity its
    own) is the least-squares weight that would have predicted the last step best: 1 where the
    moving-frame change persists, near 0 where it does not (tuning.fb_extrapolate_fit; else 1)."""
    last, S.fb_history = S.fb_history, None
    if travel_nodes <= 0.0:
        return pt, tt, h0                  # a pseudo-step or a split's polish: nothing moved
    hist = dict(p=p, theta=theta, h0=h0, travel=travel_nodes, base=(pt, tt, h0), step=None, out=None)
    S.fb_history = hist
    if last is None or last["out"] is None or last["out"][0] is not p:
        return pt, tt, h0                  # no solved step before this one on the same path
    fit, e = bool(S.tuning.fb_extrapolate_fit), last["step"]
    none = np.empty(0)
    base_p, base_theta, base_h0 = last["base"]
    pe, te, s_p, s_theta, _, _ = kern.extrapolated_start(
        pt, tt, last["p"], last["theta"], float(travel_nodes + last["travel"]), p, last["out"][2].theta, base_p,
        base_theta, none if e is None else e[0], none if e is None else e[1], fit)
    s_h0 = h0 - last["h0"]
    hist["step"] = (s_p, s_theta, s_h0)
    a_h0 = 1.0
    if fit:                                # the scalar h0 by the arrays' formula
        a_h0 = kern.fitted_weight(np.array([last["out"][1]]), np.array([base_h0]),
                                   none if e is None else np.array([e[2]]))
    return pe, te, h0 + a_h0 * s_h0


def on_distributive_path(S, krylov: bool) -> bool:
    """Whether fb_newton takes its steps to the distributive kernel (linear_solver "distributive",
    and not the other (Krylov) path asked for)."""
    return S.linear_solver == "distributive" and not krylov


def by_distributive_kernel(S, st: Step, krylov: bool) -> bool:
    """Whether fb_newton solves this step by the distributive kernel alone: its time steps, not the
    steady start (inv_dt 0: tried by the kernel, then by the direct solver)."""
    return on_distributive_path(S, krylov) and bool(st.inv_dt)


def fb_newton(S, p, h0, theta, st: Step, where: str, max_iter: int, krylov: bool):
    """The Newton iteration of solve_fb from (p, h0, theta)."""
    n = S.grid.n
    ps = S.p_scale
    if by_distributive_kernel(S, st, krylov):
        return distributive.newton_step(S, p, h0, theta, st, where, max_iter)
    if on_distributive_path(S, krylov):
        # the steady start (inv_dt 0): the distributive kernel solves it in 7-19 iterations at the
        # default grid, 3-30x faster than the direct solver; where its band does not capture the
        # system (N 2048 at the pitch: GMRES(60 x 3) failed in every Newton iteration) it gives up at
        # the first unconverged GMRES, and the direct solver below takes the start
        try:
            return distributive.newton_step(S, p, h0, theta, st, where, min(max_iter, STEADY_DISTRIBUTIVE_MAX),
                                            stop_on_linear_failure=True)
        except ConvergenceError:
            S.n_steady_direct += 1
    if S.tuning.fb_newton_kernel and not krylov and not S.lu_reuse and n <= DENSE_DEFLECTION_MAX_N:
        return fb_newton_kernel(S, p, h0, theta, st, where, max_iter)
    cap = S.tuning.max_step * max(1.0, float(p.max()) / ps)
    F, resid, da, db, gap = fb_system(S, p, h0, theta, st)
    mx = math.inf
    S.last_step = 1.0
    merits = []
    for it in range(max_iter):
        dp, dth, dh0 = fb_step(S, p, F, resid, da, db, gap, st, krylov)
        rs = S.row_scale
        # the cap applies to the fill fractions too (capping only dp took more iterations)
        mx = max(np.abs(dp).max() / ps, np.abs(dth).max())
        lam = 1.0 if mx < cap else cap / mx
        m0 = np.linalg.norm(resid * rs)
        # nonmonotone acceptance (Grippo, Lampariello & Lucidi 1986): a step across a kink of the
        # semismooth system that raises the merit once is not cut down to 1/128
        merits.append(m0)
        mref = max(merits[-S.tuning.fb_nonmonotone:])
        for trial in range(S.tuning.fb_line_search):
            if trial:
                lam *= 0.5
            pt, tt, ht = p + lam * dp, theta + lam * dth, h0 + lam * dh0
            if it < S.tuning.fb_project_contact_fill:
                msk = gap & (tt > 1.0) & (dth > 0.0)
                tt[msk] = np.maximum(1.0, theta[msk])
            if S.tuning.fb_project_fill_bound:
                np.minimum(tt, 1.0, out=tt, where=~gap)
            Ft, rt, dat, dbt, gt = fb_system(S, pt, ht, tt, st)
            if np.linalg.norm(rt * rs) <= (1.0 - 1e-4 * lam) * mref or mx * lam < S.tuning.tol_dp:
                break
        # the last trial is taken, h0 with it (an h0 half a trial further made rough steps wander)
        p, theta, h0 = pt, tt, ht
        F, resid, da, db, gap = Ft, rt, dat, dbt, gt
        S.last_step = mx
        S.n_iter += 1
        eload = abs(resid[-1])
        if mx * lam < S.tuning.tol_dp and mx < 10 * S.tuning.tol_dp and eload < S.tuning.tol_load:
            return (*solution(S, p, h0, theta, st), it + 1, mx, eload)
    raise ConvergenceError(where, mx, f"Newton (Fischer-Burmeister, JFO) did not converge in {max_iter} "
                           f"iterations; load error {abs(resid[-1]):.2e}")


def fb_newton_kernel(S, p, h0, theta, st: Step, where: str, max_iter: int):
    """fb_newton's iteration on a small grid by one kernel (kernels_dense.fb_newton_dense: the same
    steps, line search and tests; dense deflection and LU)."""
    grid, lb, tu = S.grid, S.lb, S.tuning
    parabola = grid.x * grid.x / (2.0 * st.req)
    m_old = st.m_old if st.inv_dt else parabola
    try:
        ok, p, theta, h0, its, mx, eload, n_sys = kd.fb_newton_dense(
            np.ascontiguousarray(p, dtype=float), float(h0), np.ascontiguousarray(theta, dtype=float),
            grid.dense, grid.kern, parabola, st.rough, m_old, float(st.inv_dt), st.ur, st.us, grid.dx, st.w,
            S.p_scale, S.h_scale, int(max_iter), CONTACT_FILM_M, GAP_SCALE, S.open_width,
            tu.fb_eliminate_b1, tu.max_step, tu.tol_dp, tu.tol_load, tu.fb_line_search, tu.fb_nonmonotone,
            lb.eta0, lb.ln_term, lb.z, lb.p0, lb.rho0, lb.tau0, tu.fb_project_contact_fill, tu.fb_project_fill_bound)
    except np.linalg.LinAlgError:            # a singular Newton matrix: this start fails (splits follow)
        raise ConvergenceError(where, math.inf, "Newton (Fischer-Burmeister, JFO): singular Newton matrix") from None
    S.n_iter += its
    S.n_factor += its
    S.n_fft += n_sys + its
    S.last_step = mx
    if not ok:
        raise ConvergenceError(where, mx, f"Newton (Fischer-Burmeister, JFO) did not converge in {max_iter} "
                               f"iterations; load error {eload:.2e}")
    return (*solution(S, p, h0, theta, st), its, mx, eload)


def solution(S, p, h0, theta, st: Step):
    """(p, h0, fields) of a converged Newton iterate: p >= 0, theta <= 1 to the Newton tolerance, the
    round-off clipped, contact nodes to the contact film."""
    grid = S.grid
    if grid.n <= DENSE_DEFLECTION_MAX_N:     # the dense deflection (fb_system's film)
        p = np.maximum(p, 0.0)
        theta = np.minimum(theta, 1.0)
        F = fb_system(S, p, h0, theta, st)[0]
    else:
        lb = S.lb
        parabola = grid.x * grid.x / (2.0 * st.req)
        p, theta, *arrays = kern.converged_fields(
            np.ascontiguousarray(p, dtype=float), float(h0), np.ascontiguousarray(theta, dtype=float), parabola,
            np.ascontiguousarray(st.rough, dtype=float), grid.kf, int(grid.nfft),
            st.m_old if st.inv_dt else parabola, float(st.inv_dt), st.ur, st.us, grid.dx, st.w, S.p_scale,
            CONTACT_FILM_M, GAP_SCALE, S.open_width, lb.eta0, lb.ln_term, lb.z, lb.p0, lb.rho0, lb.tau0)
        S.n_fft += 1
        F = fields_of(theta, *arrays)
    F.contact = F.h <= CONTACT_FILM_M * (1.0 + 1e-6)
    return p, h0, F


def fields_of(theta, h, rho, drho, eta, dlneta, etas, f, fh, fp, contact, m, op, dop) -> Fields:
    """Fields of the Fischer-Burmeister system from the kernels' arrays (kernels.fb_fields' order)."""
    F = Fields()
    F.h, F.rho, F.drho, F.eta, F.dlneta, F.etas, F.contact = h, rho, drho, eta, dlneta, etas, contact
    F.f, F.fh, F.fp, F.m, F.carry, F.theta, F.open, F.dopen = f, fh, fp, m, m, theta, op, dop
    F.cav = np.zeros(theta.shape[0], dtype=bool)
    return F


def close_gaps(S, p, h0, st: Step, rounds: int = 10):
    """Predictor: the moved roughness, under the previous pressure, leaves nodes below the contact
    film (by up to ten contact films), from which the semismooth Newton wanders for tens of iterations.
    Add the pressure dp >= 0 at those nodes that brings them back to h_c (the small elastic contact
    problem K_AA dp_A = h_c - h_A; nodes with dp < 0 leave A, nodes the deflection closes join it;
    kernels.close_gaps)."""
    grid = S.grid
    q, n_fft = kern.close_gaps(np.ascontiguousarray(p, dtype=float), float(h0), grid.x * grid.x / (2.0 * st.req),
                               np.ascontiguousarray(st.rough, dtype=float), grid.kern, grid.kf, int(grid.nfft),
                               CONTACT_FILM_M, int(rounds))
    S.n_fft += n_fft
    return q
