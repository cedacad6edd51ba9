"""Six-degree-of-freedom spur gear pair dynamics (paper Eq. 1-4, 11; DESIGN §1), periodic steady state.

Coordinates q = [theta1, y1, x1, theta2, y2, x2] (y along the line of action, x off it; theta the
alternating rotation about the nominal one), state x = [q, dq/dt] (12). Eq. (11) as printed:

  J1 th1'' + (ct1 + S[R1^2 cm]) th1' - S[R1 R2 cm] th2' - S[R1 cm](x1' - x2') + r1 km delta = T1 + S[(Fs - Fr) R1]
  m1 y1'' + cy1 y1' + ky1 y1 + km delta = 0
  m1 x1'' - S[R1 cm] th1' + S[R2 cm] th2' + (cx1 + S[cm]) x1' - S[cm] x2' + kx1 x1 = +/- S[Fs - Fr]
  J2 th2'' - S[R1 R2 cm] th1' + (ct2 + S[R2^2 cm]) th2' + S[R2 cm](x1' - x2') - r2 km delta = -T2 - S[(Fs + Fr) R2]
  m2 y2'' + cy2 y2' + ky2 y2 - km delta = 0
  m2 x2'' + S[R1 cm] th1' - S[R2 cm] th2' - S[cm] x1' + (cx2 + S[cm]) x2' + kx2 x2 = -/+ S[Fs + Fr]

S[.] sums over the pairs in contact (pair j at engagement s = tau + j, s < contact ratio), with
cm, Fs, Fr from `PairLubrication.at(s)` (zero when uncoupled). delta is Eq. (2) of
e = eps_d - eps_s with half-backlash l; eps_d = r1 th1 + y1 - r2 th2 - y2 (the DTE).
Note on signs: the cm terms of (11) are those of a tangential viscous force -cm (u1 - u2)_vib
acting on the pinion surface (virtual work with Eq. 4: +R1 on theta1, -1 on x1), but the printed
x-forcing terms +S[Fs - Fr] in (11c) and -S[Fs + Fr] in (11f) have the opposite sign to that
virtual-work form. `friction_x_sign = +1` (default, config dynamics.friction_x_forcing = "printed")
is the equation as printed; -1 ("consistent") the virtual-work-consistent alternative. The result
records which was used (`friction_x_sign`).

Speed: the nominal speed w1 = 2 pi fm / Z1 is held; T2 is the load torque that keeps the mean
speed nominal (an unknown of the periodic problem; T2 = T1 r2 / r1 exactly when uncoupled). The
rigid-body rotation (th1, th2) ~ (r2, r1) is gauged by th1(0) = 0.

Periodic steady state: shooting with Newton on the periodicity condition x(T) - x(0) = 0 (12
equations, unknowns x(0) without th1(0) and T2). One period is integrated by a numba-compiled
fixed-step classical RK4 (`_period`) together with the variational equations (monodromy matrix
and dT2 sensitivity). The switching points of Eq. (2) (e = +-l) are located inside a step (cubic
Hermite interpolant of e, bisection) and the step is split there, so every sub-step has a smooth
right-hand side and RK4 keeps its order through tooth separation; the RHS is continuous (delta is
piecewise linear), so no saltation matrix is needed. The contact-loss fractions come from the
located switching times. Steps per period: n_positions * n_sub with at least `steps_per_mode_period` (128) steps
per period of the highest natural frequency and >= 512. Convergence: the scaled periodicity
residual max_i |x_i(T) - x_i(0)| / scale_i < cfg.dynamics.tolerance (1e-10; scales: static mesh
deflection for displacements, times 2 pi fm for velocities). Discretisation error of the rms
values, measured by step halving (tests/test_dynamics.py, tolerance 1e-6): 2e-9 relative in
contact, 1.4e-7 with tooth separation; the power balance over a cycle closes to 3e-8. If Newton fails (or converges to an unstable orbit: Floquet
multiplier > 1), the solver integrates forward in time until the transient has decayed and
restarts Newton from there, as a physical sweep would jump.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .config import Config
from .errors import ConvergenceError, InputError
from .exchange import PairKinematics, PairLubrication
from .excitation import MeshExcitationSeries, mesh_excitation, quasi_static_tooth_loads
from .geometry import mesh_geometry
from .harmonics import harmonic_amplitudes, harmonic_phases

NTAB = 14   # rows of the coefficient table (see _tables)


# ----------------------------------------------------------------------------- numba kernel

@njit(cache=True)
def _coef(tau, p, tab, harm, c):
    """Coefficients at an arbitrary cycle position tau (event sub-steps): km, eps_s and their time
    derivatives from the Fourier series (exact), friction sums linearly interpolated in tab."""
    fm = p[20]
    km = p[19]; eps = p[21]; dk = 0.0; de = 0.0
    for q in range(harm.shape[1]):
        a = 2.0 * np.pi * (q + 1)
        ak = a * tau + harm[1, q]
        ae = a * tau + harm[3, q]
        km += harm[0, q] * np.cos(ak)
        eps += harm[2, q] * np.cos(ae)
        dk -= harm[0, q] * a * fm * np.sin(ak)
        de -= harm[2, q] * a * fm * np.sin(ae)
    c[0] = km; c[1] = eps; c[2] = dk; c[3] = de
    m = tab.shape[1] - 1
    u = tau * m
    i = int(np.floor(u))
    if i < 0:
        i = 0
    if i > m - 1:
        i = m - 1
    w = u - i
    for r in range(4, tab.shape[0]):
        c[r] = (1.0 - w) * tab[r, i] + w * tab[r, i + 1]


@njit(cache=True)
def _region(e, l):
    if e > l:
        return 1
    if e < -l:
        return -1
    return 0


@njit(cache=True)
def _deriv(x, ph, p, c, T2, var, region, dx, dph, pw):
    """State derivative dx of Eq. (11) with coefficients c and the backlash branch `region`
    (1 drive-side contact, 0 apart, -1 back side); if var: dph = A ph + b (T2 column);
    pw[0..3] = powers: mesh input (the explicit time derivative dV/dt|_q of the mesh potential
    V = km(t) delta^2 / 2, i.e. km' delta^2 / 2 - Wm eps_s'), external torques, friction forcing, dissipation."""
    r1 = p[0]; r2 = p[1]
    km = c[0]; eps = c[1]
    sc = c[4]; sr1 = c[5]; sr2 = c[6]
    s11 = c[7]; s12 = c[8]; s22 = c[9]
    xs = p[18]
    l = p[16]
    e = r1 * x[0] + x[1] - r2 * x[3] - x[4] - eps
    ind = 1.0
    if region == 1:
        d = e - l
    elif region == -1:
        d = e + l
    else:
        d = 0.0
        ind = 0.0
    W = km * d
    v0 = x[6]; v1 = x[7]; v2 = x[8]; v3 = x[9]; v4 = x[10]; v5 = x[11]
    # damping forces C v (C symmetric: bearings + sum cm w w^T, w = [R1, 0, -1, -R2, 0, 1])
    c0 = (p[14] + s11) * v0 - s12 * v3 - sr1 * v2 + sr1 * v5
    c1 = p[10] * v1
    c2 = -sr1 * v0 + sr2 * v3 + (p[11] + sc) * v2 - sc * v5
    c3 = -s12 * v0 + (p[15] + s22) * v3 + sr2 * v2 - sr2 * v5
    c4 = p[12] * v4
    c5 = sr1 * v0 - sr2 * v3 - sc * v2 + (p[13] + sc) * v5
    f0 = p[17] + c[12]
    f2 = xs * c[10]
    f3 = -T2 - c[13]
    f5 = -xs * c[11]
    for k in range(6):
        dx[k] = x[6 + k]
    dx[6] = (f0 - c0 - r1 * W) / p[2]
    dx[7] = (-c1 - p[6] * x[1] - W) / p[3]
    dx[8] = (f2 - c2 - p[7] * x[2]) / p[3]
    dx[9] = (f3 - c3 + r2 * W) / p[4]
    dx[10] = (-c4 - p[8] * x[4] + W) / p[5]
    dx[11] = (f5 - c5 - p[9] * x[5]) / p[5]
    # powers (written independently of the force assembly above); V = km(t) delta^2 / 2
    pw[0] = 0.5 * c[2] * d * d - W * c[3]
    pw[1] = p[17] * v0 - T2 * v3
    pw[2] = c[12] * v0 + xs * c[10] * v2 - c[13] * v3 - xs * c[11] * v5
    pw[3] = (p[14] * v0 * v0 + p[10] * v1 * v1 + p[11] * v2 * v2 + p[15] * v3 * v3 + p[12] * v4 * v4
             + p[13] * v5 * v5 + s11 * v0 * v0 + sc * v2 * v2 + s22 * v3 * v3 + sc * v5 * v5
             + 2.0 * (-sr1 * v0 * v2 - s12 * v0 * v3 + sr1 * v0 * v5 + sr2 * v2 * v3 - sc * v2 * v5 - sr2 * v3 * v5))
    if var:
        kg = km * ind
        for cc in range(13):
            a0 = ph[0, cc]; a1 = ph[1, cc]; a3 = ph[3, cc]; a4 = ph[4, cc]
            a2 = ph[2, cc]; a5 = ph[5, cc]
            b0 = ph[6, cc]; b1 = ph[7, cc]; b2 = ph[8, cc]; b3 = ph[9, cc]; b4 = ph[10, cc]; b5 = ph[11, cc]
            for k in range(6):
                dph[k, cc] = ph[6 + k, cc]
            ge = kg * (r1 * a0 + a1 - r2 * a3 - a4)
            dph[6, cc] = (-((p[14] + s11) * b0 - s12 * b3 - sr1 * b2 + sr1 * b5) - r1 * ge) / p[2]
            dph[7, cc] = (-p[10] * b1 - p[6] * a1 - ge) / p[3]
            dph[8, cc] = (-(-sr1 * b0 + sr2 * b3 + (p[11] + sc) * b2 - sc * b5) - p[7] * a2) / p[3]
            dph[9, cc] = (-(-s12 * b0 + (p[15] + s22) * b3 + sr2 * b2 - sr2 * b5) + r2 * ge) / p[4]
            dph[10, cc] = (-p[12] * b4 - p[8] * a4 + ge) / p[5]
            dph[11, cc] = (-(sr1 * b0 - sr2 * b3 - sc * b2 + (p[13] + sc) * b5) - p[9] * a5) / p[5]
        dph[9, 12] -= 1.0 / p[4]
    return e


@njit(cache=True)
def _rk4(x, ph, p, ca, cb, cc, T2, var, region, h, xo, pho, en, ws):
    """One classical RK4 step of length h with coefficients ca (start), cb (middle), cc (end) and a
    fixed backlash branch; result in xo, pho; adds the power integrals to en. ws: work arrays."""
    k1 = ws[0]; k2 = ws[1]; k3 = ws[2]; k4 = ws[3]; xt = ws[4]
    w1 = ws[5]; w2 = ws[6]; w3 = ws[7]; w4 = ws[8]
    q1 = ws[9:21]; q2 = ws[21:33]; q3 = ws[33:45]; q4 = ws[45:57]; pt = ws[57:69]
    hh = 0.5 * h
    _deriv(x, ph, p, ca, T2, var, region, k1, q1, w1)
    for k in range(12):
        xt[k] = x[k] + hh * k1[k]
    if var:
        for a in range(12):
            for b in range(13):
                pt[a, b] = ph[a, b] + hh * q1[a, b]
    _deriv(xt, pt, p, cb, T2, var, region, k2, q2, w2)
    for k in range(12):
        xt[k] = x[k] + hh * k2[k]
    if var:
        for a in range(12):
            for b in range(13):
                pt[a, b] = ph[a, b] + hh * q2[a, b]
    _deriv(xt, pt, p, cb, T2, var, region, k3, q3, w3)
    for k in range(12):
        xt[k] = x[k] + h * k3[k]
    if var:
        for a in range(12):
            for b in range(13):
                pt[a, b] = ph[a, b] + h * q3[a, b]
    _deriv(xt, pt, p, cc, T2, var, region, k4, q4, w4)
    for k in range(12):
        xo[k] = x[k] + h / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
    if var:
        for a in range(12):
            for b in range(13):
                pho[a, b] = ph[a, b] + h / 6.0 * (q1[a, b] + 2.0 * q2[a, b] + 2.0 * q3[a, b] + q4[a, b])
    for k in range(4):
        en[k] += h / 6.0 * (w1[k] + 2.0 * w2[k] + 2.0 * w3[k] + w4[k])


@njit(cache=True)
def _edot(x, p, c):
    return p[0] * x[6] + x[7] - p[1] * x[9] - x[10] - c[3]


@njit(cache=True)
def _period(x0, T2, p, tab, harm, h, nsteps, nsub, var, samples, phi, energy, times):
    """RK4 over nsteps steps (one mesh period) from x0 with the backlash switching located inside
    the step (cubic Hermite interpolant of e, then the step is split there, so each sub-step has a
    smooth right-hand side). samples[k] = state at step k*nsub; phi (12x13) = d x(T) / d [x0, T2]
    if var (continuous vector field: no saltation jump); energy[0..3] = integrals of the powers;
    times[0] = time with the teeth apart, times[1] = time in back-side contact [s]."""
    x = x0.copy()
    ph = np.zeros((12, 13))
    if var:
        for k in range(12):
            ph[k, k] = 1.0
    ws = np.zeros((69, 13))
    xn = np.empty(12); pn = np.zeros((12, 13)); xa = np.empty(12); pa = np.zeros((12, 13))
    ca = np.empty(tab.shape[0]); cb = np.empty(tab.shape[0]); cc = np.empty(tab.shape[0])
    c0 = np.empty(tab.shape[0]); c1 = np.empty(tab.shape[0]); c2 = np.empty(tab.shape[0])
    for k in range(4):
        energy[k] = 0.0
    times[0] = 0.0; times[1] = 0.0
    l = p[16]
    T = h * nsteps
    et = np.zeros(4)
    for step in range(nsteps):
        if step % nsub == 0:
            samples[step // nsub, :] = x
        i = 2 * step
        for r in range(tab.shape[0]):
            ca[r] = tab[r, i]; cb[r] = tab[r, i + 1]; cc[r] = tab[r, i + 2]
        e0 = p[0] * x[0] + x[1] - p[1] * x[3] - x[4] - ca[1]
        r0 = _region(e0, l)
        for k in range(4):
            et[k] = 0.0
        _rk4(x, ph, p, ca, cb, cc, T2, var, r0, h, xn, pn, et, ws)
        e1 = p[0] * xn[0] + xn[1] - p[1] * xn[3] - xn[4] - cc[1]
        r1 = _region(e1, l)
        if r1 == r0:
            for k in range(4):
                energy[k] += et[k]
            if r0 == 0:
                times[0] += h
            elif r0 == -1:
                times[1] += h
        else:
            # the backlash boundary is crossed inside the step: locate it and split the step
            if r0 == 1 or (r0 == 0 and r1 == 1):
                bnd = l
            else:
                bnd = -l
            rb = r1 if abs(r1 - r0) == 1 else 0
            d0 = _edot(x, p, ca) * h
            d1 = _edot(xn, p, cc) * h
            lo = 0.0
            hi = 1.0
            f_lo = e0 - bnd
            for it in range(60):
                s = 0.5 * (lo + hi)
                s2 = s * s
                s3 = s2 * s
                es = (2 * s3 - 3 * s2 + 1) * e0 + (s3 - 2 * s2 + s) * d0 + (-2 * s3 + 3 * s2) * e1 + (s3 - s2) * d1
                if (es - bnd) * f_lo > 0:
                    lo = s
                else:
                    hi = s
            th = 0.5 * (lo + hi)
            ha = th * h
            hb = h - ha
            t0 = (step * h) / T
            _coef(t0 + 0.5 * ha / T, p, tab, harm, c0)
            _coef(t0 + ha / T, p, tab, harm, c1)
            _coef(t0 + (ha + 0.5 * hb) / T, p, tab, harm, c2)
            _rk4(x, ph, p, ca, c0, c1, T2, var, r0, ha, xa, pa, energy, ws)
            _rk4(xa, pa, p, c1, c2, cc, T2, var, rb, hb, xn, pn, energy, ws)
            if r0 == 0:
                times[0] += ha
            elif r0 == -1:
                times[1] += ha
            if rb == 0:
                times[0] += hb
            elif rb == -1:
                times[1] += hb
        for k in range(12):
            x[k] = xn[k]
        if var:
            for a in range(12):
                for b in range(13):
                    ph[a, b] = pn[a, b]
    if var:
        for a in range(12):
            for b in range(13):
                phi[a, b] = ph[a, b]
    return x


# ----------------------------------------------------------------------------- set-up

def mesh_force_residual(wm_new, wm_old) -> float:
    """Eq. (12): sum |Wm_new - Wm_old| / sum |Wm_new| over the mesh positions of one cycle."""
    a = np.asarray(wm_new, dtype=float)
    b = np.asarray(wm_old, dtype=float)
    den = float(np.sum(np.abs(a)))
    if den == 0.0:
        return 0.0 if not np.any(b) else math.inf
    return float(np.sum(np.abs(a - b)) / den)


def mass_stiffness(cfg: Config, k_mesh: float | None = None):
    """(M, K) of the mean-stiffness linear model (6 x 6), coordinates as in the module doc."""
    g = mesh_geometry(cfg.gear)
    s = cfg.supports
    k0 = mesh_excitation(cfg).k0_n_per_m if k_mesh is None else k_mesh
    M = np.diag([s.j1_kg_m2, s.m1_kg, s.m1_kg, s.j2_kg_m2, s.m2_kg, s.m2_kg])
    gv = np.array([g.rb1_m, 1.0, 0.0, -g.rb2_m, -1.0, 0.0])
    K = np.diag([0.0, s.ky1_n_per_m, s.kx1_n_per_m, 0.0, s.ky2_n_per_m, s.kx2_n_per_m]) + k0 * np.outer(gv, gv)
    return M, K


def damping_matrix(cfg: Config) -> np.ndarray:
    s = cfg.supports
    return np.diag([s.ct1_nms_per_rad, s.cy1_ns_per_m, s.cx1_ns_per_m, s.ct2_nms_per_rad, s.cy2_ns_per_m, s.cx2_ns_per_m])


def modes(cfg: Config) -> np.ndarray:
    """Undamped natural frequencies [Hz] of the mean-stiffness model, ascending, rigid mode left out."""
    from scipy.linalg import eigh
    M, K = mass_stiffness(cfg)
    lam = eigh(K, M, eigvals_only=True)
    f = np.sqrt(np.clip(lam, 0.0, None)) / (2.0 * math.pi)
    # the rigid rotation has lam = 0 (to round-off): drop the smallest
    return np.sort(f)[1:]


def _params(cfg: Config, friction_x_sign: float, k0: float, e0: float = 0.0) -> np.ndarray:
    g = mesh_geometry(cfg.gear)
    s = cfg.supports
    return np.array([g.rb1_m, g.rb2_m, s.j1_kg_m2, s.m1_kg, s.j2_kg_m2, s.m2_kg,
                     s.ky1_n_per_m, s.kx1_n_per_m, s.ky2_n_per_m, s.kx2_n_per_m,
                     s.cy1_ns_per_m, s.cx1_ns_per_m, s.cy2_ns_per_m, s.cx2_ns_per_m,
                     s.ct1_nms_per_rad, s.ct2_nms_per_rad, cfg.gear.half_backlash_m,
                     cfg.operating.torque_nm, float(friction_x_sign), k0, cfg.operating.mesh_frequency_hz, e0], dtype=float)


def _pair_friction(cfg: Config, lubrication: PairLubrication | None, tau: np.ndarray):
    """Per-pair (cm, Fs, Fr, R1, R2) on tau (n_pairs, len(tau)), zero for pairs out of contact."""
    g = mesh_geometry(cfg.gear)
    s, inc = g.pair_positions(tau)
    R1 = np.where(inc, g.r1_at(s), 0.0)
    R2 = np.where(inc, g.r2_at(s), 0.0)
    if lubrication is None:
        z = np.zeros_like(s)
        return z, z, z, R1, R2, inc
    ep = lubrication.engagement_position
    sc = np.clip(s, ep[0], ep[-1])  # pairs in contact beyond the last EHL node hold its value
    cm, fs, fr = lubrication.at(sc)
    return np.where(inc, cm, 0.0), np.where(inc, fs, 0.0), np.where(inc, fr, 0.0), R1, R2, inc


def _tables(cfg: Config, exc: MeshExcitationSeries, lubrication, nsteps: int) -> np.ndarray:
    """Coefficients at the RK4 half steps tau_i = i / (2 nsteps), i = 0..2 nsteps."""
    fm = cfg.operating.mesh_frequency_hz
    tau = np.arange(2 * nsteps + 1) / (2.0 * nsteps)
    tab = np.zeros((NTAB, tau.size))
    tab[0] = exc.stiffness(tau)
    tab[1] = exc.static_te(tau)
    tab[2] = exc.stiffness_dtau(tau) * fm
    tab[3] = exc.static_te_dtau(tau) * fm
    cm, fs, fr, R1, R2, _ = _pair_friction(cfg, lubrication, tau % 1.0)
    tab[4] = cm.sum(0)
    tab[5] = (R1 * cm).sum(0)
    tab[6] = (R2 * cm).sum(0)
    tab[7] = (R1 * R1 * cm).sum(0)
    tab[8] = (R1 * R2 * cm).sum(0)
    tab[9] = (R2 * R2 * cm).sum(0)
    tab[10] = (fs - fr).sum(0)
    tab[11] = (fs + fr).sum(0)
    tab[12] = ((fs - fr) * R1).sum(0)
    tab[13] = ((fs + fr) * R2).sum(0)
    return tab


def steps_per_cycle(cfg: Config, steps_per_mode_period: int = 128, min_steps: int = 512) -> tuple[int, int]:
    """(nsteps, nsub): RK4 steps per mesh period and steps between output positions."""
    n = cfg.dynamics.positions_per_cycle
    fmax = float(modes(cfg)[-1])
    need = max(min_steps, int(math.ceil(steps_per_mode_period * fmax / cfg.operating.mesh_frequency_hz)))
    nsub = max(1, int(math.ceil(need / n)))
    return n * nsub, nsub


# ----------------------------------------------------------------------------- linear reference

def linear_response(cfg: Config, parametric: bool = True):
    """Periodic response of the linearised time-invariant system (km = k0, no separation):
    returns (x0 (12,), harmonics Q (nh, 6) complex) with q(t) = q_static + Re sum_q Q_q e^{i q wm t}.
    Forcing: k0 eps_s(t) through the mesh and, if parametric, -(km(t) - k0) delta_static (first order).
    With kq = 0 this is the exact steady state of Eq. (11) as long as the teeth stay in contact."""
    exc = mesh_excitation(cfg)
    g = mesh_geometry(cfg.gear)
    M, K = mass_stiffness(cfg, exc.k0_n_per_m)
    C = damping_matrix(cfg)
    gv = np.array([g.rb1_m, 1.0, 0.0, -g.rb2_m, -1.0, 0.0])
    T1 = cfg.operating.torque_nm
    T2 = T1 * g.rb2_m / g.rb1_m
    k0 = exc.k0_n_per_m
    l = cfg.gear.half_backlash_m
    f0 = np.array([T1, 0, 0, -T2, 0, 0]) + k0 * (l + exc.e0_m) * gv
    # static solution with gauge th1 = 0
    qs = np.zeros(6)
    qs[1:] = np.linalg.lstsq(K[:, 1:], f0, rcond=None)[0]
    d0 = (gv @ qs) - l - exc.e0_m
    wm = 2.0 * math.pi * cfg.operating.mesh_frequency_hz
    nh = max(len(exc.eq_m), len(exc.kq_n_per_m))
    Q = np.zeros((nh, 6), complex)
    for q in range(1, nh + 1):
        F = np.zeros(6, complex)
        if q <= len(exc.eq_m):
            F += k0 * exc.eq_m[q - 1] * np.exp(1j * exc.psi_rad[q - 1]) * gv
        if parametric and q <= len(exc.kq_n_per_m):
            F -= exc.kq_n_per_m[q - 1] * np.exp(1j * exc.phi_rad[q - 1]) * d0 * gv
        w = q * wm
        Q[q - 1] = np.linalg.solve(K - w * w * M + 1j * w * C, F)
    qt0 = qs + Q.real.sum(0)
    vt0 = (1j * wm * np.arange(1, nh + 1)[:, None] * Q).real.sum(0)
    # re-gauge th1(0) = 0 along the rigid rotation (th1, th2) ~ (r2, r1)
    c = qt0[0] / g.rb2_m
    qt0[0] -= c * g.rb2_m
    qt0[3] -= c * g.rb1_m
    return np.concatenate([qt0, vt0]), Q


# ----------------------------------------------------------------------------- result

@dataclass(frozen=True)
class DynamicsResult:
    """Periodic steady state of Eq. (11) over one mesh cycle at cycle positions tau_k = k / n."""
    cycle_position: np.ndarray      # tau_k (n,)
    time_s: np.ndarray              # tau_k / fm
    mesh_frequency_hz: float
    dte_m: np.ndarray               # eps_d = r1 th1 + y1 - r2 th2 - y2 (includes the mean: l + W/km + eps_s)
    static_te_m: np.ndarray         # eps_s(tau)
    mesh_stiffness_n_per_m: np.ndarray
    mesh_deflection_m: np.ndarray   # delta (Eq. 2)
    mesh_force_n: np.ndarray        # Wm = km delta
    static_tooth_force_n: np.ndarray  # W_T^s (n_pairs, n)
    tooth_force_n: np.ndarray       # W_T = W_T^s Wm / Wm^s (Eq. 3), (n_pairs, n)
    pair_in_contact: np.ndarray     # (n_pairs, n) bool, geometric contact (s = tau + j < contact ratio)
    fbx1_n: np.ndarray
    fby1_n: np.ndarray
    fbx2_n: np.ndarray
    fby2_n: np.ndarray
    state: np.ndarray               # (n, 12) [th1, y1, x1, th2, y2, x2, velocities]
    contact_loss: float             # fraction of the cycle with the teeth apart (|eps_d - eps_s| <= l)
    back_contact: float             # fraction with back-side contact (eps_d - eps_s < -l)
    harmonics: dict                 # name -> amplitudes A_q, q = 1..Q
    phases: dict                    # name -> phases (cosine form)
    rms: dict                       # dte_rms_m, fby_rms_n, fbx_rms_n (pinion), fby2_rms_n, fbx2_rms_n; Q
    initial_state: np.ndarray       # (13,): x(0) and T2, restart data for solve_periodic
    load_torque_nm: float           # T2 holding the nominal speed
    converged: bool
    iterations: int                 # Newton iterations (total, including restarts)
    residual: float                 # scaled periodicity residual
    floquet_multiplier_max: float   # largest |mu| of the monodromy matrix (rigid rotation excluded)
    stable: bool
    steps_per_cycle: int
    transient_periods: int          # periods integrated forward (0 if Newton converged directly)
    energy_j: dict                  # integrals over one cycle: mesh_input, torque, friction, dissipated
    cm_max_ns_per_m: float
    friction_x_sign: float
    attractor_period: int = 1       # 1: the orbit is the attractor; m > 1: the time integration settled on a
                                    # period-m (subharmonic) response and the period-1 orbit reported is unstable;
                                    # 0: no periodic attractor found within the transient budget
    attractor_rms: dict | None = None  # period-m attractor (m > 1): rms over m periods (all harmonics of fm/m up to
                                       # Q fm, and mesh harmonics only), its contact loss; None otherwise
    method: str = "shooting-newton-rk4"

    def summary(self) -> dict:
        return {
            "converged": bool(self.converged), "iterations": int(self.iterations),
            "residual": float(self.residual), "residual_kind": "periodicity (scaled)",
            "dte_rms_m": float(self.rms["dte_rms_m"]), "fby_rms_n": float(self.rms["fby_rms_n"]),
            "fbx_rms_n": float(self.rms["fbx_rms_n"]), "fby2_rms_n": float(self.rms["fby2_rms_n"]),
            "fbx2_rms_n": float(self.rms["fbx2_rms_n"]), "harmonics": int(self.rms["harmonics"]),
            "cm_max_ns_per_m": float(self.cm_max_ns_per_m), "contact_loss": float(self.contact_loss),
            "back_contact": float(self.back_contact), "stable": bool(self.stable),
            "floquet_multiplier_max": float(self.floquet_multiplier_max),
            "attractor_period": int(self.attractor_period),
            **({f"attractor_{k}": v for k, v in self.attractor_rms.items() if k != "period"} if self.attractor_rms else {}),
            "mesh_frequency_hz": float(self.mesh_frequency_hz), "coupled": False,
        }


def _scales(cfg: Config, exc: MeshExcitationSeries) -> np.ndarray:
    g = mesh_geometry(cfg.gear)
    a = max(cfg.operating.torque_nm / g.rb1_m / exc.k0_n_per_m, 1e-9)
    wm = 2.0 * math.pi * cfg.operating.mesh_frequency_hz
    pos = np.array([a / g.rb1_m, a, a, a / g.rb2_m, a, a])
    return np.concatenate([pos, pos * wm])


def _floquet_max(phi: np.ndarray) -> float:
    mu = np.linalg.eigvals(phi[:, :12])
    # the rigid rotation position gives mu = 1 exactly: drop the multiplier nearest to 1
    k = int(np.argmin(np.abs(mu - 1.0)))
    mu = np.delete(mu, k)
    return float(np.max(np.abs(mu))) if mu.size else 0.0


def solve_periodic(cfg: Config, lubrication: PairLubrication | None = None, initial_state=None, *,
                   steps_per_mode_period: int = 128, min_steps: int = 512, max_iterations: int = 40,
                   first_attempt_iterations: int = 20,
                   max_transient_periods: int = 2000, friction_x_sign: float | None = None,
                   raise_on_failure: bool = False) -> DynamicsResult:
    """Periodic steady state of Eq. (11) at cfg.operating (see the module doc for the method).

    lubrication: per-pair cm, Fs, Fr along the engagement (None = uncoupled, all zero).
    initial_state: a previous DynamicsResult, its .initial_state (13: x0 and T2) or a 12-state;
    None starts from the linearised time-invariant response.
    friction_x_sign: None takes cfg.dynamics.friction_x_forcing ("printed" = +1, "consistent" = -1)."""
    if friction_x_sign is None:
        friction_x_sign = 1.0 if cfg.dynamics.friction_x_forcing == "printed" else -1.0
    if friction_x_sign not in (1.0, -1.0):
        raise InputError("friction_x_sign", friction_x_sign, "+1 (Eq. 11 as printed) or -1")
    geom = mesh_geometry(cfg.gear)
    exc = mesh_excitation(cfg)
    n = cfg.dynamics.positions_per_cycle
    Q = cfg.dynamics.harmonics
    if 2 * Q + 1 > n:
        raise InputError("dynamics.harmonics", Q, f"[1, {(n - 1) // 2}] for {n} positions per cycle")
    fm = cfg.operating.mesh_frequency_hz
    T = 1.0 / fm
    nsteps, nsub = steps_per_cycle(cfg, steps_per_mode_period, min_steps)
    h = T / nsteps
    p = _params(cfg, friction_x_sign, exc.k0_n_per_m, exc.e0_m)
    harm = np.ascontiguousarray(np.array([exc.kq_n_per_m, exc.phi_rad, exc.eq_m, exc.psi_rad], dtype=float))
    tab = _tables(cfg, exc, lubrication, nsteps)
    scale = _scales(cfg, exc)
    tol = cfg.dynamics.tolerance
    T2_nom = cfg.operating.torque_nm * geom.rb2_m / geom.rb1_m

    if initial_state is None:
        x0 = linear_response(cfg)[0]
        T2 = T2_nom
    else:
        z = np.asarray(getattr(initial_state, "initial_state", initial_state), dtype=float).ravel()
        if z.size not in (12, 13) or not np.all(np.isfinite(z)):
            raise InputError("initial_state", f"shape {z.shape}", "12 states (+ T2) of finite numbers")
        x0 = z[:12].copy()
        T2 = float(z[12]) if z.size == 13 else T2_nom
        # gauge th1(0) = 0 along the rigid rotation
        c = x0[0] / geom.rb2_m
        x0[0] -= c * geom.rb2_m
        x0[3] -= c * geom.rb1_m

    samples = np.zeros((n, 12))
    phi = np.zeros((12, 13))
    energy = np.zeros(4)
    counts = np.zeros(2)

    def newton(x0, T2, iters_left):
        """Damped Newton on R = x(T) - x0; returns (x0, T2, converged, iterations, residual, phi)."""
        free = list(range(1, 12))
        it = 0
        res = math.inf
        while it < iters_left:
            xT = _period(x0, T2, p, tab, harm, h, nsteps, nsub, True, samples, phi, energy, counts)
            R = xT - x0
            res = float(np.max(np.abs(R) / scale))
            if not np.isfinite(res):
                return x0, T2, False, it, res, phi
            if res < tol:
                return x0, T2, True, it, res, phi
            J = np.empty((12, 12))
            J[:, :11] = phi[:, free] - np.eye(12)[:, free]
            J[:, 11] = phi[:, 12]
            Js = J * np.concatenate([scale[1:], [max(abs(T2_nom), 1.0)]])[None, :] / scale[:, None]
            try:
                dz = np.linalg.solve(Js, -R / scale)
            except np.linalg.LinAlgError:
                return x0, T2, False, it, res, phi
            dz = dz * np.concatenate([scale[1:], [max(abs(T2_nom), 1.0)]])
            # damping: limit the step to a few static deflections (scaled)
            step = float(np.max(np.abs(dz[:11]) / scale[1:]))
            lam = 1.0 if step < 5.0 else 5.0 / step
            x0 = x0.copy()
            x0[1:] += lam * dz[:11]
            T2 = T2 + lam * dz[11]
            it += 1
        xT = _period(x0, T2, p, tab, harm, h, nsteps, nsub, True, samples, phi, energy, counts)
        res = float(np.max(np.abs(xT - x0) / scale))
        return x0, T2, res < tol, it, res, phi

    total_it = 0
    transient = 0
    attractor = 1
    attractor_rms = None
    x0n, T2n, ok, it, res, phi = newton(x0, T2, first_attempt_iterations)
    total_it += it
    fl = _floquet_max(phi) if ok else math.inf
    if not ok or fl > 1.0 + 1e-9:
        attractor = 0
        # integrate forward (physical transient) from the start guess, then Newton again
        xt = x0.copy()
        dummy = np.zeros((12, 13))
        last = [xt.copy()]
        for k in range(max_transient_periods):
            xt = _period(xt, T2, p, tab, harm, h, nsteps, nsub, False, samples, dummy, energy, counts)
            transient += 1
            # the rigid rotation may drift: re-gauge th1 = 0
            c = xt[0] / geom.rb2_m
            xt[0] -= c * geom.rb2_m
            xt[3] -= c * geom.rb1_m
            last = (last + [xt.copy()])[-5:]
            if k > 10:
                found = 0
                for mper in range(1, min(4, len(last) - 1) + 1):
                    if float(np.max(np.abs(last[-1] - last[-1 - mper]) / scale)) < 1e-7:
                        found = mper
                        break
                if found:
                    attractor = found
                    break
        if attractor > 1:
            attractor_rms = _attractor_rms(cfg, geom, xt, T2, p, tab, harm, h, nsteps, nsub, attractor)
        x0n, T2n, ok, it, res, phi = newton(xt, T2, max_iterations)
        total_it += it
        fl = _floquet_max(phi) if ok else math.inf
    if not ok and raise_on_failure:
        raise ConvergenceError(f"periodic steady state at fm = {fm:g} Hz", res, f"{total_it} Newton iterations")
    # final pass: samples, energy and contact counts of the periodic orbit
    _period(x0n, T2n, p, tab, harm, h, nsteps, nsub, False, samples, np.zeros((12, 13)), energy, counts)
    return _assemble(cfg, geom, exc, lubrication, samples.copy(), x0n, T2n, ok, total_it, res, fl,
                     nsteps, transient, energy.copy(), counts.copy(), friction_x_sign, attractor,
                     attractor_rms)


def _attractor_rms(cfg, geom, x, T2, p, tab, harm, h, nsteps, nsub, m):
    """rms of a period-m attractor over m mesh periods: all harmonics of fm/m up to Q fm (subharmonics
    included) and the mesh harmonics alone; contact-loss fraction on the attractor."""
    n = cfg.dynamics.positions_per_cycle
    Q = cfg.dynamics.harmonics
    s = cfg.supports
    st = np.zeros((m * n, 12))
    smp = np.zeros((n, 12))
    en = np.zeros(4)
    tm = np.zeros(2)
    apart = 0.0
    for k in range(m):
        x = _period(x, T2, p, tab, harm, h, nsteps, nsub, False, smp, np.zeros((12, 13)), en, tm)
        st[k * n:(k + 1) * n] = smp
        apart += tm[0]
    sig = {"dte_rms_m": geom.rb1_m * st[:, 0] + st[:, 1] - geom.rb2_m * st[:, 3] - st[:, 4],
           "fby_rms_n": s.ky1_n_per_m * st[:, 1] + s.cy1_ns_per_m * st[:, 7],
           "fbx_rms_n": s.kx1_n_per_m * st[:, 2] + s.cx1_ns_per_m * st[:, 8]}
    out = {"period": int(m), "contact_loss": float(apart * cfg.operating.mesh_frequency_hz / m)}
    for k, v in sig.items():
        X = np.fft.rfft(v) / v.size
        a = 2.0 * np.abs(X[1:Q * m + 1])
        out[k] = float(np.sqrt((a ** 2).sum()))
        out["mesh_harmonics_" + k] = float(np.sqrt((a[m - 1::m] ** 2).sum()))
    return out


def _assemble(cfg, geom, exc, lubrication, st, x0, T2, ok, iters, res, fl, nsteps, transient, energy, counts, xsign,
              attractor, attractor_rms=None):
    n = cfg.dynamics.positions_per_cycle
    Q = cfg.dynamics.harmonics
    fm = cfg.operating.mesh_frequency_hz
    s = cfg.supports
    tau = np.arange(n) / n
    r1, r2 = geom.rb1_m, geom.rb2_m
    dte = r1 * st[:, 0] + st[:, 1] - r2 * st[:, 3] - st[:, 4]
    eps = exc.static_te(tau)
    km = exc.stiffness(tau)
    e = dte - eps
    l = cfg.gear.half_backlash_m
    delta = np.where(e > l, e - l, np.where(e < -l, e + l, 0.0))
    wm = km * delta
    wts = quasi_static_tooth_loads(cfg, tau)
    wms = cfg.operating.torque_nm / r1
    wt = wts * (wm / wms)[None, :]
    _, inc = geom.pair_positions(tau)
    fby1 = s.ky1_n_per_m * st[:, 1] + s.cy1_ns_per_m * st[:, 7]
    fbx1 = s.kx1_n_per_m * st[:, 2] + s.cx1_ns_per_m * st[:, 8]
    fby2 = s.ky2_n_per_m * st[:, 4] + s.cy2_ns_per_m * st[:, 10]
    fbx2 = s.kx2_n_per_m * st[:, 5] + s.cx2_ns_per_m * st[:, 11]
    sig = {"dte_m": dte, "fby1_n": fby1, "fbx1_n": fbx1, "fby2_n": fby2, "fbx2_n": fbx2, "mesh_force_n": wm}
    amps = {k: harmonic_amplitudes(v, Q) for k, v in sig.items()}
    phs = {k: harmonic_phases(v, Q) for k, v in sig.items()}
    rms = {"dte_rms_m": float(np.sqrt((amps["dte_m"] ** 2).sum())),
           "fby_rms_n": float(np.sqrt((amps["fby1_n"] ** 2).sum())),
           "fbx_rms_n": float(np.sqrt((amps["fbx1_n"] ** 2).sum())),
           "fby2_rms_n": float(np.sqrt((amps["fby2_n"] ** 2).sum())),
           "fbx2_rms_n": float(np.sqrt((amps["fbx2_n"] ** 2).sum())),
           "mesh_force_rms_n": float(np.sqrt((amps["mesh_force_n"] ** 2).sum())), "harmonics": Q}
    cmax = 0.0
    if lubrication is not None and lubrication.mesh_damping_ns_per_m.size:
        cmax = float(np.max(lubrication.mesh_damping_ns_per_m))
    return DynamicsResult(
        cycle_position=tau, time_s=tau / fm, mesh_frequency_hz=fm, dte_m=dte, static_te_m=eps,
        mesh_stiffness_n_per_m=km, mesh_deflection_m=delta, mesh_force_n=wm, static_tooth_force_n=wts,
        tooth_force_n=wt, pair_in_contact=inc, fbx1_n=fbx1, fby1_n=fby1, fbx2_n=fbx2, fby2_n=fby2,
        state=st, contact_loss=float(counts[0]) * fm, back_contact=float(counts[1]) * fm,
        harmonics=amps, phases=phs, rms=rms, initial_state=np.concatenate([x0, [T2]]), load_torque_nm=float(T2),
        converged=bool(ok), iterations=int(iters), residual=float(res), floquet_multiplier_max=float(fl),
        stable=bool(ok and fl < 1.0), steps_per_cycle=int(nsteps), transient_periods=int(transient),
        energy_j={"mesh_input": float(energy[0]), "torque": float(energy[1]), "friction": float(energy[2]),
                  "dissipated": float(energy[3])},
        cm_max_ns_per_m=cmax, friction_x_sign=float(xsign),
        attractor_period=int(1 if (ok and fl < 1.0) else attractor),
        attractor_rms=attractor_rms if not (ok and fl < 1.0) else None)


def pair_kinematics(cfg: Config, result: DynamicsResult) -> PairKinematics:
    """One engagement (s = 0, 1/n, ... < contact ratio) rebuilt from the periodic state: W_T, R1, R2,
    u1, u2 (Eq. 4: u_j = R_j w_j + R_j dth_j/dt - dx_j/dt) and the kinematic velocities R_j w_j.
    The drive-flank load is W_T clipped at 0 (back-side contact loads the other flank)."""
    g = mesh_geometry(cfg.gear)
    n = result.cycle_position.size
    m = int(math.ceil(g.contact_ratio * n - 1e-9))
    i = np.arange(m)
    s = i / n
    j = i // n
    k = i % n
    fm = result.mesh_frequency_hz
    w1 = 2.0 * math.pi * fm / g.teeth_pinion
    w2 = w1 * g.teeth_pinion / g.teeth_gear
    R1 = g.r1_at(s)
    R2 = g.r2_at(s)
    st = result.state
    u1k = R1 * w1
    u2k = R2 * w2
    u1 = u1k + R1 * st[k, 6] - st[k, 8]
    u2 = u2k + R2 * st[k, 9] - st[k, 11]
    load = np.clip(result.tooth_force_n[j, k], 0.0, None)
    return PairKinematics(engagement_position=s, mesh_frequency_hz=fm, load_n=load, r1_m=R1, r2_m=R2,
                          u1_m_s=u1, u2_m_s=u2, u1_kinematic_m_s=u1k, u2_kinematic_m_s=u2k,
                          face_width_m=cfg.gear.face_width_m)
