"""Position samples of a run, recorded for the analysis (``[output] sample_interval``).

A run that asks for samples keeps, every ``sample_interval`` seconds, the position and
velocity of every particle (float32, in global-id order) and writes them in parts:

* ``samples/meta.json`` — ids, species, radii, species names, the drum's geometry,
  gravity and the sample interval;
* ``samples/part_NNNN.npz`` — ``time`` (T,), ``position`` and ``velocity`` (T, N, 3).

A part is written (to a temporary name, then renamed) every ``frames_per_part`` frames,
at every checkpoint and at the end, so a run killed at any moment leaves every written
part whole and at most the frames since the last part unwritten — the same frames the
last checkpoint would replay on a restart.  A restart writes into its own folder;
:func:`read_samples` joins the folders of a run and its restarts in time order.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .output import _atomic

FOLDER = "samples"


def _atomic_npz(path: Path, **arrays):
    # through a file handle: np.savez would append ".npz" to the temporary name
    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    _atomic(path, write)


def drum_geometry(drum) -> dict | None:
    if drum is None:
        return None
    return {"diameter": float(drum.diameter), "length": float(drum.length),
            "centre": [float(c) for c in drum.centre], "axis": [float(a) for a in drum.axis],
            "angular_velocity": float(drum.angular_velocity)}


class SampleRecorder:
    """Collects sampled frames on the writing rank and writes them in parts."""

    def __init__(self, folder: Path, species_names: list[str], drum=None, gravity=(0.0, 0.0, -9.81),
                 interval: float = 0.0, frames_per_part: int = 200):
        self.folder = Path(folder) / FOLDER
        self.folder.mkdir(parents=True, exist_ok=True)
        self.species_names = list(species_names)
        self.drum = drum_geometry(drum)
        self.gravity = [float(g) for g in gravity]
        self.interval = float(interval)
        self.frames_per_part = int(frames_per_part)
        self.ids = None
        self.parts = 0
        self._times, self._positions, self._velocities = [], [], []

    def _start(self, state: dict):
        self.ids = np.asarray(state["ids"], np.int64).copy()
        meta = {"ids": self.ids.tolist(), "species": np.asarray(state["species"]).astype(int).tolist(),
                "radius": np.asarray(state["radius"], float).tolist(), "species_names": self.species_names,
                "drum": self.drum, "gravity": self.gravity, "interval": self.interval}
        _atomic(self.folder / "meta.json", lambda p: p.write_text(json.dumps(meta)))

    def add(self, time_s: float, state: dict):
        """One frame: ``state`` as :meth:`Simulation.state` gives it (sorted by id)."""
        if self.ids is None:
            self._start(state)
        pos = np.full((len(self.ids), 3), np.nan, np.float32)
        vel = np.full((len(self.ids), 3), np.nan, np.float32)
        # particles that left (an outlet) stay as NaN rows; ids are sorted in both
        rows = np.searchsorted(self.ids, state["ids"])
        ok = (rows < len(self.ids)) & (self.ids[np.minimum(rows, len(self.ids) - 1)] == state["ids"])
        pos[rows[ok]] = state["position"][ok]
        vel[rows[ok]] = state["velocity"][ok]
        self._times.append(float(time_s))
        self._positions.append(pos)
        self._velocities.append(vel)
        if len(self._times) >= self.frames_per_part:
            self.flush()

    def flush(self):
        """Write the frames collected since the last part (nothing if there are none)."""
        if not self._times:
            return
        _atomic_npz(self.folder / f"part_{self.parts:04d}.npz", time=np.array(self._times),
                    position=np.stack(self._positions), velocity=np.stack(self._velocities))
        self.parts += 1
        self._times, self._positions, self._velocities = [], [], []


@dataclass
class Samples:
    """The sampled frames of a run (or of a run and its restarts)."""

    time: np.ndarray            # (T,)
    ids: np.ndarray             # (N,)
    species: np.ndarray         # (N,)
    radius: np.ndarray          # (N,)
    position: np.ndarray        # (T, N, 3), NaN for a particle not in the run at that time
    velocity: np.ndarray        # (T, N, 3)
    species_names: list
    drum: dict | None
    gravity: np.ndarray
    interval: float

    @property
    def n_frames(self) -> int:
        return len(self.time)

    def window(self, start: float | None = None, end: float | None = None) -> Samples:
        """The frames with start <= t <= end."""
        keep = np.ones(len(self.time), bool)
        if start is not None:
            keep &= self.time >= start - 1e-9
        if end is not None:
            keep &= self.time <= end + 1e-9
        return Samples(self.time[keep], self.ids, self.species, self.radius, self.position[keep],
                       self.velocity[keep], self.species_names, self.drum, self.gravity, self.interval)


def read_samples(*folders) -> Samples:
    """The samples of one run folder, or of a run and its restarts (joined in time order;
    where two overlap, the later start wins)."""
    runs = []
    for folder in folders:
        where = Path(folder) / FOLDER
        if not (where / "meta.json").exists():
            raise ValueError(f"{folder} has no position samples ({FOLDER}/meta.json); run the case with "
                             "[output] sample_interval set")
        meta = json.loads((where / "meta.json").read_text())
        parts = sorted(where.glob("part_*.npz"))
        if not parts:
            raise ValueError(f"{folder} has no sampled frames yet ({FOLDER}/part_*.npz)")
        loaded = [np.load(p) for p in parts]
        runs.append((meta, np.concatenate([d["time"] for d in loaded]),
                     np.concatenate([d["position"] for d in loaded]),
                     np.concatenate([d["velocity"] for d in loaded])))
    runs.sort(key=lambda r: r[1][0])
    # the particles of all the folders (a restart after an outlet holds fewer)
    species, radius = {}, {}
    for meta, *_ in runs:
        for pid, sp, r in zip(meta["ids"], meta["species"], meta["radius"], strict=False):
            if pid in species and species[pid] != sp:
                raise ValueError(f"these folders disagree on the species of particle {pid}; "
                                 "give one run and its restarts")
            species[pid], radius[pid] = sp, r
    all_ids = np.array(sorted(species), np.int64)
    times, positions, velocities = [], [], []
    for k, (meta, t, p, v) in enumerate(runs):
        if k + 1 < len(runs):
            keep = t < runs[k + 1][1][0] - 1e-12
            t, p, v = t[keep], p[keep], v[keep]
        cols = np.searchsorted(all_ids, np.array(meta["ids"], np.int64))
        full_p = np.full((len(t), len(all_ids), 3), np.nan, np.float32)
        full_v = np.full((len(t), len(all_ids), 3), np.nan, np.float32)
        full_p[:, cols] = p
        full_v[:, cols] = v
        times.append(t)
        positions.append(full_p)
        velocities.append(full_v)
    meta = runs[0][0]
    return Samples(np.concatenate(times), all_ids, np.array([species[i] for i in all_ids], np.int64),
                   np.array([radius[i] for i in all_ids]), np.concatenate(positions), np.concatenate(velocities),
                   list(meta["species_names"]), meta["drum"], np.array(meta["gravity"]), float(meta["interval"]))
