"""Large per-particle and per-entry arrays on transparent huge pages.

The step streams some twenty arrays of N or K rows each step.  On 4 KB pages every new
page of a stream is a TLB miss and a page walk, and the hardware prefetchers stop at
each page's end; on 2 MB pages neither happens within a page.  numpy asks the kernel
for huge pages (``madvise(MADV_HUGEPAGE)``) only for arrays of 4 MB and more, so at
100,000 particles an (N, 3) array of 2.4 MB never gets them.  :func:`empty` maps an
array of ``HUGE_FROM`` bytes or more on its own, its start on a 2 MB boundary, asks
for huge pages over its whole 2 MB stretches and leaves its last partial stretch on
small pages (so that no more than a page is resident beyond its bytes).  Smaller arrays,
and systems without the call, get plain numpy arrays: only the speed differs.
"""
from __future__ import annotations

import mmap

import numpy as np

#: the huge page size this placement aims at (x86-64's PMD pages)
HUGE_PAGE = 2 ** 21
#: arrays from this size on are placed on huge pages (one huge page's worth)
HUGE_FROM = HUGE_PAGE
_SMALL_PAGE = mmap.PAGESIZE
_ADVICE = getattr(mmap, "MADV_HUGEPAGE", None)
_NO_ADVICE = getattr(mmap, "MADV_NOHUGEPAGE", None)
_PRIVATE = getattr(mmap, "MAP_PRIVATE", 0) | getattr(mmap, "MAP_ANONYMOUS", 0)


def _mapped(nbytes: int) -> np.ndarray | None:
    """``nbytes`` of zeroed memory on huge pages (a uint8 array), or None where the
    system has no such call."""
    if _ADVICE is None or _NO_ADVICE is None or not _PRIVATE:
        return None
    # room for the start to move up to the next 2 MB boundary; the room left unused is
    # never touched, so it is address space, not memory
    length = -(-(nbytes + HUGE_PAGE) // _SMALL_PAGE) * _SMALL_PAGE
    try:
        region = mmap.mmap(-1, length, flags=_PRIVATE)
    except (OSError, ValueError):
        return None
    raw = np.frombuffer(region, dtype=np.uint8)
    start = -raw.ctypes.data % HUGE_PAGE
    whole = nbytes // HUGE_PAGE * HUGE_PAGE
    try:
        region.madvise(_ADVICE, start, whole)
        tail = start + whole            # (< length: the room above is at least a page)
        region.madvise(_NO_ADVICE, tail, length - tail)
    except OSError:
        pass            # the kernel declines: small pages, the same numbers
    return raw[start:start + nbytes]


def _placed(shape, dtype) -> np.ndarray | None:
    """A zeroed C-contiguous array on huge pages when it is ``HUGE_FROM`` bytes or more,
    else None."""
    dtype = np.dtype(dtype)
    shape = tuple(int(s) for s in np.atleast_1d(shape))
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    raw = _mapped(nbytes) if nbytes >= HUGE_FROM else None
    return None if raw is None else raw.view(dtype).reshape(shape)


def empty(shape, dtype) -> np.ndarray:
    """An uninitialised C-contiguous array (zeros where it is mapped anew), on huge
    pages when it is ``HUGE_FROM`` bytes or more."""
    out = _placed(shape, dtype)
    return np.empty(shape, dtype) if out is None else out


def zeros(shape, dtype=np.float64) -> np.ndarray:
    """A C-contiguous array of zeros, on huge pages when large (a new mapping is zeroed
    by the kernel: not filled twice)."""
    out = _placed(shape, dtype)
    return np.zeros(shape, dtype) if out is None else out


def copy(a: np.ndarray) -> np.ndarray:
    """A C-contiguous copy of ``a`` (on huge pages when large)."""
    out = empty(a.shape, a.dtype)
    out[...] = a
    return out


def take_rows(a: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``a[rows]`` (rows an integer index array), C-contiguous, on huge pages when large."""
    rows = np.asarray(rows)
    if rows.dtype.kind not in "iu":
        raise TypeError(f"rows of dtype {rows.dtype} are invalid; allowed: an integer index array")
    out = empty((len(rows),) + a.shape[1:], a.dtype)
    # (mode "clip": not buffered, as the default is; every row is in range)
    np.take(a, rows, axis=0, out=out, mode="clip")
    return out


def concatenate(arrays: list[np.ndarray]) -> np.ndarray:
    """``np.concatenate(arrays)`` (along the rows), on huge pages when large."""
    first = arrays[0]
    out = empty((sum(len(a) for a in arrays),) + first.shape[1:], np.result_type(*arrays))
    np.concatenate(arrays, out=out)
    return out
