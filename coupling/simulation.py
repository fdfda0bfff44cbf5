"""The script API: species, walls and particles from Python, a run, arrays back.

    sim = Simulation([glass], dt=1e-7, gravity=(0, 0, 0))
    sim.add_particles("glass", positions=[[0, 0, 0], [2.1e-3, 0, 0]],
                      velocities=[[0.5, 0, 0], [-0.5, 0, 0]])
    sim.run(steps=2000)
    sim.state()["velocity"]

Arrays handed back are copies, in the order of the particles' global ids.
"""
from __future__ import annotations

import time
from typing import Callable, Iterable

import numpy as np

from particles.dem import DEM, Contacts
from particles.species import Species
from particles.state import ParticleState


class RunInterrupted(RuntimeError):
    """The run stopped between steps because :meth:`Simulation.request_stop` was called
    (a signal); the state is consistent and can be checkpointed."""


class Simulation:
    """A DEM run driven from Python.

    Parameters
    ----------
    species : list of :class:`particles.species.Species`
    walls : walls (``Plane``, ``Drum``, ``Triangles``)
    dt : time step Δt [s]
    gravity : g [m/s²]
    skin : Verlet skin [m]; default 0.3 × the smallest diameter
    layout : a ``particles.parallel.SlabLayout`` to run domain-decomposed over MPI
        (every rank builds the same Simulation; each integrates its own sub-block)
    comm : the MPI communicator (default COMM_WORLD) when ``layout`` is given
    """

    def __init__(self, species: list[Species], walls: Iterable = (), dt: float = 1e-5,
                 gravity=(0.0, 0.0, -9.81), skin: float | None = None, layout=None, comm=None):
        self.species = list(species)
        self._names = {s.name: k for k, s in enumerate(self.species)}
        self.walls = list(walls)
        self.dt = dt
        self.gravity = gravity
        self.skin = skin
        self._pending: list[ParticleState] = []
        self._next_id = 0
        self.dem: DEM | None = None
        self.layout = layout
        self.comm = comm
        self._observers: list[tuple[int, Callable]] = []
        self._stop_requested = False

    # -- particles -------------------------------------------------------------
    def species_index(self, name: str | int) -> int:
        if isinstance(name, (int, np.integer)):
            if not 0 <= name < len(self.species):
                raise ValueError(f"species index {name} is out of range; allowed: 0..{len(self.species) - 1}")
            return int(name)
        if name not in self._names:
            raise ValueError(f"species {name!r} is unknown; valid: {', '.join(self._names)}")
        return self._names[name]

    def add_particles(self, species, positions, velocities=None, angular_velocities=None) -> np.ndarray:
        """Add particles of one species (name or index) or of several (a sequence);
        returns their global ids.  Only before the first step."""
        if self.dem is not None:
            raise RuntimeError("particles can only be added before the first step")
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        n = len(positions)
        if isinstance(species, (str, int, np.integer)):
            index = np.full(n, self.species_index(species), dtype=np.int64)
        else:
            index = np.array([self.species_index(s) for s in species], dtype=np.int64)
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        st = ParticleState.from_species(self.species, index, positions, velocities, angular_velocities, ids)
        self._check_finite(st)
        self._pending.append(st)
        self._next_id += n
        return ids

    def add_state(self, state: ParticleState) -> None:
        """Add ready-made particles (a fill); their ids are renumbered after the existing ones."""
        if self.dem is not None:
            raise RuntimeError("particles can only be added before the first step")
        st = state.take(np.arange(state.n))
        st.ids = np.arange(self._next_id, self._next_id + st.n, dtype=np.int64)
        self._check_finite(st)
        self._pending.append(st)
        self._next_id += st.n

    @staticmethod
    def _check_finite(st: ParticleState):
        for name in ("position", "velocity", "angular_velocity"):
            arr = getattr(st, name)
            if not np.all(np.isfinite(arr)):
                row = int(np.flatnonzero(~np.all(np.isfinite(arr), axis=1))[0])
                raise ValueError(f"particle {int(st.ids[row])}: {name} {arr[row].tolist()} is not finite")

    def _start(self):
        if self.dem is None:
            state = ParticleState.concatenate(self._pending) if self._pending else ParticleState.empty()
            if self.layout is not None:
                from particles.parallel import ParallelDEM
                self.dem = ParallelDEM(self.species, state, self.layout, walls=self.walls, dt=self.dt,
                                       gravity=self.gravity, skin=self.skin, comm=self.comm)
            else:
                self.dem = DEM(self.species, state, walls=self.walls, dt=self.dt, gravity=self.gravity,
                               skin=self.skin)
            self._pending = []

    # -- running -----------------------------------------------------------------
    def every(self, steps: int, callback: Callable[["Simulation"], None]) -> None:
        """Call ``callback(sim)`` every ``steps`` steps during :meth:`run`."""
        if not (isinstance(steps, int) and steps > 0):
            raise ValueError(f"every: steps = {steps!r} is invalid; allowed: an integer > 0")
        self._observers.append((steps, callback))

    def request_stop(self) -> None:
        """Ask a running :meth:`run` to stop at the next chunk boundary (safe from a
        signal handler); it then raises :class:`RunInterrupted` — on every rank of a
        parallel run, at the same step, when any rank asked."""
        self._stop_requested = True

    def _stop_agreed(self) -> bool:
        """A stop asked for on any rank stops every rank at the same step (a signal may
        reach only some of them): one tiny reduction per chunk in a parallel run."""
        if self.layout is None:
            return self._stop_requested
        from mpi4py import MPI
        flag = np.array([1.0 if self._stop_requested else 0.0])
        agreed = np.zeros(1)
        self.dem.comm.Allreduce(flag, agreed, op=MPI.MAX)
        return bool(agreed[0] > 0)

    def run(self, steps: int | None = None, duration: float | None = None,
            progress: Callable[[int, int, float], None] | None = None) -> "Simulation":
        """Advance by ``steps`` steps or by ``duration`` seconds of simulated time."""
        if (steps is None) == (duration is None):
            raise ValueError("run: give exactly one of steps or duration")
        self._start()
        if duration is not None:
            if not duration >= 0:
                raise ValueError(f"run: duration = {duration!r} is invalid; allowed: a number >= 0 (seconds)")
            steps = int(round(duration / self.dem.dt))
        if not (isinstance(steps, (int, np.integer)) and steps >= 0):
            raise ValueError(f"run: steps = {steps!r} is invalid; allowed: an integer >= 0")
        done = 0
        t0 = time.perf_counter()
        while done < steps:
            chunk = steps - done
            for every, _ in self._observers:
                chunk = min(chunk, every - self.dem.step_count % every)
            if progress is not None:
                chunk = min(chunk, max(1, steps // 200))
            chunk = min(chunk, 1000)        # a stop request is answered within 1,000 steps
            self.dem.step(chunk)
            done += chunk
            for every, callback in self._observers:
                if self.dem.step_count % every == 0:
                    callback(self)
            if progress is not None:
                progress(done, steps, time.perf_counter() - t0)
            if self._stop_agreed():
                raise RunInterrupted(f"stopped at step {self.dem.step_count} (t = {self.dem.time:.6g} s)")
        return self

    # -- reading back --------------------------------------------------------------
    @property
    def time(self) -> float:
        return 0.0 if self.dem is None else self.dem.time

    @property
    def step_count(self) -> int:
        return 0 if self.dem is None else self.dem.step_count

    @property
    def n_particles(self) -> int:
        """The number of particles in the whole run (all ranks)."""
        if self.dem is None:
            return sum(s.n for s in self._pending)
        return self.dem.global_count() if self.layout is not None else self.dem.state.n

    def state(self) -> dict[str, np.ndarray] | None:
        """ids, species, radius, position, velocity, angular_velocity, sorted by id.

        In a parallel run every rank must call it; rank 0 gets the whole state, the
        others None."""
        self._start()
        if self.layout is not None:
            st = self.dem.gather()
            if st is None:
                return None
            return {"ids": st.ids, "species": st.species, "radius": st.radius, "position": st.position,
                    "velocity": st.velocity, "angular_velocity": st.angular_velocity}
        st = self.dem.state
        v, w = self.dem.synchronized_velocities()
        order = np.argsort(st.ids, kind="stable")
        return {"ids": st.ids[order].copy(), "species": st.species[order].copy(),
                "radius": st.radius[order].copy(), "position": st.position[order].copy(),
                "velocity": v[order], "angular_velocity": w[order]}

    def contacts(self) -> Contacts:
        """The contacts in force now: pairs (ids), overlaps, forces; wall contacts."""
        self._start()
        return self.dem.contacts()

    def kinetic_energy(self) -> float:
        self._start()
        return self.dem.kinetic_energy()
