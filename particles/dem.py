"""The serial DEM engine: state, neighbour lists, contact forces, walls, time stepping.

Python only orchestrates here; every loop over particles or contacts is a numba
kernel (``contact``, ``walls``, ``neighbours``, ``integrate``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import contact, neighbours, walls as walls_mod
from .integrate import kick_drift, synchronized
from .species import Species, contact_tables
from .state import ParticleState
from .timestep import check_time_step

#: default Verlet skin, as a fraction of the smallest diameter
DEFAULT_SKIN_FRACTION = 0.3


@njit(cache=True)
def _advance(n_steps, half_skin2, position, velocity, angular_velocity, radius, mass, inertia,
             species, ids, force_acc, torque_acc, force_quantum, torque_quantum, force_limit, gravity,
             external_force, external_torque, first_kick, dt, reference,
             row_start, neighbour, reach, history, touching, kn, kt, cn, ct, mu, mu_roll,
             wall_row_start, wall_element, wall_history, wall_touching, element_type, element_params,
             wkn, wkt, wcn, wct, wmu, wmu_roll):
    """Up to ``n_steps`` whole steps without leaving compiled code.

    Stops early, before computing forces, when a particle has moved more than half the
    skin (the lists must be rebuilt) or the state is not finite.  Returns (steps taken,
    forces computed for the last step, contacts, wall contacts, forces beyond the limit).
    """
    empty_f = np.zeros((0, 3))
    empty_o = np.zeros(0)
    kick = first_kick
    nc = 0
    nw = 0
    for step in range(n_steps):
        worst = kick_drift(position, velocity, angular_velocity, mass, inertia, force_acc, torque_acc,
                           force_quantum, torque_quantum, gravity, external_force, external_torque,
                           kick, dt, reference)
        kick = dt
        if not worst < half_skin2:
            return step + 1, False, nc, nw, 0
        nc, bad = contact.pair_forces(position, velocity, angular_velocity, radius, inertia, species, ids,
                                      row_start, neighbour, reach, history, touching, kn, kt, cn, ct, mu, mu_roll,
                                      dt,
                                      force_acc, torque_acc, 1.0 / force_quantum, 1.0 / torque_quantum,
                                      force_limit, False, empty_f, empty_o)
        nw, bad_w = walls_mod.wall_forces(position, velocity, angular_velocity, radius, inertia, species,
                                          wall_row_start, wall_element, wall_history, wall_touching,
                                          element_type,
                                          element_params, wkn, wkt, wcn, wct, wmu, wmu_roll, dt, force_acc,
                                          torque_acc, 1.0 / force_quantum, 1.0 / torque_quantum,
                                          force_limit, False, empty_f, empty_o)
        if bad + bad_w:
            return step + 1, True, nc, nw, bad + bad_w
    return n_steps, True, nc, nw, 0


class SimulationError(RuntimeError):
    """A run cannot go on (a blown-up contact, a non-finite state)."""


@dataclass
class Contacts:
    """The contacts in force now, as arrays.

    Particle–particle: ``pairs`` (K, 2) global ids, lower id first; ``overlap`` (K,);
    ``force`` (K, 3) on the first particle of each pair (the second gets −force).
    Particle–wall: ``wall_particles`` (W,) ids, ``wall_elements`` (W,) element index,
    ``wall_names`` (W,) the wall's name, ``wall_overlap``, ``wall_force`` on the particle.
    """

    pairs: np.ndarray
    overlap: np.ndarray
    force: np.ndarray
    wall_particles: np.ndarray
    wall_elements: np.ndarray
    wall_names: np.ndarray
    wall_overlap: np.ndarray
    wall_force: np.ndarray


class DEM:
    """A DEM system: particles of given species, walls, gravity and a time step.

    Parameters
    ----------
    species : list of Species
    state : ParticleState (positions, velocities, ... ; ``ids`` unique)
    walls : iterable of wall objects (``Plane``, ``Drum``, ``Triangles``)
    dt : time step Δt [s], checked against the stability limit
    gravity : g [m/s²]
    skin : Verlet skin [m] (default 0.3 × the smallest diameter)
    """

    def __init__(self, species: list[Species], state: ParticleState, walls=(), dt: float = 1e-5,
                 gravity=(0.0, 0.0, -9.81), skin: float | None = None, check_dt: bool = True):
        self.species = list(species)
        self.tables = contact_tables(self.species)
        if check_dt:
            self.contact_modes = check_time_step(self.species, self.tables, dt, walls=bool(walls))
        self.dt = float(dt)
        self.gravity = np.ascontiguousarray(np.asarray(gravity, dtype=np.float64).reshape(3))
        d_min = min(s.diameter for s in self.species)
        self.skin = DEFAULT_SKIN_FRACTION * d_min if skin is None else float(skin)
        if not (math.isfinite(self.skin) and self.skin > 0):
            raise ValueError(f"skin = {skin!r} is invalid; allowed: a finite number > 0 (metres)")
        if len(np.unique(state.ids)) != state.n:
            raise ValueError("particle ids must be unique")
        self.state = state
        self.n_owned = state.n       # rows from n_owned on are ghosts (parallel runs only)
        self.walls = walls_mod.WallSet(list(walls))
        k_max = max(float(self.tables.kn.max()), float(self.tables.wall_kn.max()))
        r_max = max(s.radius for s in self.species)
        self.force_quantum, self.torque_quantum, self.force_limit = contact.fixed_point_quanta(k_max, r_max)
        n = state.n
        self.force_acc = np.zeros((n, 3), np.int64)
        self.torque_acc = np.zeros((n, 3), np.int64)
        self.external_force = np.zeros((0, 3))
        self.external_torque = np.zeros((0, 3))
        self.has_external = False   # external_force/torque allocated (one row per particle)
        self.external_forces = []   # callables f(dem) adding into external_force/torque
        self.external_interval = 1  # steps between evaluations of external_forces (held between)
        self.time = 0.0
        self.step_count = 0
        self.rebuilds = 0
        self.n_contacts = 0
        self.n_wall_contacts = 0
        self._row_start = np.zeros(n + 1, np.int64)
        self._neighbour = np.zeros(0, np.int32)
        self._reach = np.zeros(0)
        self._history = np.zeros((0, 3))
        self._touching = np.zeros(0, np.uint8)
        self._wall_row_start = np.zeros(n + 1, np.int64)
        self._wall_element = np.zeros(0, np.int64)
        self._wall_history = np.zeros((0, 3))
        self._wall_touching = np.zeros(0, np.uint8)
        self._synchronized = True
        self.rebuild()
        self.compute_forces()

    # -- external (fluid) forces -------------------------------------------------
    def enable_external_forces(self):
        """Allocate the float external force/torque arrays (fluid forces add into them)."""
        self.has_external = True
        if self.external_force.shape[0] != self.state.n:
            self.external_force = np.zeros((self.state.n, 3))
            self.external_torque = np.zeros((self.state.n, 3))

    # -- neighbour lists -----------------------------------------------------------
    def contact_records(self):
        """(pairs, history, wall keys, wall history): every contact's tangential spring,
        keyed by global ids (and wall element)."""
        st = self.state
        pairs, hist = neighbours.touching_records(self._row_start, self._neighbour, self._history,
                                                  self._touching, st.ids)
        wkeys, whist = walls_mod.wall_touching_records(self._wall_row_start, self._wall_element,
                                                       self._wall_history, self._wall_touching, st.ids)
        return pairs, hist, wkeys, whist

    def _records(self, extra=None):
        """This rank's contact records, merged with ``extra`` (migrated, checkpointed)."""
        if len(self._row_start) == self.state.n + 1:
            recs = self.contact_records()
        else:
            recs = (np.zeros((0, 2), np.int64), np.zeros((0, 3)), np.zeros((0, 2), np.int64), np.zeros((0, 3)))
        if extra is not None:
            recs = tuple(np.concatenate([a, b]) for a, b in zip(recs, extra))
        return recs

    def remove_particles(self, ids) -> int:
        """Take the owned particles with these global ids out of the run (an outlet);
        returns how many were removed.  Their contact records go with them."""
        st = self.state
        n_own = self.n_owned
        gone = np.isin(st.ids[:n_own], np.asarray(ids, dtype=np.int64))
        keep = np.concatenate([np.flatnonzero(~gone), np.arange(n_own, st.n)])
        records = self._records()
        self.state = st.take(keep)
        self.force_acc = np.ascontiguousarray(self.force_acc[keep])
        self.torque_acc = np.ascontiguousarray(self.torque_acc[keep])
        if self.has_external:
            self.external_force = np.ascontiguousarray(self.external_force[keep])
            self.external_torque = np.ascontiguousarray(self.external_torque[keep])
        self.n_owned = n_own - int(gone.sum())
        self._row_start = np.zeros(0, np.int64)      # the old lists no longer match
        self.rebuild(records=records)
        return int(gone.sum())

    def _apply_order(self, order: np.ndarray):
        """Permute the particles (and their per-particle arrays) by ``order``."""
        st = self.state
        st.reorder(order)
        if self.has_external:
            self.external_force = np.ascontiguousarray(self.external_force[order])
            self.external_torque = np.ascontiguousarray(self.external_torque[order])
        if self.force_acc.shape[0] == len(order):
            self.force_acc = np.ascontiguousarray(self.force_acc[order])
            self.torque_acc = np.ascontiguousarray(self.torque_acc[order])
        else:
            self.force_acc = np.zeros((st.n, 3), np.int64)
            self.torque_acc = np.zeros((st.n, 3), np.int64)

    def rebuild(self, records=None):
        """Renumber particles in space-filling-curve order, rebuild the pair and wall lists and put every
        contact's history back (plus ``records`` from elsewhere: a migration, a checkpoint)."""
        records = self._records(records)
        st = self.state
        # Morton order of cells about two diameters wide: neighbours close in memory
        order = neighbours.spatial_order(st.position, 4.0 * float(st.radius.max(initial=0.0)) + self.skin)
        self._apply_order(order)
        self._build_lists(records)

    def _build_lists(self, records, grids=None):
        """Pair list over all local particles (no ghost–ghost pairs), wall list over the
        owned ones, histories restored from ``records``."""
        st = self.state
        n_own = self.n_owned
        if grids is None:
            grids = neighbours.CellGrids(st.position, st.radius, self.skin)
        row_start, neighbour, _ = neighbours.build_half_list(
            st.position, st.radius, self.skin, capacity_hint=int(1.2 * len(self._neighbour)), grids=grids,
            n_owned=n_own)
        capacity = max(int(1.2 * len(self._wall_element)), 64)
        while True:
            wrs, wel, overflow = walls_mod.build_wall_list(
                st.position[:n_own], st.radius[:n_own], self.walls.element_type, self.walls.element_params,
                self.skin, capacity)
            if not overflow:
                break
            capacity *= 2
        self._arrange_pairs(row_start, neighbour)
        self._row_start, self._neighbour = row_start, neighbour
        self._reach = np.empty(len(neighbour))
        neighbours.pair_reach(row_start, neighbour, st.radius, self._reach)
        self._history = np.zeros((len(neighbour), 3))
        self._touching = np.zeros(len(neighbour), np.uint8)
        self._wall_row_start, self._wall_element = wrs, wel[: wrs[-1]].copy()
        self._wall_history = np.zeros((len(self._wall_element), 3))
        self._wall_touching = np.zeros(len(self._wall_element), np.uint8)
        pairs, hist, wkeys, whist = records
        if len(pairs) or len(wkeys):
            index = neighbours.index_of_ids(st.ids)
            neighbours.restore_records(pairs, hist, index, self._row_start, self._neighbour,
                                       self._history, self._touching)
            walls_mod.restore_wall_records(wkeys, whist, index, self._wall_row_start, self._wall_element,
                                           self._wall_history, self._wall_touching)
        self._reference = st.position[:n_own].copy()
        self.rebuilds += 1

    def _arrange_pairs(self, row_start, neighbour):
        """Reorder the entries within the rows of a freshly built list (before any
        history is put on it); the serial DEM keeps them as built."""

    # -- forces --------------------------------------------------------------------
    def compute_forces(self, external: bool = True):
        """Contact forces of the current state; with ``external`` the external (fluid)
        forces are evaluated anew, else the held ones stay."""
        st, t = self.state, self.tables
        if self.n_owned < st.n:          # forces on ghosts are their owners' business
            self.force_acc[self.n_owned:] = 0
            self.torque_acc[self.n_owned:] = 0
        empty = np.zeros((0, 3))
        nc, bad = contact.pair_forces(
            st.position, st.velocity, st.angular_velocity, st.radius, st.inertia, st.species, st.ids,
            self._row_start, self._neighbour, self._reach, self._history, self._touching,
            t.kn, t.kt, t.cn, t.ct, t.mu, t.mu_roll, self.dt, self.force_acc, self.torque_acc, 1.0 / self.force_quantum, 1.0 / self.torque_quantum,
            self.force_limit, False, empty, np.zeros(0))
        nw, bad_w = walls_mod.wall_forces(
            st.position, st.velocity, st.angular_velocity, st.radius, st.inertia, st.species,
            self._wall_row_start, self._wall_element, self._wall_history, self._wall_touching,
            self.walls.element_type, self.walls.element_params,
            t.wall_kn, t.wall_kt, t.wall_cn, t.wall_ct, t.wall_mu, t.wall_mu_roll, self.dt,
            self.force_acc, self.torque_acc, 1.0 / self.force_quantum, 1.0 / self.torque_quantum,
            self.force_limit, False, empty, np.zeros(0))
        if external and self.external_forces:
            self.external_force[:] = 0.0
            self.external_torque[:] = 0.0
            for add in self.external_forces:
                add(self)
        self.n_contacts, self.n_wall_contacts = nc, nw
        if bad or bad_w:
            self._raise_blown_up(bad + bad_w)

    def _raise_blown_up(self, bad: int):
        raise SimulationError(
            f"step {self.step_count}: {bad} contact force(s) beyond {self.force_limit:.3g} N "
            f"(an overlap of half a diameter): the run has blown up; reduce the time step")

    # -- time stepping -------------------------------------------------------------
    def step(self, n: int = 1):
        """Advance ``n`` steps of Δt."""
        n = int(n)
        while n > 0:
            if self.external_forces:
                # the external forces are evaluated (in Python) at the steps that are
                # multiples of external_interval and held by the compiled steps between
                r = (self.step_count + 1) % self.external_interval
                between = 0 if r == 0 else self.external_interval - r
                if between == 0:
                    self._python_step()
                    n -= 1
                    continue
                n -= self._advance(min(between, n))
            else:
                n -= self._advance(n)

    def _python_step(self):
        """One step with the external forces evaluated at its end."""
        st = self.state
        kick = 0.5 * self.dt if self._synchronized else self.dt
        worst = kick_drift(st.position, st.velocity, st.angular_velocity, st.mass, st.inertia,
                           self.force_acc, self.torque_acc, self.force_quantum, self.torque_quantum,
                           self.gravity, self.external_force, self.external_torque,
                           kick, self.dt, self._reference)
        self._synchronized = False
        self.step_count += 1
        self.time = self.step_count * self.dt
        if not worst < (0.5 * self.skin) ** 2:
            if not np.all(np.isfinite(st.position)):
                self._raise_non_finite()
            self.rebuild()
        self.compute_forces()

    def _advance(self, n: int) -> int:
        """Up to ``n`` compiled steps (external forces held); returns the steps taken."""
        st, t, w = self.state, self.tables, self.walls
        kick = 0.5 * self.dt if self._synchronized else self.dt
        taken, forced, nc, nw, bad = _advance(
            n, (0.5 * self.skin) ** 2, st.position, st.velocity, st.angular_velocity, st.radius,
            st.mass, st.inertia, st.species, st.ids, self.force_acc, self.torque_acc,
            self.force_quantum, self.torque_quantum, self.force_limit, self.gravity,
            self.external_force, self.external_torque, kick, self.dt, self._reference,
            self._row_start, self._neighbour, self._reach, self._history, self._touching,
            t.kn, t.kt, t.cn, t.ct, t.mu, t.mu_roll,
            self._wall_row_start, self._wall_element, self._wall_history, self._wall_touching,
            w.element_type, w.element_params, t.wall_kn, t.wall_kt, t.wall_cn, t.wall_ct, t.wall_mu,
            t.wall_mu_roll)
        return self._after_advance(taken, forced, nc, nw, bad)

    def _after_advance(self, taken: int, forced: bool, nc: int, nw: int, bad: int) -> int:
        """The bookkeeping after a compiled stretch of ``taken`` steps; a stretch that
        stopped for a rebuild is finished here (lists rebuilt, forces computed)."""
        if taken:
            self.n_contacts, self.n_wall_contacts = nc, nw
        self._synchronized = False
        self.step_count += taken
        self.time = self.step_count * self.dt
        if forced:
            if bad:
                self._raise_blown_up(bad)
            return taken
        # the last step stopped for a rebuild (or a non-finite state)
        if not np.all(np.isfinite(self.state.position[: self.n_owned])):
            self._raise_non_finite()
        self.rebuild()
        self.compute_forces(external=False)
        return taken

    def _raise_non_finite(self):
        st = self.state
        bad = ~np.all(np.isfinite(st.position), axis=1)
        p = int(np.flatnonzero(bad)[0])
        raise SimulationError(f"step {self.step_count}: particle id {int(st.ids[p])} has a non-finite "
                              f"position {st.position[p].tolist()}")

    # -- reading the state -----------------------------------------------------------
    def synchronized_velocities(self) -> tuple[np.ndarray, np.ndarray]:
        """(v, ω) at the current time (the stored ones are half a step behind)."""
        st = self.state
        if self._synchronized:
            return st.velocity.copy(), st.angular_velocity.copy()
        return synchronized(st.velocity, st.angular_velocity, st.mass, st.inertia, self.force_acc,
                            self.torque_acc, self.force_quantum, self.torque_quantum, self.gravity,
                            self.external_force, self.external_torque, 0.5 * self.dt)

    def owned_snapshot(self) -> ParticleState:
        """A copy of this rank's own particles with the velocities of the current time."""
        m = self.n_owned
        v, w = self.synchronized_velocities()
        local = self.state.take(np.arange(m))
        local.velocity, local.angular_velocity = v[:m], w[:m]
        return local

    def contacts(self) -> Contacts:
        """The contacts in force now (overlap > 0), with the forces last applied."""
        st, t = self.state, self.tables
        K = len(self._neighbour)
        pf = np.zeros((K, 3)); po = np.zeros(K)
        contact.pair_forces(st.position, st.velocity, st.angular_velocity, st.radius, st.inertia, st.species,
                            st.ids, self._row_start, self._neighbour, self._reach, self._history, self._touching,
                            t.kn, t.kt, t.cn, t.ct, t.mu, t.mu_roll, self.dt, self.force_acc, self.torque_acc, 1.0, 1.0, self.force_limit,
                            True, pf, po)
        W = len(self._wall_element)
        wf = np.zeros((W, 3)); wo = np.zeros(W)
        walls_mod.wall_forces(st.position, st.velocity, st.angular_velocity, st.radius, st.inertia, st.species,
                              self._wall_row_start, self._wall_element, self._wall_history,
                              self._wall_touching, self.walls.element_type, self.walls.element_params,
                              t.wall_kn, t.wall_kt, t.wall_cn, t.wall_ct, t.wall_mu, t.wall_mu_roll, self.dt,
                              self.force_acc, self.torque_acc, 1.0, 1.0, self.force_limit, True, wf, wo)
        rows = np.repeat(np.arange(st.n), np.diff(self._row_start))
        pairs_local = np.stack([rows, self._neighbour.astype(np.int64)], axis=1)
        live = po > 0
        ids = st.ids[pairs_local[live]]
        swap = ids[:, 0] > ids[:, 1]
        ids[swap] = ids[swap][:, ::-1]
        wrows = np.repeat(np.arange(st.n), np.diff(self._wall_row_start))
        wlive = wo > 0
        names = np.array([getattr(self.walls.walls[w], "name", type(self.walls.walls[w]).__name__)
                          for w in self.walls.element_wall[self._wall_element[wlive]]], dtype=object)
        return Contacts(pairs=ids, overlap=po[live], force=pf[live],
                        wall_particles=st.ids[wrows[wlive]], wall_elements=self._wall_element[wlive],
                        wall_names=names, wall_overlap=wo[wlive], wall_force=wf[wlive])

    def contact_count(self) -> int:
        """Contacts in force at the last force evaluation: particle pairs (one across a
        sub-block boundary counted on one rank only) plus this rank's wall contacts."""
        n = neighbours.count_touching(self._row_start, self._neighbour, self._touching, self.state.ids,
                                      self.n_owned) if len(self._row_start) == self.state.n + 1 else 0
        return int(n) + int(self.n_wall_contacts)

    def spring_energy(self) -> float:
        """Elastic energy in the normal springs, ½ k_n δ² summed over contacts [J]
        (tangential springs are not included)."""
        c = self.contacts()
        st = self.state
        order = np.argsort(st.ids)
        sp = st.species[order][np.searchsorted(st.ids[order], c.pairs)] if len(c.pairs) else np.zeros((0, 2), int)
        e = 0.5 * np.sum(self.tables.kn[sp[:, 0], sp[:, 1]] * c.overlap**2) if len(c.pairs) else 0.0
        if len(c.wall_particles):
            sw = st.species[order][np.searchsorted(st.ids[order], c.wall_particles)]
            e += 0.5 * np.sum(self.tables.wall_kn[sw] * c.wall_overlap**2)
        return float(e)

    def kinetic_energy(self) -> float:
        """Translational plus rotational kinetic energy of this rank's own particles [J]."""
        v, w = self.synchronized_velocities()
        st = self.state
        m = self.n_owned
        return float(0.5 * np.sum(st.mass[:m] * np.einsum("ij,ij->i", v[:m], v[:m]))
                     + 0.5 * np.sum(st.inertia[:m] * np.einsum("ij,ij->i", w[:m], w[:m])))

    def memory_bytes(self) -> int:
        arrays = [self.force_acc, self.torque_acc, self.external_force, self.external_torque,
                  self._row_start, self._neighbour, self._reach, self._history, self._touching,
                  self._wall_row_start,
                  self._wall_element, self._wall_history, self._wall_touching, self._reference]
        return self.state.nbytes() + sum(a.nbytes for a in arrays)
