"""The DEM engine of one rank: state, neighbour lists, contact forces, walls, time stepping.

A serial run is a rank without peers; ``particles.parallel.ParallelDEM`` adds the
peers (migration, exchange regions, ghost refresh) and nothing else, so both take the
same compiled step (``particles.step.advance``).  Python only orchestrates here; every
loop over particles or contacts is a numba kernel (``contact``, ``walls``,
``neighbours``, ``integrate``, ``step``), which takes the named bundles of
``particles.bundles``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import contact, huge_pages, neighbours
from . import walls as walls_mod
from .bundles import FORCE, SUM_COLUMNS, TORQUE, Bodies, Motion, PairList, Report, Sums, WallList, no_peers
from .comm import EntryPoints
from .integrate import bound_may_pass, kick_drift, largest_displacement2, synchronized
from .laws import DEFAULT_LAW, contact_laws
from .species import Species, contact_tables, elastic_energy
from .state import PARTICLE_FIELDS, ContactRecords, ParticleState, common_value
from .step import advance, rebuild_limit2
from .timestep import check_time_step, impact_speed_estimate

#: default Verlet skin, as a fraction of the smallest diameter
DEFAULT_SKIN_FRACTION = 0.3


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


def sum_rows(n: int, force: np.ndarray | None = None, torque: np.ndarray | None = None) -> np.ndarray:
    """The fixed-point sums of ``n`` particles as ``Sums.rows``, zero or holding
    ``force`` and ``torque`` ((n, 3) int64 each)."""
    rows = huge_pages.zeros((n, SUM_COLUMNS), np.int64)
    if force is not None:
        rows[:, FORCE:FORCE + 3] = force
        rows[:, TORQUE:TORQUE + 3] = torque
    return rows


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
    law : the contact laws: a ``particles.laws.ContactLaws``, or the name of one law in
        ``particles.laws.LAWS`` for every contact (default ``"linear"``)
    """

    def __init__(self, species: list[Species], state: ParticleState, walls=(), dt: float = 1e-5,
                 gravity=(0.0, 0.0, -9.81), skin: float | None = None, check_dt: bool = True,
                 law=DEFAULT_LAW):
        self.species = list(species)
        self.laws = contact_laws(law)
        self.tables = contact_tables(self.species, self.laws, walls=bool(walls))
        self.pair_law, self.wall_law = self.tables.law_tables()
        self.walls = walls_mod.WallSet(list(walls))
        self.gravity = np.ascontiguousarray(np.asarray(gravity, dtype=np.float64).reshape(3))
        if check_dt:
            speed, source = self._impact_speed(state)
            self.contact_modes = check_time_step(self.species, self.tables, dt, walls=bool(walls),
                                                 impact_speed=speed, speed_source=source)
        self.dt = float(dt)
        d_min = min(s.diameter for s in self.species)
        self.skin = DEFAULT_SKIN_FRACTION * d_min if skin is None else float(skin)
        if not (math.isfinite(self.skin) and self.skin > 0):
            raise ValueError(f"skin = {skin!r} is invalid; allowed: a finite number > 0 (metres)")
        self.near_skin = contact.NEAR_SKIN_FRACTION * self.skin
        if len(np.unique(state.ids)) != state.n:
            raise ValueError("particle ids must be unique")
        self.state = state
        self.n_owned = state.n       # rows from n_owned on are ghosts (parallel runs only)
        r_max = max(s.radius for s in self.species)
        self.force_quantum, self.torque_quantum, self.force_limit = contact.fixed_point_quanta(
            self.tables.largest_force(contact.FORCE_LIMIT_OVERLAP * 2.0 * r_max), r_max)
        self.sum_rows = sum_rows(state.n)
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
        self.pairs: PairList | None = None      # no lists yet
        self.wall_list: WallList | None = None
        self._reference = np.zeros((0, 3))
        self._moved = np.zeros(1)
        self._extent = 0.0
        self._uniform_mass = self._uniform_inertia = 0.0
        self._build_step = 0
        self._synchronized = True
        self.rebuild()
        self.compute_forces()

    # -- the kernels' bundles --------------------------------------------------------
    @property
    def bodies(self) -> Bodies:
        st = self.state
        return Bodies(st.position, st.velocity, st.angular_velocity, st.radius, st.mass, st.inertia,
                      st.species, st.ids)

    @property
    def sums(self) -> Sums:
        return Sums(self.sum_rows, self.force_quantum, self.torque_quantum,
                    1.0 / self.force_quantum, 1.0 / self.torque_quantum, self.force_limit)

    @property
    def motion(self) -> Motion:
        return Motion(self.gravity, self.external_force, self.external_torque, self._reference, self._moved,
                      self._extent, self.dt,
                      (0.5 * self.skin) ** 2, self.step_count, self._build_step, self.skin, self.walls.moving_speed,
                      self.near_skin, self._uniform_mass, self._uniform_inertia)

    def _exchange(self):
        """The peers' exchange bundle, handles and functions (none for a serial run)."""
        serial = EntryPoints.serial()
        return no_peers(self.n_owned), serial.handles, serial.functions

    @property
    def force_acc(self) -> np.ndarray:
        """The fixed-point force sums, (N, 3) int64 in units of ``force_quantum``: a view
        of their columns of ``sum_rows``."""
        return self.sum_rows[:, FORCE:FORCE + 3]

    @property
    def torque_acc(self) -> np.ndarray:
        """The fixed-point torque sums, (N, 3) int64 in units of ``torque_quantum``."""
        return self.sum_rows[:, TORQUE:TORQUE + 3]

    # -- external (fluid) forces -------------------------------------------------
    def enable_external_forces(self):
        """Allocate the float external force/torque arrays (fluid forces add into them)."""
        self.has_external = True
        if self.external_force.shape[0] != self.state.n:
            self.external_force = huge_pages.zeros((self.state.n, 3))
            self.external_torque = huge_pages.zeros((self.state.n, 3))

    # -- state in and out --------------------------------------------------------
    def contact_records(self) -> ContactRecords:
        """Every contact's tangential spring, keyed by global ids (and wall element)."""
        if self.pairs is None:
            return ContactRecords.empty()
        ids = self.state.ids
        pairs, hist = neighbours.touching_records(self.pairs, ids)
        wkeys, whist = walls_mod.wall_touching_records(self.wall_list, ids)
        return ContactRecords(pairs, hist, wkeys, whist)

    def state_dict(self) -> dict:
        """This rank's own particles with everything a run needs to go on bitwise as if
        never stopped: every particle field (velocities as the integrator keeps them,
        half a step behind), the force sums of the current step, the held external
        forces, the contact springs as records, and the clock."""
        st = self.state
        m = self.n_owned
        records = self.contact_records()
        out = {f"particle_{k}": getattr(st, k)[:m].copy() for k in PARTICLE_FIELDS}
        out.update(force_acc=self.force_acc[:m].copy(), torque_acc=self.torque_acc[:m].copy(),
                   pair_keys=records.pair_keys, pair_history=records.pair_history,
                   wall_keys=records.wall_keys, wall_history=records.wall_history,
                   time=self.time, step=self.step_count, dt=self.dt, synchronized=bool(self._synchronized))
        if self.has_external:
            out.update(external_force=self.external_force[:m].copy(), external_torque=self.external_torque[:m].copy())
        return out

    def load_state(self, state: dict) -> DEM:
        """Take the state of ``state_dict()`` (of one rank or the rows of all ranks put
        together); this rank keeps the particles of its own sub-blocks."""
        if state["dt"] != self.dt:
            raise ValueError(f"checkpoint time step {state['dt']!r} s differs from the run's {self.dt!r} s")
        st = ParticleState(**{k: state[f"particle_{k}"] for k in PARTICLE_FIELDS})
        rows = self._own_rows(st.position)
        self.state = st.take(rows)
        self.n_owned = len(rows)
        self.sum_rows = sum_rows(len(rows), state["force_acc"][rows], state["torque_acc"][rows])
        if "external_force" in state:
            self.enable_external_forces()
            self.external_force = np.ascontiguousarray(state["external_force"][rows])
            self.external_torque = np.ascontiguousarray(state["external_torque"][rows])
        self.time = float(state["time"])
        self.step_count = int(state["step"])
        self._synchronized = bool(state["synchronized"])
        self.pairs = self.wall_list = None      # no lists yet: the records are all there is
        self.rebuild(records=ContactRecords(state["pair_keys"], state["pair_history"], state["wall_keys"],
                                            state["wall_history"]))
        return self

    def _own_rows(self, position: np.ndarray) -> np.ndarray:
        """The rows of a global set of particles that this rank owns (all of them)."""
        return np.arange(len(position))

    def _records(self, extra: ContactRecords | None = None) -> ContactRecords:
        """This rank's contact records, merged with ``extra`` (migrated, checkpointed)."""
        recs = self.contact_records()
        return recs if extra is None else ContactRecords.concatenate([recs, extra])

    def remove_particles(self, ids) -> int:
        """Take the owned particles with these global ids out of the run (an outlet);
        returns how many were removed.  Their contact records go with them."""
        st = self.state
        n_own = self.n_owned
        gone = np.isin(st.ids[:n_own], np.asarray(ids, dtype=np.int64))
        keep = np.concatenate([np.flatnonzero(~gone), np.arange(n_own, st.n)])
        records = self._records()
        self.state = st.take(keep)
        self.sum_rows = huge_pages.take_rows(self.sum_rows, keep)
        if self.has_external:
            self.external_force = np.ascontiguousarray(self.external_force[keep])
            self.external_torque = np.ascontiguousarray(self.external_torque[keep])
        self.n_owned = n_own - int(gone.sum())
        self.pairs = self.wall_list = None      # the old lists no longer match
        self.rebuild(records=records)
        return int(gone.sum())

    # -- neighbour lists -----------------------------------------------------------
    def _apply_order(self, order: np.ndarray):
        """Permute the particles (and their per-particle arrays) by ``order``."""
        st = self.state
        st.reorder(order)
        if self.has_external:
            self.external_force = huge_pages.take_rows(self.external_force, order)
            self.external_torque = huge_pages.take_rows(self.external_torque, order)
        if self.sum_rows.shape[0] == len(order):
            self.sum_rows = huge_pages.take_rows(self.sum_rows, order)
        else:
            self.sum_rows = sum_rows(st.n)

    def rebuild(self, records: ContactRecords | None = None):
        """Renumber particles in space-filling-curve order, rebuild the pair and wall lists and put every
        contact's history back (plus ``records`` from elsewhere: a migration, a checkpoint)."""
        records = self._records(records)
        st = self.state
        order = neighbours.renumbering_order(st.position, float(st.radius.max(initial=0.0)))
        self._apply_order(order)
        self._build_lists(records)

    def _build_lists(self, records: ContactRecords):
        """Pair list over all local particles (no ghost–ghost pairs, pairs with ghosts
        last in each row), wall list over the owned ones, histories restored from
        ``records``."""
        st = self.state
        n_own = self.n_owned
        grids = neighbours.CellGrids(st.position, st.radius, self.skin)
        old_pairs = 0 if self.pairs is None else len(self.pairs.neighbour)
        row_start, neighbour, _ = neighbours.build_half_list(
            st.position, st.radius, self.skin, capacity_hint=int(1.2 * old_pairs), grids=grids, n_owned=n_own)
        row_start, neighbour = neighbours.rows_by_lower_id(row_start, neighbour, st.ids)
        k = len(neighbour)
        if k >= 2**31:
            raise SimulationError(f"{k} neighbour-list entries on one rank; allowed: fewer than 2**31 "
                                  "(run on more ranks or with a smaller skin)")
        row = huge_pages.copy(np.repeat(np.arange(st.n, dtype=np.int32), np.diff(row_start)))
        ghost_entries = np.flatnonzero(np.maximum(row, neighbour) >= n_own).astype(np.int32)
        radius = common_value(st.radius)        # (r + r = 2r exactly: the reach of every pair)
        # (the arrays the step streams on huge pages, where they are large)
        self.pairs = PairList(row_start, huge_pages.copy(neighbour), row, huge_pages.zeros((k, 3)),
                              huge_pages.zeros(k, np.uint8), huge_pages.empty(k, np.int32), ghost_entries,
                              huge_pages.empty(k, np.int32), huge_pages.empty((k, 2), np.uint32),
                              np.zeros(1, np.int64), np.zeros(1),
                              np.array([radius + radius]))
        self.walls.place(self.step_count * self.dt)
        wrs, wel = self._build_wall_candidates()
        self.wall_list = walls_mod.new_wall_list(wrs, wel, self.walls)
        if len(records):
            index = neighbours.index_of_ids(st.ids)
            p, w = self.pairs, self.wall_list
            neighbours.restore_records(records.pair_keys, records.pair_history, index, p.row_start, p.neighbour,
                                       p.history, p.touching)
            walls_mod.restore_wall_records(records.wall_keys, records.wall_history, index, w.row_start,
                                           w.element, w.history, w.touching)
        contact.list_near_entries(self.bodies, self.pairs, self.near_skin)
        self._reference = huge_pages.copy(st.position[:n_own])
        self._moved[0] = 0.0
        self._extent = float(np.abs(self._reference).max(initial=0.0))
        self._uniform_mass = common_value(st.mass[:n_own])
        self._uniform_inertia = common_value(st.inertia[:n_own])
        self._build_step = self.step_count
        self.rebuilds += 1

    def _build_wall_candidates(self):
        """(row_start, element) of the owned particles' wall candidates."""
        st = self.state
        n_own = self.n_owned
        old = 0 if self.wall_list is None else len(self.wall_list.element)
        capacity = max(int(1.2 * old), 64)
        while True:
            wrs, wel, overflow = walls_mod.build_wall_list(
                st.position[:n_own], st.radius[:n_own], self.walls.element_type, self.walls.element_params,
                self.skin, capacity)
            if not overflow:
                return wrs, wel[: wrs[-1]].copy()
            capacity *= 2

    # -- forces --------------------------------------------------------------------
    def compute_forces(self, external: bool = True):
        """Contact forces of the current state; with ``external`` the external (fluid)
        forces are evaluated anew, else the held ones stay."""
        if self.n_owned < self.state.n:          # forces on ghosts are their owners' business
            self.sum_rows[self.n_owned:] = 0
        bodies, sums, p = self.bodies, self.sums, self.pairs
        self.walls.place(self.step_count * self.dt)
        nc, bad = contact.pair_forces(bodies, sums, p, self.pair_law, self.dt)
        nw, bad_w = walls_mod.wall_forces(bodies, sums, self.wall_list, self.wall_law, self.dt)
        self.n_contacts, self.n_wall_contacts = nc, nw
        if bad or bad_w:
            self._raise_blown_up(bad + bad_w)
        if external:
            self._evaluate_external_forces()

    def _evaluate_external_forces(self):
        """The held external (fluid) forces and torques anew, of the current state."""
        if not self.external_forces:
            return
        self.external_force[:] = 0.0
        self.external_torque[:] = 0.0
        for add in self.external_forces:
            add(self)

    def _raise_blown_up(self, bad: int):
        raise SimulationError(
            f"step {self.step_count}: {bad} contact force(s) beyond {self.force_limit:.3g} N "
            f"(an overlap of half a diameter): the run has blown up; reduce the time step")

    # -- time stepping -------------------------------------------------------------
    def step(self, n: int = 1):
        """Advance ``n`` steps of Δt."""
        n = int(n)
        while n > 0:
            if not self.external_forces:
                n -= self._advance(n)
                continue
            # the external forces are evaluated (in Python) after the contact forces of
            # the steps that are multiples of external_interval, and held by the
            # compiled steps up to the next one
            interval = self.external_interval
            taken = self._advance(min(interval - self.step_count % interval, n))
            n -= taken
            if taken and self.step_count % interval == 0:
                self._evaluate_external_forces()

    def _kick(self) -> float:
        return 0.5 * self.dt if self._synchronized else self.dt

    def _python_step(self):
        """One step, each phase called from Python, the external forces held (as one
        compiled step; where the MPI library has no compiled entry points)."""
        fastest2 = kick_drift(self.bodies, self.sums, self.motion, self._kick(), self.n_owned)
        self._synchronized = False
        self.step_count += 1
        self.time = self.step_count * self.dt
        fastest = self._max_over_ranks(math.sqrt(fastest2))
        if self._must_rebuild(fastest):
            self._check_finite()
            self.rebuild()
        else:
            self._refresh_ghosts()
            contact.keep_near_entries(self.bodies, self.pairs, fastest, self.dt, self.near_skin)
        self.compute_forces(external=False)

    def _must_rebuild(self, speed: float) -> bool:
        """Whether a particle anywhere has moved past the rebuild limit, or is not finite,
        given the fastest speed anywhere (``step._must_rebuild``, with the reductions
        from Python)."""
        if not speed < math.inf:
            return True
        limit2 = rebuild_limit2(self.motion, self.step_count)
        if not bound_may_pass(self.motion, speed, limit2):
            return False
        worst = self._max_over_ranks(largest_displacement2(self.bodies, self.motion, self.n_owned))
        self._moved[0] = math.sqrt(worst)
        return not worst < limit2

    def _max_over_ranks(self, local: float) -> float:
        """The largest of ``local`` over the ranks (a serial run has one)."""
        return local

    def _impact_speed(self, state: ParticleState) -> tuple[float, str]:
        """(the largest impact speed the Hertz check assumes, where it comes from)."""
        if self.laws.impact_speed is not None:
            return self.laws.impact_speed, "as given"
        speed = float(np.sqrt(np.max(np.einsum("ij,ij->i", state.velocity, state.velocity), initial=0.0)))
        lo, hi = state.position.min(axis=0, initial=np.inf), state.position.max(axis=0, initial=-np.inf)
        lo, hi = np.minimum(lo, self.walls.lower), np.maximum(hi, self.walls.upper)
        extent = max(self._max_over_ranks(float(hi[k])) + self._max_over_ranks(-float(lo[k])) for k in range(3))
        extent = extent if math.isfinite(extent) and extent > 0.0 else 0.0     # no bodies and no finite walls
        speed, walls = self._max_over_ranks(speed), self.walls.fastest_speed()
        g = float(np.linalg.norm(self.gravity))
        bound = impact_speed_estimate(speed, walls, extent, g)
        return bound, (f"estimated from the particles' fastest initial speed {speed:.3g} m/s, a fall across the "
                       f"run's extent {extent:.3g} m and the walls' fastest speed {walls:.3g} m/s; set impact_speed "
                       "to check another")

    def _refresh_ghosts(self):
        """Bring the ghosts up to date (a rank without peers has none)."""

    def _advance(self, n: int) -> int:
        """Up to ``n`` compiled steps (external forces held); returns the steps taken."""
        exchange, handles, functions = self._exchange()
        taken, forced, nc, nw, bad, err = advance(
            n, self._kick(), self.bodies, self.sums, self.motion, self.pairs, self.pair_law, self.wall_list,
            self.wall_law, exchange, handles, functions)
        if err:
            raise RuntimeError(f"step {self.step_count + taken}: an MPI call of the step loop failed "
                               f"with error code {err}")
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
        self._check_finite()
        self.rebuild()
        self.compute_forces(external=False)
        return taken

    def _check_finite(self):
        """A SimulationError naming the first owned particle whose position, velocity or
        spin is not finite, if there is one."""
        st, m = self.state, self.n_owned
        for name, label in (("position", "position"), ("velocity", "velocity"),
                            ("angular_velocity", "angular velocity")):
            rows = getattr(st, name)[:m]
            bad = np.flatnonzero(~np.all(np.isfinite(rows), axis=1))
            if len(bad):
                p = int(bad[0])
                raise SimulationError(f"step {self.step_count}: particle id {int(st.ids[p])} has a non-finite "
                                      f"{label} {rows[p].tolist()}")

    # -- reading the state -----------------------------------------------------------
    def synchronized_velocities(self) -> tuple[np.ndarray, np.ndarray]:
        """(v, ω) at the current time (the stored ones are half a step behind)."""
        st = self.state
        if self._synchronized:
            return st.velocity.copy(), st.angular_velocity.copy()
        return synchronized(self.bodies, self.sums, self.motion, 0.5 * self.dt)

    def owned_snapshot(self) -> ParticleState:
        """A copy of this rank's own particles with the velocities of the current time."""
        m = self.n_owned
        v, w = self.synchronized_velocities()
        local = self.state.take(np.arange(m))
        local.velocity, local.angular_velocity = v[:m], w[:m]
        return local

    def contacts(self) -> Contacts:
        """The contacts in force now (overlap > 0), with the forces last applied."""
        st, p, wl = self.state, self.pairs, self.wall_list
        pair_report = Report(np.zeros((len(p.neighbour), 3)), np.zeros(len(p.neighbour)))
        contact.pair_forces(self.bodies, self.sums, p, self.pair_law, self.dt, pair_report)
        wall_report = Report(np.zeros((len(wl.element), 3)), np.zeros(len(wl.element)))
        walls_mod.wall_forces(self.bodies, self.sums, wl, self.wall_law, self.dt, wall_report)
        pf, po = pair_report
        wf, wo = wall_report
        rows = np.repeat(np.arange(st.n), np.diff(p.row_start))
        live = po > 0
        ids = st.ids[np.stack([rows, p.neighbour.astype(np.int64)], axis=1)[live]]
        swap = ids[:, 0] > ids[:, 1]
        ids[swap] = ids[swap][:, ::-1]
        wrows = np.repeat(np.arange(len(wl.row_start) - 1), np.diff(wl.row_start))
        wlive = wo > 0
        names = np.array([getattr(self.walls.walls[w], "name", type(self.walls.walls[w]).__name__)
                          for w in self.walls.element_wall[wl.element[wlive]]], dtype=object)
        return Contacts(pairs=ids, overlap=po[live], force=pf[live],
                        wall_particles=st.ids[wrows[wlive]], wall_elements=wl.element[wlive],
                        wall_names=names, wall_overlap=wo[wlive], wall_force=wf[wlive])

    def contact_count(self) -> int:
        """Contacts in force at the last force evaluation: particle pairs (one across a
        sub-block boundary counted on one rank only) plus this rank's wall contacts."""
        p = self.pairs
        n = 0 if p is None else neighbours.count_touching(p.row_start, p.neighbour, p.touching, self.state.ids,
                                                          self.n_owned)
        return int(n) + int(self.n_wall_contacts)

    def spring_energy(self) -> float:
        """Elastic energy in the normal springs summed over contacts [J]: ½ k_n δ² of a
        linear contact, (2/5) K_n δ^{5/2} of a Hertz one (tangential springs are not
        included)."""
        c = self.contacts()
        st, t = self.state, self.tables
        order = np.argsort(st.ids)
        e = 0.0
        if len(c.pairs):
            sp = st.species[order][np.searchsorted(st.ids[order], c.pairs)]
            a, b = sp[:, 0], sp[:, 1]
            e += np.sum(elastic_energy(t.law[a, b], t.kn[a, b], c.overlap))
        if len(c.wall_particles):
            sw = st.species[order][np.searchsorted(st.ids[order], c.wall_particles)]
            e += np.sum(elastic_energy(t.wall_law[sw], t.wall_kn[sw], c.wall_overlap))
        return float(e)

    def kinetic_energy(self) -> float:
        """Translational plus rotational kinetic energy of this rank's own particles [J]."""
        v, w = self.synchronized_velocities()
        st = self.state
        m = self.n_owned
        return float(0.5 * np.sum(st.mass[:m] * np.einsum("ij,ij->i", v[:m], v[:m]))
                     + 0.5 * np.sum(st.inertia[:m] * np.einsum("ij,ij->i", w[:m], w[:m])))

    def memory_bytes(self) -> int:
        arrays = [self.sum_rows, self.external_force, self.external_torque, self._reference]
        arrays += [a for a in self.pairs if isinstance(a, np.ndarray)]
        arrays += list(self.wall_list[:6])
        return self.state.nbytes() + sum(a.nbytes for a in arrays)

