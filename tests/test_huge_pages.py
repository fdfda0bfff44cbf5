"""Large arrays on huge pages (particles.huge_pages): the same arrays, placed otherwise."""
from __future__ import annotations

import gc
import math
import warnings

import numpy as np
import pytest

from particles import huge_pages
from particles.dem import DEM
from particles.species import Species
from particles.timestep import ContactResolutionWarning
from particles.walls import Drum


def _mapped(a: np.ndarray) -> bool:
    base = a
    while isinstance(base, np.ndarray) and base.base is not None:
        base = base.base
    return not isinstance(base, np.ndarray)         # a buffer of a mapping, not numpy's own


def test_large_arrays_start_on_a_huge_page_and_hold_their_values():
    rows = np.random.default_rng(3).permutation(200_000)
    a = np.arange(600_000, dtype=np.float64).reshape(200_000, 3)          # 4.8 MB
    taken = huge_pages.take_rows(a, rows)
    copied = huge_pages.copy(a)
    zeros = huge_pages.zeros((200_000, 3), np.int64)
    assert np.array_equal(taken, a[rows]) and np.array_equal(copied, a) and not zeros.any()
    for out in (taken, copied, zeros):
        assert out.flags.c_contiguous and out.flags.writeable and out.shape == (200_000, 3)
        if huge_pages._ADVICE is not None:
            assert _mapped(out) and out.ctypes.data % huge_pages.HUGE_PAGE == 0
    del a, copied, zeros
    gc.collect()
    taken[-1] = -1.0                                  # the mapping lives as long as the array
    assert taken[-1, 2] == -1.0 and taken[0, 0] == 3 * rows[0]


def test_small_arrays_stay_numpy_arrays():
    small = huge_pages.zeros(1000, np.uint8)
    assert not _mapped(small) and small.shape == (1000,) and small.dtype == np.uint8
    assert huge_pages.empty((0, 3), np.float64).shape == (0, 3)


def test_a_declined_advice_leaves_small_pages(monkeypatch):
    """A kernel that refuses the call (or has none) gives an array all the same."""
    monkeypatch.setattr(huge_pages, "_ADVICE", -12345)          # an advice no kernel knows
    a = huge_pages.zeros((100_000, 3))
    assert a.shape == (100_000, 3) and not a.any()
    monkeypatch.setattr(huge_pages, "_ADVICE", None)
    assert not _mapped(huge_pages.zeros((100_000, 3)))


def test_a_bed_on_huge_pages_steps_to_the_bit_as_on_numpy_arrays(monkeypatch):
    """Every array of the step placed on mapped huge pages (from 4 KB on, so that a small
    bed has them) against plain numpy arrays: the same bits through rebuilds."""
    from coupling.fill import fill_drum
    from tests.test_dem_invariants import sorted_state
    sp = [Species("n3", 3.3e-3, 1140.0, 0.77, 0.4, 5e4), Species("a3", 3.3e-3, 2500.0, 0.77, 0.4, 5e4)]
    drum = Drum(0.05, 0.09, angular_velocity=0.93 * 2 * math.pi)
    st = fill_drum(drum, sp, [150, 150], seed=2)
    runs = []
    for limit in (1 << 62, 4096):
        monkeypatch.setattr(huge_pages, "HUGE_FROM", limit)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ContactResolutionWarning)
            dem = DEM(sp, st.take(np.arange(st.n)), walls=[drum], dt=1e-5)
            dem.step(8000)
        runs.append(dem)
    plain, mapped = runs
    assert not _mapped(plain.state.position) and not _mapped(plain.pairs.history)
    if huge_pages._ADVICE is not None:
        assert _mapped(mapped.state.position) and _mapped(mapped.pairs.history) and _mapped(mapped.force_acc)
    assert plain.n_contacts > 30 and plain.rebuilds > 1
    for x, y in zip(sorted_state(plain), sorted_state(mapped), strict=True):
        assert np.array_equal(x, y)


def test_rows_are_taken_by_index_only():
    with pytest.raises(TypeError, match="integer index array"):
        huge_pages.take_rows(np.zeros((3, 3)), np.array([True, False, True]))
