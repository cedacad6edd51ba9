"""Classical line-contact formulas: Hertz (dry) and EHL film-thickness regressions.

All SI. A line contact of two cylinders with load w per unit width [N/m], equivalent radius
R = R1 R2 / (R1 + R2) and effective modulus E' = 2 / [(1 - nu1^2)/E1 + (1 - nu2^2)/E2]
(DESIGN §5). Dimensionless groups: U = eta0 ur / (E' R), W = w / (E' R), G = alpha E'.
"""
from __future__ import annotations

import math

import numpy as np


def effective_modulus(e1_pa: float, nu1: float, e2_pa: float | None = None, nu2: float | None = None) -> float:
    """E' = 2 / [(1 - nu1^2)/E1 + (1 - nu2^2)/E2] [Pa]; second body defaults to the first."""
    e2 = e1_pa if e2_pa is None else e2_pa
    n2 = nu1 if nu2 is None else nu2
    return 2.0 / ((1.0 - nu1**2) / e1_pa + (1.0 - n2**2) / e2)


def equivalent_radius(r1_m, r2_m):
    """Req = R1 R2 / (R1 + R2)."""
    r1, r2 = np.asarray(r1_m, dtype=float), np.asarray(r2_m, dtype=float)
    return r1 * r2 / (r1 + r2)


def half_width(w_n_per_m, radius_m, e_prime_pa):
    """Hertz half-width a = sqrt(8 w R / (pi E')) [m]."""
    return np.sqrt(8.0 * np.asarray(w_n_per_m, dtype=float) * np.asarray(radius_m, dtype=float) / (math.pi * e_prime_pa))


def max_pressure(w_n_per_m, radius_m, e_prime_pa):
    """Hertz maximum pressure p_H = 2 w / (pi a) = sqrt(w E' / (2 pi R)) [Pa]."""
    return np.sqrt(np.asarray(w_n_per_m, dtype=float) * e_prime_pa / (2.0 * math.pi * np.asarray(radius_m, dtype=float)))


def pressure_distribution(x_m, w_n_per_m: float, radius_m: float, e_prime_pa: float):
    """Hertz pressure p(x) = p_H sqrt(1 - (x/a)^2) inside |x| < a, 0 outside."""
    a = float(half_width(w_n_per_m, radius_m, e_prime_pa))
    ph = float(max_pressure(w_n_per_m, radius_m, e_prime_pa))
    x = np.asarray(x_m, dtype=float)
    return ph * np.sqrt(np.clip(1.0 - (x / a) ** 2, 0.0, None))


def dimensionless_groups(w_n_per_m: float, radius_m: float, rolling_speed_m_s: float, eta0_pa_s: float,
                         alpha_per_pa: float, e_prime_pa: float) -> tuple[float, float, float]:
    """(U, W, G) = (eta0 ur / (E' R), w / (E' R), alpha E')."""
    er = e_prime_pa * radius_m
    return eta0_pa_s * rolling_speed_m_s / er, w_n_per_m / er, alpha_per_pa * e_prime_pa


def pan_hamrock_film(w_n_per_m: float, radius_m: float, rolling_speed_m_s: float, eta0_pa_s: float,
                     alpha_per_pa: float, e_prime_pa: float) -> tuple[float, float]:
    """Pan & Hamrock (J. Tribol. 111 (1989) 246) isothermal Newtonian line contact:
    Hmin = 1.714 U^0.694 G^0.568 W^-0.128, Hc = 2.922 U^0.692 G^0.470 W^-0.166 (H = h/R).
    Returns (h_central_m, h_min_m)."""
    u, w, g = dimensionless_groups(w_n_per_m, radius_m, rolling_speed_m_s, eta0_pa_s, alpha_per_pa, e_prime_pa)
    hmin = 1.714 * u**0.694 * g**0.568 * w**-0.128
    hc = 2.922 * u**0.692 * g**0.470 * w**-0.166
    return hc * radius_m, hmin * radius_m


def dowson_higginson_film(w_n_per_m: float, radius_m: float, rolling_speed_m_s: float, eta0_pa_s: float,
                          alpha_per_pa: float, e_prime_pa: float) -> float:
    """Dowson-Higginson (1977 form) minimum film: Hmin = 2.65 U^0.70 G^0.54 W^-0.13 (H = h/R) [m]."""
    u, w, g = dimensionless_groups(w_n_per_m, radius_m, rolling_speed_m_s, eta0_pa_s, alpha_per_pa, e_prime_pa)
    return 2.65 * u**0.70 * g**0.54 * w**-0.13 * radius_m
