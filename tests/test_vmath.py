"""The field kernels' exp and log (core/ehl/vmath.py) against numpy's."""
import math

import numba as nb
import numpy as np

from tribodyn.core.config import Config
from tribodyn.core.ehl.fields import Lub
from tribodyn.core.ehl.vmath import exp_v, log_v
from tribodyn.core.lubricant import ROELANDS_LN_ETA_INF


@nb.njit(cache=True)
def _exp_all(x, out):
    for i in range(x.shape[0]):      # the loop form the kernels use (vector code)
        out[i] = exp_v(x[i])


@nb.njit(cache=True)
def _log_all(x, out):
    for i in range(x.shape[0]):
        out[i] = log_v(x[i])


def ulps(a, ref):
    return np.abs(a - ref) / np.spacing(np.abs(ref))


def test_exp_is_within_two_ulp_of_numpy_over_the_double_range():
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.uniform(-40.0, 60.0, 100_000),        # the viscosity exponents' range and beyond
                        rng.uniform(-1e-3, 1e-3, 10_000),          # near 0, where e^x - 1 is small
                        np.linspace(-708.0, 709.0, 20_001),        # every binade of the result
                        np.arange(-1000, 1001) * math.log(2.0),     # the reduction's boundaries
                        (np.arange(-1000, 1000) + 0.5) * math.log(2.0), [0.0, -0.0]])
    out = np.empty_like(x)
    _exp_all(x, out)
    # measured 1 ulp at most; 2 asserted: numpy's exp may differ from the exact value by its own last bit
    assert ulps(out, np.exp(x)).max() <= 2.0
    assert _scalar_exp(0.0) == 1.0


def _scalar_exp(x):
    out = np.empty(1)
    _exp_all(np.array([x]), out)
    return out[0]


def test_exp_outside_its_range_is_clamped_and_nan_stays_nan():
    out = np.empty(4)
    _exp_all(np.array([-800.0, 800.0, np.nan, 709.0]), out)
    # below -708 and above 709 the documented clamp, not garbage exponent bits
    assert out[0] == _scalar_exp(-708.0) and 0.0 < out[0] < 1e-307
    assert out[1] == out[3] and np.isfinite(out[1]) and out[1] > 8e307
    assert np.isnan(out[2])


def test_log_is_within_three_ulp_of_numpy_for_positive_normal_numbers():
    rng = np.random.default_rng(4)
    x = np.concatenate([rng.uniform(1.0, 30.0, 100_000),              # 1 + p / p0 in the viscosity
                        1.0 + rng.uniform(0.0, 1e-6, 10_000),           # just above 1 (the inlet)
                        np.exp(rng.uniform(-700.0, 700.0, 20_000)),     # every binade
                        np.sqrt(2.0) * (1.0 + np.array([-2e-16, 0.0, 2e-16])),   # the mantissa's split point
                        2.0 ** np.arange(-1000.0, 1001.0)])
    out = np.empty_like(x)
    _log_all(x, out)
    ref = np.log(x)
    nz = ref != 0.0
    # measured 2 ulp at most; 3 asserted (numpy's own last bit, as for exp)
    assert ulps(out[nz], ref[nz]).max() <= 3.0
    # log 1 is exactly 0, and a power of two is k ln 2 to round-off
    one = np.empty(1)
    _log_all(np.array([1.0]), one)
    assert one[0] == 0.0
    k = np.arange(-1000.0, 1001.0)
    assert np.max(np.abs(out[-k.size:] - k * math.log(2.0)) / np.maximum(np.abs(k) * math.log(2.0), 1e-300)) <= 4e-16


def test_the_roelands_viscosity_through_exp_v_and_log_v_matches_numpy():
    # the composition the field kernel evaluates, eta0 exp(ln_term ((1 + p / p0)^Z - 1)), over 0-4 GPa:
    # the example oil, and a viscous oil (0.1 Pa s, alpha 22 GPa^-1: Z 0.585) whose exponent reaches 37
    lub = Lub.of(Config().lubricant_state())
    viscous_ln = math.log(0.1) + ROELANDS_LN_ETA_INF
    p = np.linspace(0.0, 4e9, 4001)
    for eta0, ln_term, z in ((lub.eta0, lub.ln_term, lub.z), (0.1, viscous_ln, 2.2e-8 * lub.p0 / viscous_ln)):
        q = 1.0 + p / lub.p0
        qz = np.empty_like(q)
        _log_all(q, qz)
        _exp_all(z * qz, qz)
        eta = np.empty_like(q)
        _exp_all(ln_term * (qz - 1.0), eta)
        ref = np.exp(ln_term * (q**z - 1.0))
        # the exponent's relative round-off becomes (exponent) x that in eta: 1e-13 asserted
        assert np.max(np.abs(eta / ref - 1.0)) <= 1e-13
