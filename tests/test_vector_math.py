"""particles.vector_math: exp and log in arithmetic, against the C library's."""
import math

import numpy as np
import pytest
from numba import njit

from particles.vector_math import exp, log, power


@njit(cache=True)
def _exp_all(x, out):
    for i in range(x.shape[0]):
        out[i] = exp(x[i])


@njit(cache=True)
def _log_all(x, out):
    for i in range(x.shape[0]):
        out[i] = log(x[i])


@njit(cache=True)
def _exp_one(x):
    return exp(x)


@njit(cache=True)
def _log_one(x):
    return log(x)


def ulps(a, b):
    """|a − b| in units of the last place of b."""
    return np.abs(a - b) / np.spacing(np.abs(b))


def test_exp_is_within_one_ulp_over_its_range():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-708.0, 709.0, 200_000), rng.uniform(-1.0, 1.0, 100_000),
                        rng.uniform(-1e-6, 1e-6, 10_000), [0.0, 1.0, -1.0, 0.5 * math.log(2.0)]])
    out = np.empty_like(x)
    _exp_all(x, out)
    assert ulps(out, np.exp(x)).max() <= 1.0


def test_log_is_within_one_ulp_over_its_range():
    rng = np.random.default_rng(1)
    x = np.concatenate([10.0 ** rng.uniform(-307.0, 308.0, 200_000), rng.uniform(0.5, 2.0, 100_000),
                        1.0 + rng.uniform(-1e-6, 1e-6, 10_000), [1.0, 2.0, math.sqrt(2.0), 0.5]])
    out = np.empty_like(x)
    _log_all(x, out)
    expect = np.log(x)
    err = np.where(expect == 0.0, np.abs(out), ulps(out, expect))
    assert err.max() <= 1.0


@pytest.mark.parametrize("x, expect", [(-800.0, 0.0), (710.0, math.inf), (math.inf, math.inf),
                                       (-math.inf, 0.0), (-745.0, math.exp(-745.0)), (-740.0, math.exp(-740.0))])
def test_exp_at_the_ends(x, expect):
    assert _exp_one(x) == expect


@pytest.mark.parametrize("x, expect", [(0.0, -math.inf), (-0.0, -math.inf), (math.inf, math.inf),
                                       (5e-324, math.log(5e-324)), (1e-310, math.log(1e-310))])
def test_log_at_the_ends(x, expect):
    assert _log_one(x) == pytest.approx(expect, rel=1e-15)


@pytest.mark.parametrize("x", [-1.0, -1e-300, -math.inf, math.nan])
def test_log_of_a_negative_or_nan_is_nan(x):
    assert math.isnan(_log_one(x))


def test_exp_of_nan_is_nan():
    assert math.isnan(_exp_one(math.nan))


def test_a_loop_gives_the_bits_of_single_calls():
    """The vectorised loop and the scalar call agree to the bit (no contraction)."""
    rng = np.random.default_rng(2)
    x = rng.uniform(-50.0, 50.0, 1000)
    out = np.empty_like(x)
    _exp_all(x, out)
    assert all(out[i] == _exp_one(x[i]) for i in range(len(x)))
    y = np.abs(x)
    _log_all(y, out)
    assert all(out[i] == _log_one(y[i]) for i in range(len(y)))


def test_power_matches_pow():
    p = njit(lambda x, a: power(x, a))
    for x in (1e-3, 0.7, 3.0, 250.0, 1e4):
        assert p(x, 0.687) == pytest.approx(x ** 0.687, rel=4e-15)
    assert p(0.0, 0.687) == 0.0
