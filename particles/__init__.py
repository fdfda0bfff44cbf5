"""bfcdem's DEM: species, particle state, contacts, neighbour lists, walls, integration,
time-step checks, fluid forces and the parallel layer."""


def _key_numba_cache_by_source():
    """Cache compiled kernels under a key of all this package's sources.

    numba checks a cached function against its own source file only, but the time loop
    (``dem._advance``) compiles the contact, wall and integrator kernels of other modules
    into one: after an edit to ``contact.py`` alone it would go on running the old law,
    silently.  Keying the cache folder by a hash of every module here makes any edit a
    fresh compile.  An explicit NUMBA_CACHE_DIR is left alone.
    """
    import hashlib
    import os
    from pathlib import Path

    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    import numba

    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(here.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "bfcdem"
    numba.config.CACHE_DIR = str(root / f"numba-{digest.hexdigest()[:16]}")
    # caches of older sources: dropped once unused for a week
    import shutil
    import time
    for old in root.glob("numba-*"):
        try:
            if str(old) != numba.config.CACHE_DIR and time.time() - old.stat().st_mtime > 7 * 86400:
                shutil.rmtree(old, ignore_errors=True)
        except OSError:
            pass


_key_numba_cache_by_source()
