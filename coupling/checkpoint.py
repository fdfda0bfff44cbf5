"""Checkpoints: everything a DEM run needs to continue bitwise as if never stopped.

A checkpoint holds the particles (every field of ``PARTICLE_FIELDS``, velocities as the
integrator keeps them, half a step behind), the contact force sums of the current step
(so the next kick is the one the run would have made), the held external forces, every
contact's tangential spring as (id, id, ξ) and (id, wall element, ξ) records, the time
and step, and the case it belongs to.  Records are keyed by global ids, so a checkpoint
can be restored with the particles in any order or, later, on any number of ranks.

Files are written to a temporary name and renamed: a crash during the write leaves the
previous checkpoint intact.
"""
from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np

from particles.comm import gather_objects
from particles.dem import DEM

FORMAT = "bfcdem-checkpoint-1"


#: the clock entries of ``DEM.state_dict``, kept in the checkpoint's meta record
CLOCK = ("time", "step", "dt", "synchronized")


def write_checkpoint(path, dem: DEM, case_source: dict | None = None) -> Path | None:
    """Write ``dem``'s state to ``path`` (.npz) atomically; returns the path.

    In a parallel run every rank calls it: the ranks' particles and records are
    gathered to rank 0, which writes one file (restartable on any number of ranks);
    the other ranks return None."""
    path = Path(path)
    arrays = dem.state_dict()
    meta = {"format": FORMAT, "case": case_source, **{k: arrays.pop(k) for k in CLOCK}}
    parts = gather_objects(getattr(dem, "comm", None), arrays)      # rare: pickling is fine here
    if parts is None:
        return None
    arrays = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def read_checkpoint(path) -> dict:
    """The checkpoint's arrays and its ``meta`` (time, step, dt, case)."""
    path = Path(path)
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{str(path)!r} {_not_an_archive(path)}; allowed: a checkpoint.npz written by bfcdem run")
    try:
        with np.load(path) as data:
            out = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"checkpoint {str(path)!r} cannot be read: {exc}") from None
    try:
        out["meta"] = json.loads(out["meta"].tobytes().decode())
    except (KeyError, ValueError):
        raise ValueError(f"{str(path)!r} is not a bfcdem checkpoint (an .npz archive without its meta record); "
                         f"allowed: a checkpoint.npz written by bfcdem run") from None
    if not isinstance(out["meta"], dict):
        raise ValueError(f"{str(path)!r} is not a bfcdem checkpoint; allowed: a checkpoint.npz written by bfcdem run")
    if out["meta"].get("format") != FORMAT:
        raise ValueError(f"checkpoint {str(path)!r} has format {out['meta'].get('format')!r}; "
                         f"this version reads {FORMAT!r}")
    return out


def _not_an_archive(path: Path) -> str:
    """What a path that is not a readable .npz archive is."""
    if not path.exists():
        return "does not exist"
    if path.is_dir():
        return "is a directory"
    try:
        with open(path, "rb") as f:
            torn = f.read(4) == b"PK\x03\x04"
    except OSError as exc:
        return f"cannot be read ({exc.strerror})"
    if torn:
        return "cannot be read: an incomplete or damaged .npz archive"
    return "is not a checkpoint (not an .npz archive)"


def restore(dem: DEM, checkpoint: dict) -> DEM:
    """Put a checkpoint's particles, sums, springs and clock into ``dem`` (a DEM built
    with the checkpoint's species, walls and time step).  On MPI ranks every rank calls
    it and keeps the particles of its own sub-blocks, whatever number of ranks wrote
    the checkpoint."""
    meta = checkpoint["meta"]
    state = {k: v for k, v in checkpoint.items() if k != "meta"}
    state.update({k: meta[k] for k in CLOCK})
    return dem.load_state(state)
