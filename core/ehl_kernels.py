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
