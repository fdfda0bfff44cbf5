"""One-way fluid coupling: the fluid on a BFC grid pushes the particles (SPEC §2–3).

Every ``interval`` DEM steps the particles are located in the grid and the fluid
velocity u_f and vorticity ω_f are interpolated at them (``grids.ParticleSampler``, the
paper's mapped-space procedure by default); the fluid force (drag, Magnus lift,
buoyancy) and the damping torque (``particles.fluid_forces``) are evaluated from them
and the particles' velocities, and added to the contact forces of the same step.

The coupling interval: the force is held over ``interval`` steps (a zeroth-order hold,
the usual coupling interval of CFD–DEM; the DEM runs the steps in between in compiled
code with the held force).  Its error is of order interval·Δt/τ, τ the
shortest particle response time (translational ρ_p d²/(18μ), rotational
ρ_p d²/(60μ), Stokes estimates).  By default the interval is the largest with
interval·Δt ≤ τ/1000, at most :data:`MAX_INTERVAL` — 1 for water and small grains,
:data:`MAX_INTERVAL` for millimetre grains in air, where τ is seconds and Δt
microseconds.  A time-dependent flow (``velocity`` a callable of (x, t)) has its node
fields re-evaluated every ``field_interval`` steps.

A particle outside the grid feels no fluid force (``outside="still"``) or stops the run
(``outside="error"``, on every rank at once: ``guards.RunStopped``).

Without a grid the fluid fills all space and an analytic flow (``fluid.UniformFlow``,
``fluid.PoiseuilleFlow``, ...) is evaluated exactly at the particles (``method="exact"``);
with a grid, ``"exact"`` takes the flow's own values inside the grid instead of the
interpolated node values.  Scripts reach all this through ``Simulation.add_fluid``.

On a grid ("mapped", "physical") one update is one compiled pass over the owned
particles, :func:`fluid_update_kernel`: each is located from its cached guess,
the fluid interpolated there, the laws evaluated and the force and torque added
straight into the DEM's held ``external_force``/``external_torque`` rows, with the
same arithmetic as ``ParticleSampler.sample`` followed by ``FluidForceModel.add_to``
(the same inlined functions: the forces agree to the bit).  Only the rare particles
not found from their guess come back to Python, to be tried again from their
nearest grid nodes.
"""
from __future__ import annotations

import inspect
import math
from functools import cache

import numpy as np
from numba import literally, njit

from grids import MultiBlockGrid, NodeFields, ParticleSampler, sampling
from grids.sampling import FAILED, INSIDE, LocationCache
from particles.fluid_forces import (
    LANE_FIELDS,
    LANE_FLUID_VELOCITY,
    LANE_FLUID_VORTICITY,
    LANE_RADIUS,
    LANE_SPIN,
    LANE_VELOCITY,
    LAW_LANES,
    FluidForceModel,
    add_lane_forces,
    law_codes,
    laws_on_lanes,
)
from particles.neighbours import index_of_ids

MAX_INTERVAL = 50
OUTSIDE_POLICIES = ("still", "error")
#: how the fluid is sampled at the particles: interpolated on the grid (the paper's
#: mapped procedure, or plain physical-space weights), or an analytic flow's own values
METHODS = ("mapped", "physical", "exact")
#: the fluids known by name (a case file's ``fluid.medium``)
MEDIA = ("air", "water")


def medium_of(fluid):
    """The fluid named ``"air"`` or ``"water"``, or a ``fluid.Fluid`` as given."""
    import fluid as fluid_package
    if isinstance(fluid, fluid_package.Fluid):
        return fluid
    if isinstance(fluid, str) and fluid in MEDIA:
        return {"air": fluid_package.AIR, "water": fluid_package.WATER}[fluid]
    raise ValueError(f"fluid = {fluid!r} is invalid; allowed: {', '.join(repr(m) for m in MEDIA)} or a "
                     f"fluid.Fluid(density, viscosity)")


def response_times(species, fluid) -> float:
    """The shortest Stokes response time of the species in ``fluid`` [s]."""
    mu = fluid.viscosity
    return min(min(s.density * s.diameter**2 / (18 * mu), s.density * s.diameter**2 / (60 * mu))
               for s in species)


def default_interval(species, fluid, dt: float) -> int:
    """The coupling interval used when none is given: the largest with interval·Δt ≤ τ/1000."""
    tau = response_times(species, fluid)
    return int(max(1, min(MAX_INTERVAL, math.floor(tau / 1000.0 / dt))))


def settling_scale(setup, model) -> float:
    """The fastest terminal speed of the species of ``setup`` (a case or a
    :class:`Simulation`: its species and gravity) in the model's fluid [m/s]."""
    from particles.timestep import settling_speed
    g = math.hypot(*setup.gravity)
    medium = model.fluid
    return max(settling_speed(s, medium.density, medium.viscosity, model.drag, g, model.buoyancy)
               for s in setup.species)


def _check_response(species, coupling: FluidCoupling, dt: float, slip: float, vorticity: float) -> None:
    """The step and coupling interval against the response times of the fluid forces
    (``particles.timestep.check_fluid_time_step``) at the slip speed ``slip`` and the
    flow's largest ``vorticity``; raises its FluidTimeStepError."""
    from particles.timestep import check_fluid_time_step, fluid_modes
    model, medium = coupling.model, coupling.model.fluid
    modes = fluid_modes(species, medium.density, medium.viscosity, model.drag, model.torque, slip, 0.5 * vorticity)
    check_fluid_time_step(modes, dt, coupling.interval or default_interval(species, medium, dt))


def check_coupling_step(case, coupling: FluidCoupling, dem, slip_scales: dict) -> float:
    """Check the case's time step and coupling interval against the response times of
    the fluid forces at the fastest slip the case can reach: its fluid, walls and
    release speeds plus a fall (the terminal speed, or a free fall across the domain if
    that is slower).  Returns the fluid speed."""
    from particles.timestep import FluidTimeStepError

    from .case import CaseError
    slip = (slip_scales["fluid"] + slip_scales["walls"] + slip_scales["release"]
            + min(settling_scale(case, coupling.model), slip_scales["free fall"]))
    try:
        _check_response(case.species, coupling, dem.dt, slip, slip_scales["vorticity"])
    except FluidTimeStepError as exc:
        raise CaseError(f"{exc.key}: {exc}") from None
    return slip_scales["fluid"]


def flow_scales(coupling: FluidCoupling, positions: np.ndarray) -> tuple[float, float]:
    """(fastest fluid speed [m/s], largest vorticity [1/s]) of the coupling's flow: over
    the grid's nodes, or, without a grid, at ``positions`` (the particles now)."""
    if coupling.fields is not None:
        speed = max(float(np.linalg.norm(u, axis=-1).max()) for u in coupling.fields.velocity)
        vorticity = max(float(np.linalg.norm(w, axis=-1).max()) for w in coupling.fields.vorticity)
        return speed, vorticity
    flow = coupling._velocity
    if len(positions) == 0 or not _is_analytic(flow):
        return 0.0, 0.0
    return (float(np.linalg.norm(flow.velocity(positions), axis=-1).max()),
            float(np.linalg.norm(flow.vorticity(positions), axis=-1).max()))


def check_script_step(sim, coupling: FluidCoupling) -> None:
    """A script's time step and coupling interval against the fluid forces' response
    times, as :func:`check_coupling_step` does for a case file, at the fastest slip a
    script's set-up shows: the flow's speed, the walls', the particles' own at the start
    and the fastest terminal speed (a ValueError naming the limit).  Collective on MPI
    ranks: every rank checks the same scales."""
    from particles.comm import max_over_ranks
    from particles.timestep import FluidTimeStepError

    from .guards import wall_speed
    dem = sim.dem
    comm = getattr(dem, "comm", None)
    m = dem.n_owned
    speed, vorticity = flow_scales(coupling, dem.state.position[:m])
    own = float(np.linalg.norm(dem.state.velocity[:m], axis=1).max(initial=0.0))
    slip = (max_over_ranks(comm, speed + own) + wall_speed(sim.walls, sim.grid)
            + settling_scale(sim, coupling.model))
    try:
        _check_response(sim.species, coupling, dem.dt, slip, max_over_ranks(comm, vorticity))
    except FluidTimeStepError as exc:
        raise ValueError(f"add_fluid: {exc}") from None


# ------------------------------------------------------------------ the fused update

#: the grid methods' codes in the compiled kernels
_METHOD_CODE = {"mapped": 0, "physical": 1}
#: particles located before their laws are evaluated (fluid_update_kernel): a block of
#: grids.sampling's block Newton
_CHUNK = sampling.LANES
assert _CHUNK <= LAW_LANES           # (the chunk's located particles then fill the laws' lanes)


@njit(cache=True, error_model="numpy")
def fluid_update_kernel(drag_law, lift_law, torque_law, buoyancy, method, grid, block, cell, local, bodies, n,
                        fluid_density, fluid_viscosity, gravity, force_out, torque_out, missed, missed_status):
    """One coupling update of the first ``n`` particles of ``bodies`` in one pass.

    Each particle is located from its guess (block, cell, local: the location cache's
    arrays, updated in place), u_f and ω_f are interpolated there (``method`` 0
    mapped, 1 physical) and the force and torque of the laws (codes as
    ``fluid_force_kernel``'s) are added to its rows of ``force_out``/``torque_out``.
    A particle not found inside its guess's cell or by the walk gets nothing: its row
    goes to ``missed`` and its status to ``missed_status`` (the caller tries it again
    from its nearest nodes).  Returns the number missed.

    The codes and method are compile-time constants (``literally``): one cached
    specialisation per combination, as ``fluid_force_kernel``.
    """
    literally(drag_law)
    literally(lift_law)
    literally(torque_law)
    literally(buoyancy)
    literally(method)
    rec, phys, dims, offset = grid.record, grid.physical, grid.dims, grid.offset
    position, velocity, spin, radius = bodies.position, bodies.velocity, bodies.angular_velocity, bodies.radius
    g = (gravity[0], gravity[1], gravity[2])
    coef = np.empty((8, 3))
    move = np.empty(3, dtype=np.int64)
    c = np.empty(3, dtype=np.int64)
    s = np.empty(3)
    # the laws run over a chunk of located particles at a time, in lanes (one loop over
    # them is vectorised; the location's state would not fit beside them)
    rows = np.empty(_CHUNK, dtype=np.int64)
    lanes = np.zeros(LANE_FIELDS * LAW_LANES)
    # the chunk's Newton iterations run for all its particles at once (sampling.newton_block)
    work = np.zeros(sampling.BLOCK_FIELDS * _CHUNK)
    lane_base = np.empty(_CHUNK, dtype=np.int64)
    n_missed = 0
    for start in range(0, n, _CHUNK):
        count = min(_CHUNK, n - start)
        for q in range(_CHUNK):
            work[sampling.BLOCK_STATE * _CHUNK + q] = -1.0
        for q in range(count):
            p = start + q
            b = block[p]
            if b < 0:
                continue
            nj = dims[b, 1]
            nk = dims[b, 2]
            base = offset[b] + (cell[p, 0] * nj + cell[p, 1]) * nk + cell[p, 2]
            lane_base[q] = base
            sampling.block_coefficients(rec, base, nj * nk, nk, work, q)
            for d in range(3):
                work[(sampling.BLOCK_POINT + d) * _CHUNK + q] = position[p, d]
                work[(sampling.BLOCK_S + d) * _CHUNK + q] = 0.5
            work[sampling.BLOCK_STATE * _CHUNK + q] = 0.0
        sampling.newton_block(work)
        located = 0
        for q in range(count):
            p = start + q
            b = block[p]
            x0 = position[p, 0]
            x1 = position[p, 1]
            x2 = position[p, 2]
            st = INSIDE
            if b < 0:
                st = FAILED
            else:
                # the fast path of grids.sampling._locate_kernel, its Newton iterations
                # done above for the whole chunk (helpers taking these arrays would cost
                # numba's reference counting per call)
                for d in range(3):
                    c[d] = cell[p, d]
                    s[d] = work[(sampling.BLOCK_S + d) * _CHUNK + q]
                nj = dims[b, 1]
                nk = dims[b, 2]
                base = lane_base[q]
                converged = work[sampling.BLOCK_STATE * _CHUNK + q] > 0.0
                outcome = sampling.fast_path_outcome(converged, s[0], s[1], s[2], c[0], c[1], c[2],
                                                     dims[b, 0] - 2, nj - 2, nk - 2)
                if outcome != sampling.LOCATED_CLEAR:
                    st, b = sampling.settle(x0, x1, x2, b, c, s, outcome, local[p], grid, coef, move)
                    nj = dims[b, 1]
                    nk = dims[b, 2]
                    base = offset[b] + (c[0] * nj + c[1]) * nk + c[2]
                block[p] = b
                for d in range(3):
                    cell[p, d] = c[d]
                    local[p, d] = s[d]
            if st != INSIDE:
                missed[n_missed] = p
                missed_status[n_missed] = st
                n_missed += 1
                continue
            if method == 0:
                u, w = sampling.interpolate_mapped(rec, base, nj * nk, nk, s)
            else:
                u, w = sampling.interpolate_physical(phys, base, nj * nk, nk, s)
            rows[located] = p
            for d in range(3):
                lanes[(LANE_FLUID_VELOCITY + d) * LAW_LANES + located] = u[d]
                lanes[(LANE_FLUID_VORTICITY + d) * LAW_LANES + located] = w[d]
                lanes[(LANE_VELOCITY + d) * LAW_LANES + located] = velocity[p, d]
                lanes[(LANE_SPIN + d) * LAW_LANES + located] = spin[p, d]
            lanes[LANE_RADIUS * LAW_LANES + located] = radius[p]
            located += 1
        laws_on_lanes(drag_law, lift_law, torque_law, buoyancy, lanes, located, fluid_density, fluid_viscosity, g)
        add_lane_forces(lanes, rows, located, torque_law != 0, force_out, torque_out)
    return n_missed


@cache
def _update_for_codes(drag_law: int, lift_law: int, torque_law: int, with_buoyancy: int, method: int):
    """:func:`fluid_update_kernel` with the codes baked in: a thin wrapper compiled once
    per process (closures are not cached on disk); the kernel comes from the cache."""
    @njit
    def update(grid, block, cell, local, bodies, n, fluid_density, fluid_viscosity, gravity, force_out, torque_out,
               missed, missed_status):
        return fluid_update_kernel(drag_law, lift_law, torque_law, with_buoyancy, method, grid, block, cell, local,
                                   bodies, n, fluid_density, fluid_viscosity, gravity, force_out, torque_out,
                                   missed, missed_status)

    return update


def _is_analytic(flow) -> bool:
    return hasattr(flow, "velocity") and hasattr(flow, "vorticity") and callable(flow.velocity)


def _check_source(grid, velocity, method: str) -> None:
    """The grid, flow and sampling method fit together (a one-line ValueError if not)."""
    if method not in METHODS:
        raise ValueError(f"fluid method = {method!r} is unknown; valid: {', '.join(METHODS)}")
    if grid is not None and not isinstance(grid, MultiBlockGrid):
        raise ValueError(f"fluid grid = {type(grid).__name__} is invalid; allowed: a grids.MultiBlockGrid "
                         f"(grids.pipe, grids.box, ...) or None")
    if method == "exact" and not _is_analytic(velocity):
        raise ValueError(f"fluid method 'exact' needs an analytic flow (with velocity(x) and vorticity(x)), not "
                         f"{type(velocity).__name__}; allowed: a fluid.UniformFlow, PoiseuilleFlow, ...")
    if grid is None and method != "exact":
        raise ValueError(f"fluid method {method!r} interpolates on a grid and there is none; allowed: "
                         f"method 'exact' with an analytic flow, or a grid (Simulation.add_grid)")


class FluidCoupling:
    """Adds fluid forces to a DEM run.

    Parameters
    ----------
    grid : grids.MultiBlockGrid holding the fluid, or None: the fluid fills all space and
        ``velocity`` is an analytic flow, evaluated exactly at the particles
    velocity : node velocities (NodeFields, a solver's {block name: (ni, nj, nk, 3)}, or a
        sequence of (ni, nj, nk, 3) per block),
        a flow object with ``velocity(x)`` (and optionally ``vorticity(x)``, used exactly),
        or a callable u(x) or u(x, t)
    model : particles.fluid_forces.FluidForceModel (fluid and laws by name)
    interval : DEM steps between fluid-force evaluations (default: from the response time)
    field_interval : steps between re-evaluations of a time-dependent ``velocity(x, t)``
    method : "mapped" (the paper's procedure) or "physical" interpolation on the grid, or
        "exact": the analytic flow's own velocity and vorticity (the only choice without a grid)
    outside : what a particle outside the grid feels: "still" (nothing) or "error" (the run stops)
    """

    def __init__(self, grid, velocity, model: FluidForceModel, interval: int | None = None,
                 field_interval: int = 100, method: str = "mapped", outside: str = "still"):
        _check_source(grid, velocity, method)
        if outside not in OUTSIDE_POLICIES:
            raise ValueError(f"fluid outside = {outside!r} is unknown; valid: {', '.join(OUTSIDE_POLICIES)}")
        if interval is not None and not (isinstance(interval, int) and interval >= 1):
            raise ValueError(f"fluid interval = {interval!r} is invalid; allowed: an integer >= 1 (steps)")
        if not (isinstance(field_interval, int) and field_interval >= 1):
            raise ValueError(f"fluid field_interval = {field_interval!r} is invalid; allowed: an integer >= 1")
        self.grid = grid
        self.model = model
        self.method = method
        self.outside = outside
        self.interval = interval
        self.field_interval = field_interval
        self._velocity = velocity
        self._time_dependent = callable(velocity) and not hasattr(velocity, "velocity") \
            and len(inspect.signature(velocity).parameters) >= 2
        self.fields = None if grid is None else self._fields_at(0.0)
        self.sampler = None if grid is None else ParticleSampler(grid, self.fields)
        self._cache = None
        self._cache_ids = None
        self._unplaced = None       # rows of the cache with no guess yet (None: none)
        self._missed = np.empty(0, dtype=np.int64)          # the fused update's misses, reused
        self._missed_status = np.empty(0, dtype=np.int64)
        self._field_step = 0
        self.evaluations = 0

    def _fields_at(self, t: float) -> NodeFields:
        v = self._velocity
        if isinstance(v, NodeFields):
            return v
        if hasattr(v, "velocity"):
            vort = getattr(v, "vorticity", None)
            return NodeFields.from_function(self.grid, v.velocity, vort)
        if callable(v):
            f = (lambda x: v(x, t)) if self._time_dependent else v
            return NodeFields.from_function(self.grid, f)
        if isinstance(v, dict):          # a solver's {block name: node velocities}
            missing = [b.name for b in self.grid.blocks if b.name not in v]
            if missing:
                raise ValueError(f"fluid velocity has no values for block(s) {', '.join(missing)}")
            return NodeFields.from_arrays(self.grid, [v[b.name] for b in self.grid.blocks])
        return NodeFields.from_arrays(self.grid, list(v))

    def attach(self, dem) -> FluidCoupling:
        """Add this coupling's forces to ``dem`` from the next step on."""
        if self.interval is None:
            self.interval = default_interval(dem.species, self.model.fluid, dem.dt)
        dem.enable_external_forces()
        dem.external_forces.append(self)
        dem.external_interval = self.interval if len(dem.external_forces) == 1 \
            else math.gcd(dem.external_interval, self.interval)
        self(dem)           # the forces of the current state belong to this step
        return self

    def _sample(self, dem, n: int):
        """(u_f, ω_f, inside) at this rank's n owned particles."""
        x = dem.state.position[:n]
        if self.grid is None:
            return self._velocity.velocity(x), self._velocity.vorticity(x), np.ones(n, bool)
        cache = self._location_cache(dem, n)
        if self.method != "exact":
            return self.sampler.sample(x, cache, self.method)
        inside = ~self.sampler.locate(x, cache).outside
        u, w = np.zeros((n, 3)), np.zeros((n, 3))
        u[inside] = self._velocity.velocity(x[inside])
        w[inside] = self._velocity.vorticity(x[inside])
        return u, w, inside

    def _location_cache(self, dem, n: int) -> LocationCache:
        """The per-particle location guesses, following the particles through renumbering
        and migration by their global ids.  The common case, the same particles in the
        same rows as last time, is one comparison of the ids; otherwise the guesses are
        carried over by id and the rows of particles new here are noted in
        ``_unplaced`` (block −1 until they are cold-started)."""
        ids = dem.state.ids[:n]
        if self._cache is not None and np.array_equal(self._cache_ids, ids):
            return self._cache
        fresh = LocationCache.cold(n)
        known = np.zeros(n, bool)
        if self._cache is not None and len(self._cache_ids):
            where = index_of_ids(self._cache_ids, size=max(int(ids.max(initial=0)), int(self._cache_ids.max())) + 1)
            old = where[ids]
            known = old >= 0
            fresh.block[known] = self._cache.block[old[known]]
            fresh.cell[known] = self._cache.cell[old[known]]
            fresh.local[known] = self._cache.local[old[known]]
        self._cache, self._cache_ids = fresh, ids.copy()
        self._unplaced = np.flatnonzero(fresh.block < 0) if not known.all() else None
        return fresh

    def _add_on_grid(self, dem, n: int) -> None:
        """The forces of the grid methods into ``dem.external_force/torque[:n]``: the
        fused kernel, then the particles it missed (tried again from their nearest
        nodes; still outside: nothing acts, not even buoyancy)."""
        st = dem.state
        model = self.model
        method = _METHOD_CODE[self.method]
        if dem.external_force.shape[0] < n or dem.external_torque.shape[0] < n:    # the kernel writes rows < n
            raise ValueError(f"the engine holds external forces for {dem.external_force.shape[0]} particles and owns "
                             f"{n}; allowed: one row per particle (DEM.enable_external_forces)")
        cache = self._location_cache(dem, n)
        if self._unplaced is not None:
            self.sampler.cold_start(st.position[:n], cache, self._unplaced)
            self._unplaced = None
        if len(self._missed) < n:
            self._missed = np.empty(n, dtype=np.int64)
            self._missed_status = np.empty(n, dtype=np.int64)
        stop = self.outside == "error"
        if stop:            # a stopped update adds nothing: keep what it adds to
            held = dem.external_force[:n].copy(), dem.external_torque[:n].copy()
        update = _update_for_codes(*law_codes(model.drag, model.lift, model.torque), int(model.buoyancy), method)
        n_missed = update(self.sampler.arrays, cache.block, cache.cell, cache.local, dem.bodies, n,
                          float(model.fluid.density), float(model.fluid.viscosity), dem.gravity,
                          dem.external_force, dem.external_torque, self._missed, self._missed_status)
        outside_rows = self._missed[:0]
        if n_missed:
            rows = self._missed[:n_missed].copy()
            status, u, w = self.sampler.confirm(st.position[:n], cache, rows, self._missed_status[:n_missed], method)
            self.sampler.warn_unsettled(status, stacklevel=2)
            found = status == INSIDE
            if found.any():
                at = rows[found]
                force, torque = np.zeros((len(at), 3)), np.zeros((len(at), 3))
                model.add_to(np.ascontiguousarray(u[found]), np.ascontiguousarray(w[found]), st.velocity[at],
                             st.angular_velocity[at], st.radius[at], st.mass[at], dem.gravity, force, torque)
                dem.external_force[at] += force
                dem.external_torque[at] += torque
            outside_rows = rows[~found]
        # collective on MPI ranks: every rank takes part, outside particles or not
        if stop and (len(outside_rows) or hasattr(dem, "comm")):
            from .guards import RunStopped, stop_on_first
            outside = np.zeros(n, bool)
            outside[outside_rows] = True
            try:
                stop_on_first(dem, outside, lambda row: "has left the grid, not through an inlet or outlet")
            except RunStopped:
                dem.external_force[:n], dem.external_torque[:n] = held
                raise

    def __call__(self, dem):
        st = dem.state
        n = dem.n_owned
        step = dem.step_count
        if self._time_dependent and step - self._field_step >= self.field_interval:
            self._field_step = step
            self.fields = self._fields_at(dem.time)
            self.sampler = ParticleSampler(self.grid, self.fields)
        if self.grid is not None and self.method in _METHOD_CODE:
            self._add_on_grid(dem, n)
            self.evaluations += 1
            return
        u, w, inside = self._sample(dem, n)
        if not np.all(inside):
            if self.outside == "error":
                from .guards import stop_on_first
                stop_on_first(dem, ~inside, lambda row: "has left the grid, not through an inlet or outlet")
            u = np.where(inside[:, None], u, 0.0)
            w = np.where(inside[:, None], w, 0.0)
        force = np.zeros((n, 3))
        torque = np.zeros((n, 3))
        self.model.add_to(np.ascontiguousarray(u), np.ascontiguousarray(w), st.velocity[:n],
                          st.angular_velocity[:n], st.radius[:n], st.mass[:n], dem.gravity, force, torque)
        outside_rows = ~inside
        if np.any(outside_rows):
            # outside the fluid nothing acts, not even buoyancy
            force[outside_rows] = 0.0
            torque[outside_rows] = 0.0
        dem.external_force[:n] += force
        dem.external_torque[:n] += torque
        self.evaluations += 1
