"""exp and log for the field kernels' loops, in arithmetic that vectorises.

numba lowers np.exp and np.log to one libm call a node; the viscosity loop of kernels.fb_fields (two
exp and one log a node, Roelands) then runs one node at a time. These polynomial versions compile
to vector code inside the loop (measured on that loop, N 1024: 20 -> 8 us). Accuracy against numpy,
tests/test_vmath.py: exp within 1 ulp, log within 2 ulp.
"""
from __future__ import annotations

import math

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from .jit import kernel


@intrinsic
def _float_of_bits(typingctx, bits):
    """The float64 whose IEEE bits are the int64 `bits` (a register move, vectorisable)."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())
    return types.float64(types.int64), codegen


@intrinsic
def _bits_of_float(typingctx, x):
    """The IEEE bits of the float64 x as an int64."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))
    return types.int64(types.float64), codegen


# ln 2 split so that n * LN2_HI is exact for |n| < 2^11 (fdlibm's e_exp.c constants)
LN2_HI = 6.93147180369123816490e-01
LN2_LO = 1.90821492927058770002e-10
INV_LN2 = 1.44269504088896338700e+00
ROUND = 6755399441055744.0      # 1.5 * 2^52: x + ROUND - ROUND rounds x to an integer (|x| < 2^51)
SQRT2 = 1.4142135623730951
EXP_C = tuple(1.0 / math.factorial(k) for k in range(14))      # Taylor to r^13: error < 4e-18 on |r| <= ln2 / 2
# 2 atanh(s) = 2 s + s^3 q(s^2), q's coefficients 2 / (2k + 1) for k = 1..11: error < 1e-18 on |s| <= 0.172
LOG_C = tuple(2.0 / (2 * k + 1) for k in range(1, 12))
MANTISSA = 0x000FFFFFFFFFFFFF
ONE_BITS = 0x3FF0000000000000


@kernel(inline="always")
def _horner(c, x):
    """c[0] + c[1] x + ... + c[-1] x^(len(c) - 1) (Horner; the loop over the constant tuple unrolls)."""
    q = c[len(c) - 1]
    for k in range(len(c) - 2, -1, -1):
        q = q * x + c[k]
    return q


@kernel(inline="always")
def exp_v(x):
    """e^x for finite x (below -708 gives e^-708, above 709 gives e^709; nan gives nan): x = n ln2 + r
    with |r| <= ln2 / 2 (Cody-Waite), e^r by its Taylor polynomial, 2^n from the exponent bits."""
    x = -708.0 if x < -708.0 else (709.0 if x > 709.0 else x)
    nf = (x * INV_LN2 + ROUND) - ROUND
    r = (x - nf * LN2_HI) - nf * LN2_LO
    q = _horner(EXP_C, r)
    return q * _float_of_bits((int(nf) + 1023) << 52)


@kernel(inline="always")
def log_v(x):
    """ln x for positive normal finite x: x = 2^e m with sqrt(1/2) <= m < sqrt(2) (exponent bits),
    ln m = 2 atanh(s), s = (m - 1) / (m + 1), by its series in s^2."""
    b = _bits_of_float(x)
    e = (b >> 52) - 1023
    m = _float_of_bits((b & MANTISSA) | ONE_BITS)
    big = m > SQRT2
    m = 0.5 * m if big else m
    ef = float(e + 1 if big else e)
    s = (m - 1.0) / (m + 1.0)
    s2 = s * s
    q = _horner(LOG_C, s2)
    return ef * LN2_HI + (s * (q * s2) + ef * LN2_LO + 2.0 * s)
