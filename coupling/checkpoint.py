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

from particles.dem import DEM
from particles.state import PARTICLE_FIELDS, ParticleState

FORMAT = "bfcdem-checkpoint-1"


def _local_arrays(dem: DEM) -> dict:
    st = dem.state
    m = dem.n_owned
    pairs, hist, wkeys, whist = dem.contact_records()
    arrays = {f"particle_{k}": getattr(st, k)[:m] for k in PARTICLE_FIELDS}
    arrays.update(force_acc=dem.force_acc[:m], torque_acc=dem.torque_acc[:m],
                  pair_keys=pairs, pair_history=hist, wall_keys=wkeys, wall_history=whist)
    if dem.has_external:
        arrays.update(external_force=dem.external_force[:m], external_torque=dem.external_torque[:m])
    return arrays


def write_checkpoint(path, dem: DEM, case_source: dict | None = None) -> Path | None:
    """Write ``dem``'s state to ``path`` (.npz) atomically; returns the path.

    In a parallel run every rank calls it: the ranks' particles and records are
    gathered to rank 0, which writes one file (restartable on any number of ranks);
    the other ranks return None."""
    path = Path(path)
    arrays = _local_arrays(dem)
    comm = getattr(dem, "comm", None)
    if comm is not None and comm.Get_size() > 1:
        parts = comm.gather(arrays, root=0)          # rare: pickling is fine here
        if comm.Get_rank() != 0:
            return None
        arrays = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    meta = {"format": FORMAT, "time": dem.time, "step": dem.step_count, "dt": dem.dt,
            "synchronized": bool(dem._synchronized), "case": case_source}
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
    return "cannot be read: an incomplete or damaged .npz archive" if torn else "is not a checkpoint (not an .npz archive)"


def restore(dem: DEM, checkpoint: dict) -> DEM:
    """Put a checkpoint's particles, sums, springs and clock into ``dem`` (a DEM built
    with the checkpoint's species, walls and time step).  On MPI ranks every rank calls
    it and keeps the particles of its own sub-blocks, whatever number of ranks wrote
    the checkpoint."""
    meta = checkpoint["meta"]
    if meta["dt"] != dem.dt:
        raise ValueError(f"checkpoint time step {meta['dt']!r} s differs from the run's {dem.dt!r} s")
    st = ParticleState(**{k: checkpoint[f"particle_{k}"] for k in PARTICLE_FIELDS})
    rows = np.arange(st.n)
    layout = getattr(dem, "layout", None)
    if layout is not None:
        owner = layout.owner(st.position)
        rows = np.flatnonzero(np.where(owner < 0, 0, owner) == dem.rank)
    dem.state = st.take(rows)
    dem.n_owned = len(rows)
    dem.force_acc = np.ascontiguousarray(checkpoint["force_acc"][rows])
    dem.torque_acc = np.ascontiguousarray(checkpoint["torque_acc"][rows])
    if "external_force" in checkpoint:
        dem.enable_external_forces()
        dem.external_force = np.ascontiguousarray(checkpoint["external_force"][rows])
        dem.external_torque = np.ascontiguousarray(checkpoint["external_torque"][rows])
    dem.time = meta["time"]
    dem.step_count = meta["step"]
    dem._synchronized = meta["synchronized"]
    dem._row_start = np.zeros(0, np.int64)      # no lists yet: the records are all there is
    dem.rebuild(records=(checkpoint["pair_keys"], checkpoint["pair_history"],
                         checkpoint["wall_keys"], checkpoint["wall_history"]))
    return dem
