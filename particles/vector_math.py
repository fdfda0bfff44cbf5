"""exp and log of float64 that LLVM vectorises: no call, no branch.

A loop that calls ``math.exp`` or ``math.log`` stays scalar (llvmlite links no
vectorised libm), and each call clobbers every floating-point register.  These are
written in arithmetic, integer operations on the bits and selects only, so a loop
over many values runs them several lanes at a time.  Both are within 1 ulp of the
correctly rounded result in normal ranges (tests/test_vector_math.py), and give the
same bits in a vectorised loop as in a scalar call (no fused multiply-adds: numba
does not allow LLVM to contract).

The integer conversions use the shifter trick (adding 1.5 × 2⁵² puts an integer's
value in a float's low bits) rather than float ↔ int64 conversions, which AVX2 lacks.
"""
from __future__ import annotations

import math

from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

__all__ = ["exp", "log", "power", "float_bits", "bits_float"]


@intrinsic
def float_bits(typingctx, x):
    """The bits of a float64 as an int64 (a reinterpretation, not a conversion)."""
    if x is not types.float64:
        return None

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic
def bits_float(typingctx, bits):
    """The float64 whose bits are the int64 ``bits``."""
    if bits is not types.int64:
        return None

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


_SHIFTER = 6755399441055744.0          # 1.5 × 2⁵²: x + it rounds x to an integer in the low bits
_SHIFTER_BITS = 0x4338000000000000
_LN2_HI = 6.93147180369123816490e-01   # ln 2 in 32 bits (k · it is exact for |k| < 2²⁰)
_LN2_LO = 1.90821492927058770002e-10   # ln 2 − _LN2_HI
_INV_LN2 = 1.44269504088896338700e+00
_EXP_LOW, _EXP_HIGH = -746.0, 710.0    # beyond: 0 and +inf
_MANTISSA = 0x000FFFFFFFFFFFFF
_ONE_BITS = 0x3FF0000000000000
_SQRT2 = 1.4142135623730951
_TINY = 2.2250738585072014e-308         # the smallest normal float64
_TWO52 = 4503599627370496.0


@njit(cache=True, inline="always")
def _two_to(k_bits):
    """2^k for the integer k held as int64, |k| ≤ 1022."""
    return bits_float((k_bits + 1023) << 52)


@njit(cache=True, inline="always")
def exp(x):
    """e^x (0 below −745.2, +inf above 709.8, NaN for NaN)."""
    x = _EXP_HIGH if x > _EXP_HIGH else x          # (NaN passes both selects)
    x = _EXP_LOW if x < _EXP_LOW else x
    t = x * _INV_LN2 + _SHIFTER
    k = t - _SHIFTER                               # x / ln 2 rounded to an integer
    k_bits = float_bits(t) - _SHIFTER_BITS
    r = (x - k * _LN2_HI) - k * _LN2_LO            # |r| ≤ ln 2 / 2
    # e^r by its Taylor series to r¹³/13! (the remainder is below 1e-17 of the sum)
    p = 1.0 / 6227020800.0
    p = p * r + 1.0 / 479001600.0
    p = p * r + 1.0 / 39916800.0
    p = p * r + 1.0 / 3628800.0
    p = p * r + 1.0 / 362880.0
    p = p * r + 1.0 / 40320.0
    p = p * r + 1.0 / 5040.0
    p = p * r + 1.0 / 720.0
    p = p * r + 1.0 / 120.0
    p = p * r + 1.0 / 24.0
    p = p * r + 1.0 / 6.0
    p = p * r + 0.5
    p = p * r * r + r
    # 2^k in two halves, so that results down to the subnormals and up to inf come out
    half = k_bits >> 1
    return (1.0 + p) * _two_to(half) * _two_to(k_bits - half)


@njit(cache=True, inline="always")
def log(x):
    """ln x (−inf at 0, NaN below 0 and for NaN, +inf at +inf)."""
    subnormal = x < _TINY
    y = x * _TWO52 if subnormal else x
    bits = float_bits(y)
    # the exponent as a float, exactly: its biased value in a float's low bits
    biased = bits_float((bits >> 52) | _SHIFTER_BITS) - _SHIFTER
    m = bits_float((bits & _MANTISSA) | _ONE_BITS)          # in [1, 2)
    big = m > _SQRT2
    m = 0.5 * m if big else m                               # in [√½, √2)
    e = biased - (1022.0 if big else 1023.0) - (52.0 if subnormal else 0.0)
    # ln m = 2 atanh(s), s = (m − 1)/(m + 1), |s| ≤ 0.1716: its series to s²³
    f = m - 1.0
    s = f / (m + 1.0)
    z = s * s
    q = 1.0 / 23.0
    q = q * z + 1.0 / 21.0
    q = q * z + 1.0 / 19.0
    q = q * z + 1.0 / 17.0
    q = q * z + 1.0 / 15.0
    q = q * z + 1.0 / 13.0
    q = q * z + 1.0 / 11.0
    q = q * z + 1.0 / 9.0
    q = q * z + 1.0 / 7.0
    q = q * z + 1.0 / 5.0
    q = q * z + 1.0 / 3.0
    # f − s·(f − 2 z q) = 2 s (1 + z q): written so that f, exact, carries the sum
    ln_m = f - s * (f - 2.0 * z * q)
    result = e * _LN2_HI + (e * _LN2_LO + ln_m)
    result = -math.inf if x == 0.0 else result
    result = math.inf if x == math.inf else result
    return math.nan if not x >= 0.0 else result


@njit(cache=True, inline="always")
def power(x, exponent):
    """x^exponent for x ≥ 0 as e^(exponent · ln x) (0 at x = 0 for exponent > 0)."""
    return exp(exponent * log(x))
