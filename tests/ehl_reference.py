"""Dense numpy references of the Fischer-Burmeister system for the tests: the fields and rows by the
numpy field functions (the fused kernel is tested against them) and the full 2 N + 1 Jacobian (the
reduced Newton step is tested against its solve, and it against finite differences)."""
from __future__ import annotations

import numpy as np

from tribodyn.core.ehl import fields as fd
from tribodyn.core.ehl.fields import CONTACT_FILM_M


def dense_jacobian(ap, ah, grid, w: float, p_scale: float, h_scale: float) -> np.ndarray:
    """Dense bordered Jacobian in scaled unknowns (dp / p_scale, dh0 / h_scale), rows not scaled."""
    n = grid.n
    K = grid.dense
    J = np.empty((n + 1, n + 1))
    Jp = J[:n, :n]
    np.multiply(ah[1][:, None], K, out=Jp)
    Jp[1:, :] += ah[0][1:, None] * K[:-1, :]
    Jp[:-1, :] += ah[2][:-1, None] * K[1:, :]
    idx = np.arange(n)
    Jp[idx, idx] += ap[1]
    Jp[idx[1:], idx[:-1]] += ap[0][1:]
    Jp[idx[:-1], idx[1:]] += ap[2][:-1]
    Jp *= p_scale
    J[:n, n] = (ah[0] + ah[1] + ah[2]) * h_scale
    J[n, :n] = grid.dx / w * p_scale
    J[n, n] = 0.0
    return J


def fb_system_reference(S, p, h0, theta, st: fd.Step):
    """_fb_system by the numpy field functions (the reference the kernel is tested against)."""
    grid, dx, ps = S.grid, S.grid.dx, S.p_scale
    F = fd.fields(p, h0, st, grid, S.lb, None, theta, S.open_width)
    R = fd.residual(p, F, st, dx)
    R[0], R[-1] = p[0], p[-1]
    a_p = p / ps
    # the gap in units of the contact film: only a node near contact takes the gap branch
    a_g = (F.h - CONTACT_FILM_M) / (CONTACT_FILM_M)
    gap = a_g < a_p
    phi, da, db = fd.fischer_burmeister(np.where(gap, a_g, a_p) * ps, theta, ps)
    phi[0], phi[-1] = theta[0] - 1.0, theta[-1] - 1.0      # end nodes: theta = 1
    resid = np.concatenate([R, phi, [(dx * p.sum() - st.w) / st.w]])
    return F, resid, da, db, gap


def fb_jacobian_dense(S, p, F, da, db, gap, st: fd.Step):
    """Dense Jacobian of _fb_system's rows in the unknowns (dp / p_H, dtheta, dh0 / h_s): the full
    2 N + 1 system that _fb_step solves with the local phi rows eliminated (the tests check that
    both give the same Newton step, and this against finite differences)."""
    grid, n, dx = S.grid, S.grid.n, S.grid.dx
    ps, hs = S.p_scale, S.h_scale
    K = grid.dense
    idx = np.arange(n)
    ends = np.zeros(n, dtype=bool)
    ends[0] = ends[-1] = True
    ap, ah = fd.bands(p, F, st, dx, ends)
    tsub, tdiag = fd.theta_bands(F, st, dx)
    m = 2 * n + 1
    J = np.zeros((m, m))
    J0 = dense_jacobian(ap, ah, grid, st.w, ps, hs)        # Reynolds rows (dp, dh0) and the load row
    J[:n, :n], J[:n, m - 1] = J0[:n, :n], J0[:n, n]
    J[m - 1, :n] = J0[n, :n]
    J[idx, n + idx] = tdiag
    J[idx[1:], n + idx[:-1]] = tsub[1:]
    # phi rows: d phi = da d(min(p / p_H, (h - h_c) / h_c)) - db dtheta
    g = gap & ~ends
    pr = ~gap & ~ends
    J[n + idx[pr], idx[pr]] = da[pr]
    J[n + idx[g], :n] = (da[g] / (CONTACT_FILM_M))[:, None] * K[g, :] * ps
    J[n + idx[g], m - 1] = da[g] * hs / (CONTACT_FILM_M)
    J[n + idx, n + idx] = -db
    J[n, n] = J[2 * n - 1, 2 * n - 1] = 1.0
    return J


def friction_forces_reference(p, F, st, u1k, u2k, grid, lb, face, form):
    """results.friction_forces in numpy operations (the kernel _friction_sums is tested against it)."""
    from tribodyn.core.ehl.results import film_weight
    area = grid.dx * face
    w = film_weight(F)
    wb = 1.0 - w
    h = np.maximum(np.where(F.contact, CONTACT_FILM_M, F.h), CONTACT_FILM_M)

    def couette(du):
        if form == "eyring":
            return lb.tau0 * np.arcsinh(F.eta * du / (lb.tau0 * h))
        return F.etas * du / h
    dpdx = np.gradient(p, grid.dx)
    cm = area * np.sum(w * F.etas / h)
    du_k = u2k - u1k
    du = st.u2 - st.u1
    tb_k = lb.mu_b * p * np.sign(du_k)
    tb = lb.mu_b * p * np.sign(du)
    fs = area * np.sum(wb * tb_k + w * couette(du_k))
    roll = 0.5 * h * dpdx
    fr = area * np.sum(w * roll)
    tcv = couette(du)
    tc = np.sum(w * tcv)
    f1 = area * (tc - np.sum(w * roll) + np.sum(wb * tb))
    f2 = area * (tc + np.sum(w * roll) + np.sum(wb * tb))
    tv1 = w * (tcv - roll)
    tv2 = w * (tcv + roll)
    power = area * np.sum(tv2 * st.u2 - tv1 * st.u1 + wb * tb * du)
    return cm, fs, fr, f1, f2, power
