"""The numba options of the EHL kernels, in one place."""
from __future__ import annotations

import numba as nb


def kernel(**options):
    """numba.njit for an EHL kernel: cached, and with numpy's error model. Under numba's default
    (Python's) model every float division carries a zero test and an exception branch, which keeps the
    loops around it from vectorising; with numpy's a division by zero gives inf or nan (a Newton
    iterate then fails its tests, as with any non-finite value). The kernels test the divisors that
    can be zero (band_factor's pivot, GMRES's norms). Measured: the rough step kernel 1.05x on
    captured calls, the same results bit for bit (docs/performance.md)."""
    return nb.njit(cache=True, error_model="numpy", **options)
