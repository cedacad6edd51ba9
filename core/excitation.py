"""Mesh excitation: km(tau), eps_s(tau) (Table 2 by default) and the quasi-static load sharing.

Cycle position tau in [0, 1) (tau = t fm mod 1, tau = 0 when a new pair enters at the SAP).

Table 2 (the default, cfg.excitation.source == "table2"), cosine form (DESIGN §1):
    km(tau)    = k0 + sum_q kq cos(2 pi q tau + phi_q)
    eps_s(tau) =      sum_q eq cos(2 pi q tau + psi_q)

Load sharing (`load_sharing`, `quasi_static_tooth_loads`): every tooth pair j in contact at
engagement position s_j = tau + j is a linear spring k_j(s) with an unloaded gap g_j(s) from the
tip relief (10 um linear relief from the pitch point on both gears, measured along the line of
action); all pairs share one approach d (the loaded static transmission error along the LOA):

    W_T^s_j = k_j max(0, d - g_j),   sum_j W_T^s_j = W^s_m = T1 / rb1   (solved exactly for d).

Single-pair stiffness k_j(s): the potential-energy method for involute spur teeth with bending,
shear and axial compression (Yang & Lin, ASME J. Mech. Trans. Autom. Des. 109 (1987) 189-196;
Tian, MSc thesis, U. Alberta 2004), the non-linear-free Hertzian term k_h = pi E L / (4 (1 - nu^2))
(Yang & Lin 1987) and the fillet-foundation compliance of Sainsot, Velex & Duverger (ASME J. Mech.
Des. 126 (2004) 748-752) as used by Chaari, Fakhfakh & Haddar (Eur. J. Mech. A/Solids 28 (2009)
461-468):  1/k = 1/k_h + sum_{gear i} (1/k_b + 1/k_s + 1/k_a + 1/k_f)_i.
The integrals run from the base circle (the root circle of these gears, 70 mm, lies just under
the 70.48 mm base circle; the short radial flank below it is ignored, as in Tian). The fillet
foundation needs the bore radius, which the paper does not give: `bore_radius_m` (default 25 mm,
an assumption; the foundation term is about a fifth of the pair compliance, see
`compare_with_table2`).

With source == "load_sharing" the excitation is taken from this model: km = sum of k_j over the
loaded pairs and eps_s = d - W^s_m / km, so that W/km + eps_s is the model's loaded static TE.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import Config, GearPair
from .errors import InputError
from .geometry import MeshGeometry, mesh_geometry

DEFAULT_BORE_RADIUS_M = 25.0e-3   # assumption (not printed in the paper), used by the fillet-foundation term

# Sainsot et al. (2004) fillet-foundation coefficients [A, B, C, D, E, F] for L*, M*, P*, Q*
_SAINSOT = np.array([
    [-5.574e-5, -1.9986e-3, -2.3015e-4, 4.7702e-3, 0.0271, 6.8045],
    [60.111e-5, 28.100e-3, -83.431e-4, -9.9256e-3, 0.1624, 0.9086],
    [-50.952e-5, 185.50e-3, 0.0538e-4, 53.300e-3, 0.2895, 0.9236],
    [-6.2042e-5, 9.0889e-3, -4.0964e-4, 7.8297e-3, -0.1472, 0.6904],
])


@dataclass(frozen=True)
class MeshExcitationSeries:
    """km and eps_s as Fourier series in the cycle position tau (cosine form)."""
    k0_n_per_m: float
    kq_n_per_m: np.ndarray
    phi_rad: np.ndarray
    eq_m: np.ndarray
    psi_rad: np.ndarray
    source: str = "table2"
    e0_m: float = 0.0            # mean of eps_s (0 for Table 2; the load-sharing model's relief offset)

    def _series(self, tau, amp, ph, deriv: bool):
        tau = np.asarray(tau, dtype=float)
        q = np.arange(1, len(amp) + 1)
        arg = 2.0 * np.pi * q * tau[..., None] + ph
        if deriv:
            return -(amp * 2.0 * np.pi * q * np.sin(arg)).sum(-1)
        return (amp * np.cos(arg)).sum(-1)

    def stiffness(self, tau):
        return self.k0_n_per_m + self._series(tau, self.kq_n_per_m, self.phi_rad, False)

    def stiffness_dtau(self, tau):
        return self._series(tau, self.kq_n_per_m, self.phi_rad, True)

    def static_te(self, tau):
        return self.e0_m + self._series(tau, self.eq_m, self.psi_rad, False)

    def static_te_dtau(self, tau):
        return self._series(tau, self.eq_m, self.psi_rad, True)


def table2_excitation(cfg: Config) -> MeshExcitationSeries:
    e = cfg.excitation
    return MeshExcitationSeries(e.k0_n_per_m, np.array(e.kq_n_per_m), np.array(e.phi_rad),
                                np.array(e.eq_m), np.array(e.psi_rad), "table2")


def mesh_excitation(cfg: Config, harmonics: int = 10, n: int = 2048) -> MeshExcitationSeries:
    """km(tau), eps_s(tau) of the configuration: Table 2 (default) or the load-sharing model
    (cfg.excitation.source == "load_sharing", fitted with `harmonics` cosine terms on n points)."""
    if cfg.excitation.source == "table2":
        return table2_excitation(cfg)
    tau = np.arange(n) / n
    ls = load_sharing(cfg, tau)
    km = ls.loaded_stiffness_n_per_m
    eps = ls.loaded_te_m - ls.mesh_force_n / km
    k0, ka, kp = fourier_cosine(km, harmonics)
    e0, ea, ep = fourier_cosine(eps, harmonics)
    return MeshExcitationSeries(k0, ka, kp, ea, ep, "load_sharing", float(e0))


def mesh_stiffness(tau, exc: MeshExcitationSeries):
    """km(tau) [N/m]."""
    return exc.stiffness(tau)


def static_transmission_error(tau, exc: MeshExcitationSeries):
    """eps_s(tau) [m]."""
    return exc.static_te(tau)


def fourier_cosine(x, harmonics: int):
    """(mean, amplitudes A_q, phases p_q) with x ~ mean + sum A_q cos(2 pi q k/n + p_q), q = 1..harmonics."""
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    X = np.fft.rfft(x, axis=-1) / n
    if harmonics > X.shape[-1] - 1:
        raise InputError("harmonics", harmonics, f"<= {X.shape[-1] - 1} for {n} samples")
    c = X[..., 1:harmonics + 1]
    return X[..., 0].real, 2.0 * np.abs(c), np.angle(c)


# ----------------------------------------------------------------------------- load sharing

def _tooth_compliance(gear: GearPair, rb: float, roll: np.ndarray, z: int, root_radius: float,
                      bore_radius: float, nodes: int = 48) -> np.ndarray:
    """Bending + shear + axial + fillet-foundation compliance [m/N] of one tooth loaded along the
    LOA at roll distance `roll` (= radius of curvature) from its base circle (potential-energy
    method, Tian 2004 / Chaari 2009; foundation: Sainsot et al. 2004)."""
    E, nu, L = gear.youngs_modulus_pa, gear.poisson_ratio, gear.face_width_m
    phi = math.radians(gear.pressure_angle_deg)
    rp = 0.5 * gear.module_m * z
    inv = math.tan(phi) - phi
    a2 = gear.tooth_thickness_m / (2.0 * rp) + inv            # half tooth angle at the base circle
    a1 = roll / rb - a2                                        # angle of the force to the chord normal
    xg, wg = np.polynomial.legendre.leggauss(nodes)
    # alpha from -a1 to a2 for each contact (a1 varies): map Gauss nodes
    lo, hi = -a1[:, None], a2
    al = 0.5 * (hi - lo) * xg[None, :] + 0.5 * (hi + lo)
    w = 0.5 * (hi - lo) * wg[None, :]
    ca1, sa1 = np.cos(a1)[:, None], np.sin(a1)[:, None]
    d = a2 - al
    den = np.sin(al) + d * np.cos(al)
    kb_inv = (3.0 * (1.0 + ca1 * (d * np.sin(al) - np.cos(al))) ** 2 * d * np.cos(al)
              / (2.0 * E * L * den ** 3) * w).sum(1)
    ks_inv = (1.2 * (1.0 + nu) * d * np.cos(al) * ca1 ** 2 / (E * L * den) * w).sum(1)
    ka_inv = (d * np.cos(al) * sa1 ** 2 / (2.0 * E * L * den) * w).sum(1)
    # fillet foundation (Sainsot 2004): theta_f = a2 (radial flank below the base circle), Sf = 2 rf theta_f
    th_f = a2
    h = root_radius / bore_radius
    basis = np.array([1.0 / th_f ** 2, h ** 2, h / th_f, 1.0 / th_f, h, 1.0])
    Ls, Ms, Ps, Qs = _SAINSOT @ basis
    uf = rb / np.cos(a1) - root_radius                         # force line meets the tooth centre line
    sf = 2.0 * root_radius * th_f
    kf_inv = np.cos(a1) ** 2 / (E * L) * (Ls * (uf / sf) ** 2 + Ms * (uf / sf) + Ps * (1.0 + Qs * np.tan(a1) ** 2))
    return np.stack([kb_inv, ks_inv, ka_inv, kf_inv])


def single_pair_stiffness(gear: GearPair, s, geom: MeshGeometry | None = None,
                          bore_radius_m: float = DEFAULT_BORE_RADIUS_M, parts: bool = False):
    """Stiffness [N/m] of one tooth pair along the LOA at engagement positions s (see module doc).
    parts=True also returns the compliance parts {hertz, pinion:[b,s,a,f], gear:[b,s,a,f]}."""
    g = geom or mesh_geometry(gear)
    s = np.atleast_1d(np.asarray(s, dtype=float))
    E, nu, L = gear.youngs_modulus_pa, gear.poisson_ratio, gear.face_width_m
    kh_inv = 4.0 * (1.0 - nu ** 2) / (math.pi * E * L)
    c1 = _tooth_compliance(gear, g.rb1_m, g.r1_at(s), gear.teeth_pinion, 0.5 * gear.root_diameter_pinion_m, bore_radius_m)
    c2 = _tooth_compliance(gear, g.rb2_m, g.r2_at(s), gear.teeth_gear, 0.5 * gear.root_diameter_gear_m, bore_radius_m)
    k = 1.0 / (kh_inv + c1.sum(0) + c2.sum(0))
    if parts:
        return k, {"hertz": kh_inv, "pinion": c1, "gear": c2}
    return k


def tip_relief_gap(gear: GearPair, s, geom: MeshGeometry | None = None):
    """Unloaded separation [m] of a tooth pair at engagement position s from the linear tip relief of
    both gears, starting at the pitch point (relief linear in roll distance, full amount at the tip)."""
    g = geom or mesh_geometry(gear)
    r1 = g.r1_at(s)
    ca = gear.tip_relief_m
    pin = ca * np.clip((r1 - g.r1_pitch_m) / (g.r1_tip_m - g.r1_pitch_m), 0.0, None)
    r2 = g.r2_at(s)
    r2_pitch = g.line_of_action_m - g.r1_pitch_m
    r2_tip = g.line_of_action_m - g.r1_sap_m
    gr = ca * np.clip((r2 - r2_pitch) / (r2_tip - r2_pitch), 0.0, None)
    return pin + gr


@dataclass(frozen=True)
class LoadSharing:
    cycle_position: np.ndarray          # tau (n,)
    pair_in_contact: np.ndarray         # (n_pairs, n) geometric contact
    pair_stiffness_n_per_m: np.ndarray  # k_j(s) (n_pairs, n), 0 outside contact
    pair_gap_m: np.ndarray              # tip-relief gap g_j(s) (n_pairs, n)
    pair_load_n: np.ndarray             # W_T^s (n_pairs, n)
    loaded_te_m: np.ndarray             # d(tau): loaded static TE along the LOA (n,)
    mesh_force_n: float                 # W^s_m = T1 / rb1
    geometric_stiffness_n_per_m: np.ndarray  # sum of k_j over all pairs in geometric contact
    loaded_stiffness_n_per_m: np.ndarray     # sum of k_j over the loaded pairs (tangent stiffness)


def load_sharing(cfg: Config, tau, bore_radius_m: float = DEFAULT_BORE_RADIUS_M,
                 torque_nm: float | None = None) -> LoadSharing:
    """Quasi-static load sharing of the tooth pairs with tip relief (module doc) at cycle positions tau."""
    gear = cfg.gear
    g = mesh_geometry(gear)
    tau = np.atleast_1d(np.asarray(tau, dtype=float))
    s, inc = g.pair_positions(tau)
    k = np.where(inc, single_pair_stiffness(gear, s.ravel(), g, bore_radius_m).reshape(s.shape), 0.0)
    gap = np.where(inc, tip_relief_gap(gear, s, g), np.inf)
    W = (cfg.operating.torque_nm if torque_nm is None else torque_nm) / g.rb1_m
    # exact solution of sum_j k_j max(0, d - g_j) = W: try the m pairs with the smallest gaps
    order = np.argsort(gap, axis=0)
    gs = np.take_along_axis(gap, order, 0)
    ks = np.take_along_axis(k, order, 0)
    d = np.full(tau.shape, np.nan)
    for m in range(1, g.n_pairs + 1):
        kk = ks[:m].sum(0)
        with np.errstate(invalid="ignore"):
            dm = (W + (ks[:m] * np.where(np.isfinite(gs[:m]), gs[:m], 0.0)).sum(0)) / kk
        nxt = gs[m] if m < g.n_pairs else np.full(tau.shape, np.inf)
        ok = np.isnan(d) & np.isfinite(gs[m - 1]) & (dm <= nxt) & (dm >= gs[m - 1])
        d = np.where(ok, dm, d)
    load = np.where(inc, k * np.clip(d[None, :] - gap, 0.0, None), 0.0)
    loaded = load > 0
    return LoadSharing(tau, inc, k, np.where(inc, gap, 0.0), load, d, W, k.sum(0), np.where(loaded, k, 0.0).sum(0))


def quasi_static_tooth_loads(cfg: Config, tau, bore_radius_m: float = DEFAULT_BORE_RADIUS_M) -> np.ndarray:
    """W_T^s [N] of each tooth pair, shape (n_pairs, len(tau)); rows sum to T1 / rb1."""
    return load_sharing(cfg, tau, bore_radius_m).pair_load_n


def compare_with_table2(cfg: Config, n: int = 1024, bore_radius_m: float = DEFAULT_BORE_RADIUS_M) -> dict:
    """Mean and first three harmonics of the load-sharing model's mesh stiffness and loaded static TE
    against Table 2 (km, and W/km + eps_s with the Table 2 series). Amplitudes in N/m and m."""
    tau = np.arange(n) / n
    ls = load_sharing(cfg, tau, bore_radius_m)
    t2 = table2_excitation(cfg)
    km2 = t2.stiffness(tau)
    te2 = ls.mesh_force_n / km2 + t2.static_te(tau)
    out = {}
    for name, x in (("model_geometric_stiffness", ls.geometric_stiffness_n_per_m),
                    ("model_loaded_stiffness", ls.loaded_stiffness_n_per_m), ("table2_stiffness", km2),
                    ("model_loaded_te", ls.loaded_te_m), ("table2_loaded_te", te2)):
        m, a, p = fourier_cosine(x, 3)
        out[name] = {"mean": float(m), "amplitudes": a.tolist(), "phases_rad": p.tolist(),
                     "peak_to_peak": float(x.max() - x.min())}
    return out
