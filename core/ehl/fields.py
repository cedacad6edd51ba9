"""Discrete model of one time step: lubricant fields, film, the Reynolds residual and its bands,
the Fischer-Burmeister function (docs/ehl.md, "Discretisation" and "Cavitation and contact")."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import LubricantState
from ..lubricant import ROELANDS_LN_ETA_INF
from . import kernels as kern
from .grid import Grid

CONTACT_FILM_M = 5.0e-9          # film below which a node is an asperity contact (reduced Reynolds)
# Fischer-Burmeister: a face passes pressure flow in proportion to the openness of its nodes, 0 at
# h_c, 1 from (1 + open width) h_c; the default open width (ehl.contact_open_width): 1 made Newton
# split fewer steps than narrower bands, 2 gives rough friction at dx 1 um close to dx 0.5 um's and
# takes 11 % fewer Newton iterations (docs/ehl.md, "The contact open width")
OPEN_WIDTH = 2.0

@dataclass
class Lub:
    eta0: float
    ln_term: float
    z: float
    p0: float
    rho0: float
    tau0: float
    mu_b: float

    @staticmethod
    def of(lub: LubricantState) -> "Lub":
        ln_term = math.log(lub.eta0_pa_s) + ROELANDS_LN_ETA_INF
        return Lub(lub.eta0_pa_s, ln_term, lub.alpha_per_pa * lub.roelands_p0_pa / ln_term, lub.roelands_p0_pa,
                    lub.rho0_kg_m3, lub.eyring_stress_pa, lub.boundary_friction)

    def eta(self, p):
        q = 1.0 + np.maximum(p, 0.0) / self.p0
        qz = q**self.z
        eta = self.eta0 * np.exp(self.ln_term * (qz - 1.0))
        dln = self.ln_term * self.z * qz / q / self.p0
        return eta, dln

    def rho(self, p):
        pp = np.maximum(p, 0.0)
        den = 5.9e8 + pp
        return self.rho0 * (5.9e8 + 1.34 * pp) / den, self.rho0 * 0.34 * 5.9e8 / den**2


@dataclass
class Step:
    """Inputs of one time step."""
    w: float          # load per unit width [N/m]
    req: float
    u1: float
    u2: float
    rough: np.ndarray  # S1 + S2 on the grid at this time
    inv_dt: float     # 0: steady
    m_old: np.ndarray | None  # (rho h) at the previous time, same x

    @property
    def ur(self):
        return 0.5 * (self.u1 + self.u2)

    @property
    def us(self):
        return self.u1 - self.u2


class Fields:
    __slots__ = ("h", "rho", "drho", "eta", "dlneta", "etas", "f", "fh", "fp", "contact", "m", "carry", "cav", "theta", "open", "dopen")


def film(p, h0, st: Step, grid: Grid) -> np.ndarray:
    """Film thickness (Eq. 6): h0 + x^2 / 2R + elastic deflection - roughness S1 + S2."""
    x = grid.x
    return h0 + x * x / (2.0 * st.req) + grid.deflect(p) - st.rough


def fields(p, h0, st: Step, grid: Grid, lb: Lub, cav: np.ndarray | None, theta: np.ndarray | None = None,
           open_width: float = OPEN_WIDTH) -> Fields:
    """Film, lubricant properties, flow coefficient and their derivatives for pressure p; cav is the
    cavitated set used for the mass carried through cavitation (active set), or theta the fill
    fraction of every node (complementarity "fischer_burmeister": mass rho theta h, the faces' openness
    reaching 1 at (1 + open_width) h_c)."""
    F = Fields()
    h = film(p, h0, st, grid)
    # lubricant properties at p >= 0 (lb clips); a Fischer-Burmeister iterate may be slightly negative,
    # where they do not depend on p
    rho, drho = lb.rho(p)
    eta, dlneta = lb.eta(p)
    neg = p < 0.0
    if neg.any():
        drho = np.where(neg, 0.0, drho)
        dlneta = np.where(neg, 0.0, dlneta)
    contact = h <= CONTACT_FILM_M
    hp = np.maximum(h, CONTACT_FILM_M)
    s = eta * abs(st.us) / (lb.tau0 * hp)
    s2 = s * s
    sq = np.sqrt(1.0 + s2)
    etas = eta / sq
    # unified Reynolds: the pressure flow vanishes continuously at the contact film,
    # f = rho (h^3 - h_c^3) / (12 eta*) (reduced equation where h <= h_c)
    h3 = hp**3 - CONTACT_FILM_M**3
    c0 = rho / (12.0 * etas)
    f = c0 * h3
    F.h, F.rho, F.drho, F.eta, F.dlneta, F.etas, F.contact = h, rho, drho, eta, dlneta, etas, contact
    F.f = f
    F.fh = np.where(contact, 0.0, c0 * (3.0 * hp * hp - h3 * s2 / ((1.0 + s2) * hp)))
    F.fp = f * (drho / rho - dlneta / (1.0 + s2))
    F.theta = theta
    F.open = F.dopen = None
    if theta is None:
        F.m = rho * h
        F.cav = cav
        F.carry = kern.carried_mass(F.m, rho * CONTACT_FILM_M, cav)
    else:
        # JFO: the node holds rho theta h and passes it on; below the contact film the gap is h_c
        # (an asperity contact holds rho theta h_c; its pressure comes from h = h_c, see solve_fb)
        F.m = rho * theta * hp
        F.carry = F.m
        F.cav = np.zeros(p.shape[0], dtype=bool)
        # openness of the gap: 0 at the contact film, 1 from (1 + open_width) h_c on (smoothstep); a
        # face conducts pressure flow in proportion to the openness of both its nodes, so that a closed
        # asperity contact does not pass lubricant through itself (the arithmetic face mean alone would)
        F.open, F.dopen = smoothstep(h, open_width * CONTACT_FILM_M)
    return F


def transport(a, nodes: float):
    """a carried downstream by `nodes` grid nodes (linear interpolation; the inlet end value held)."""
    if nodes == 0.0:
        return a.copy()
    return kern.transport(np.ascontiguousarray(a, dtype=float), float(nodes))     # numpy.interp's numbers


def smoothstep(h, width):
    """0 at the contact film h_c, 1 from h_c + width on (3 t^2 - 2 t^3), and its derivative in h."""
    t = np.clip((h - CONTACT_FILM_M) / width, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t), 6.0 * t * (1.0 - t) / width


def faces(f, op=None):
    """East and west face flow coefficients: the arithmetic mean (f_i + f_(i+1)) / 2 (Venner &
    Lubrecht). Why not the harmonic mean 2 f_i f_(i+1) / (f_i + f_(i+1)) (no pressure flow next to a
    closed gap): it makes a node's outflow ~ f_i(p_i) (p_(i+1) - p_i), which has a maximum at
    p_i - p_(i+1) = 1/alpha; past it the discrete problem has no nearby solution (measured: Newton
    stalled at the outlet of the 30 C engagement, step 134, where f falls 430x within one cell)."""
    a, b, c = f[:-2], f[1:-1], f[2:]
    if op is None:
        return 0.5 * (b + c), 0.5 * (a + b)
    return 0.5 * (b + c) * op[1:-1] * op[2:], 0.5 * (a + b) * op[:-2] * op[1:-1]




def residual(p, F: Fields, st: Step, dx: float) -> np.ndarray:
    f, m, carry = F.f, F.m, F.carry
    fe, fw = faces(f, F.open)
    R = np.empty_like(p)
    R[0] = p[0]
    R[-1] = p[-1]
    R[1:-1] = (fe * (p[2:] - p[1:-1]) - fw * (p[1:-1] - p[:-2])) / dx**2 - st.ur * (m[1:-1] - carry[:-2]) / dx
    if st.inv_dt:
        R[1:-1] -= (m[1:-1] - st.m_old[1:-1]) * st.inv_dt
    return R


def bands(p, F: Fields, st: Step, dx: float, fixed: np.ndarray):
    """Tridiagonal A_p (d R / d p at fixed h) and A_h (d R / d h) as (sub, diag, sup) rows.
    The carried mass through a cavitated stretch is taken as constant (approximate Newton there)."""
    n = p.shape[0]
    f, fh, fp, rho, drho, h = F.f, F.fh, F.fp, F.rho, F.drho, F.h
    ur, idt = st.ur, st.inv_dt
    dx2 = dx * dx
    ap = np.zeros((3, n))
    ah = np.zeros((3, n))
    i = slice(1, n - 1)
    dpe = (p[2:] - p[1:-1]) / dx2
    dpw = (p[1:-1] - p[:-2]) / dx2
    fe, fw = faces(f, F.open)
    we_i = we_e = ww_w = ww_i = 0.5        # d(face mean) / d(f) of the arithmetic mean
    if F.open is not None:
        op, dop = F.open, F.dopen
        we_i = we_e = 0.5 * op[1:-1] * op[2:]
        ww_w = ww_i = 0.5 * op[:-2] * op[1:-1]
    c = ur / dx + idt
    if F.theta is None:
        up = np.where(F.cav[:-2] | (h[:-2] < CONTACT_FILM_M), 0.0, ur / dx)   # upwind neighbour in full film
        # node 0 (a boundary, always "held") carries its full film m_0 = rho_0 h_0 (carried_mass)
        up[0] = 0.0 if h[0] < CONTACT_FILM_M else ur / dx
    else:
        up = np.full(n - 2, ur / dx)      # JFO: every node carries its own mass rho theta h
    # mass m = rho h (active set) or rho theta max(h, h_c) (JFO): d m / d p = (m / rho) d rho / d p
    th = np.ones(n) if F.theta is None else F.theta * (h > CONTACT_FILM_M)
    mr = F.m / rho
    ap[0, i] = fw / dx2 - ww_w * fp[:-2] * dpw + up * mr[:-2] * drho[:-2]
    ap[1, i] = -(fe + fw) / dx2 + fp[1:-1] * (we_i * dpe - ww_i * dpw) - c * mr[1:-1] * drho[1:-1]
    ap[2, i] = fe / dx2 + we_e * fp[2:] * dpe
    ah[0, i] = -ww_w * fh[:-2] * dpw + up * rho[:-2] * th[:-2]
    ah[1, i] = fh[1:-1] * (we_i * dpe - ww_i * dpw) - c * rho[1:-1] * th[1:-1]
    ah[2, i] = we_e * fh[2:] * dpe
    if F.open is not None:       # the faces' openness factors depend on the gaps of their nodes
        se, sw = 0.5 * (f[1:-1] + f[2:]), 0.5 * (f[:-2] + f[1:-1])
        ah[0, i] -= sw * dop[:-2] * op[1:-1] * dpw
        ah[1, i] += se * dop[1:-1] * op[2:] * dpe - sw * op[:-2] * dop[1:-1] * dpw
        ah[2, i] += se * op[1:-1] * dop[2:] * dpe
    ap[:, fixed] = 0.0
    ah[:, fixed] = 0.0
    ap[1, fixed] = 1.0
    return ap, ah


def theta_bands(F: Fields, st: Step, dx: float):
    """d R_i / d theta_(i-1) and d R_i / d theta_i of the Reynolds rows (fill fractions, JFO)."""
    n = F.h.shape[0]
    c = st.ur / dx + st.inv_dt
    sub = np.zeros(n)
    diag = np.zeros(n)
    up = st.ur / dx
    hm = np.maximum(F.h, CONTACT_FILM_M)
    sub[1:-1] = up * F.rho[:-2] * hm[:-2]
    diag[1:-1] = -c * F.rho[1:-1] * hm[1:-1]
    return sub, diag


def theta_apply(tsub, tdiag, dth):
    """The fill-fraction part of the Reynolds rows' product: A_theta dtheta (see theta_bands)."""
    y = tdiag * dth
    y[1:] += tsub[1:] * dth[:-1]
    return y


def fischer_burmeister(p, theta, p_scale):
    """phi(a, b) = a + b - sqrt(a^2 + b^2) with a = p / p_scale, b = 1 - theta (zero exactly when a >= 0,
    b >= 0, a b = 0: full film, or cavitated at p = 0 with a partly filled gap) and its partial
    derivatives (d phi / d a, d phi / d b), with the usual choice 1 - 1/sqrt(2) at a = b = 0."""
    a = p / p_scale
    b = 1.0 - theta
    r = np.hypot(a, b)
    deg = r == 0.0
    rr = np.where(deg, 1.0, r)
    da = np.where(deg, 1.0 - math.sqrt(0.5), 1.0 - a / rr)
    db = np.where(deg, 1.0 - math.sqrt(0.5), 1.0 - b / rr)
    return a + b - r, da, db


def diag(p, F: Fields, st: Step, dx: float, k0: float) -> np.ndarray:
    """Diagonal of d R / d p (with the self-influence K0 of the deflection), negative."""
    f = F.f
    d = np.full(p.shape[0], -1.0)
    fe, fw = faces(f, F.open)
    c = st.ur / dx + st.inv_dt
    d[1:-1] = -(fe + fw) / dx**2 - c * (F.rho[1:-1] * k0 + F.h[1:-1] * F.drho[1:-1])
    return np.minimum(d, -1e-300)
