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


#: 1/13!, 1/12!, ..., 1/2!: e^r = 1 + r + r² (1/2! + r/3! + ...), highest term first
_EXP_SERIES = tuple(1.0 / math.factorial(k) for k in range(13, 1, -1))
#: 1/23, 1/21, ..., 1/3: atanh(s)/s = 1 + z (1/3 + z/5 + ...), z = s², highest first
_ATANH_SERIES = tuple(1.0 / k for k in range(23, 1, -2))


@njit(cache=True, inline="always")
def _horner(x, coefficients):
    """The polynomial with ``coefficients`` (highest power first) at x."""
    p = coefficients[0]
    for c in coefficients[1:]:
        p = p * x + c
    return p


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
    p = _horner(r, _EXP_SERIES) * r * r + r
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
    q = _horner(z, _ATANH_SERIES)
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
