"""bfcdem's DEM: species, particle state, contacts, neighbour lists, walls, integration,
time-step checks, fluid forces and the parallel layer."""

#: a cache folder of older sources is dropped once unused for this long
STALE_CACHE_SECONDS = 7 * 86400


def numba_cache_root():
    """The folder holding bfcdem's numba caches, one ``numba-KEY`` folder per version of
    this package's sources (``$XDG_CACHE_HOME/bfcdem``, else ``~/.cache/bfcdem``)."""
    import os
    from pathlib import Path

    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "bfcdem"


#: the packages whose kernels compile into one another (coupling's fused update
#: inlines grids' location and these laws): the cache key covers them all
KERNEL_PACKAGES = ("particles", "grids", "fluid", "coupling")


def numba_cache_dir():
    """bfcdem's numba cache folder: ``numba-KEY`` in :func:`numba_cache_root`, KEY a
    hash of every module of :data:`KERNEL_PACKAGES`."""
    import hashlib
    from pathlib import Path

    top = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for package in KERNEL_PACKAGES:
        for path in sorted((top / package).glob("*.py")):
            digest.update(f"{package}/{path.name}".encode())
            digest.update(path.read_bytes())
    return numba_cache_root() / f"numba-{digest.hexdigest()[:16]}"


def drop_stale_numba_caches(max_age: float = STALE_CACHE_SECONDS) -> list:
    """Remove the cache folders of older sources left unused for ``max_age`` seconds
    (never the current sources' own); returns the folders removed.  Importing the
    package never does this: ``bfcdem run`` does, at its start."""
    import shutil
    import time

    current = numba_cache_dir()
    removed = []
    for old in numba_cache_root().glob("numba-*"):
        try:
            if old != current and time.time() - old.stat().st_mtime > max_age:
                shutil.rmtree(old, ignore_errors=True)
                removed.append(old)
        except OSError:
            pass
    return removed


def _key_numba_cache_by_source():
    """Cache compiled kernels under a key of all this package's sources.

    numba checks a cached function against its own source file only, but the time loop
    (``dem._advance``) compiles the contact, wall and integrator kernels of other modules
    into one, and the coupling's fused update inlines the grid's location and the fluid
    laws: after an edit to ``contact.py`` or ``grids/sampling.py`` alone they would go
    on running the old code, silently.  Keying the cache folder by a hash of every
    module of the kernel packages makes any edit a fresh compile.  An explicit
    NUMBA_CACHE_DIR is left alone.
    """
    import os

    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    import numba

    numba.config.CACHE_DIR = str(numba_cache_dir())


_key_numba_cache_by_source()
