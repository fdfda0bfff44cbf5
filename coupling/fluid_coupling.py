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
"""
from __future__ import annotations

import inspect
import math

import numpy as np

from grids import MultiBlockGrid, NodeFields, ParticleSampler
from grids.sampling import LocationCache
from particles.fluid_forces import FluidForceModel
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
        and migration by their global ids."""
        ids = dem.state.ids[:n]
        if self._cache is not None and self._cache_ids is not None and np.array_equal(self._cache_ids, ids):
            return self._cache
        fresh = LocationCache.cold(n)
        if self._cache is not None and len(self._cache_ids):
            where = index_of_ids(self._cache_ids, size=max(int(ids.max(initial=0)), int(self._cache_ids.max())) + 1)
            old = where[ids]
            known = old >= 0
            fresh.block[known] = self._cache.block[old[known]]
            fresh.cell[known] = self._cache.cell[old[known]]
            fresh.local[known] = self._cache.local[old[known]]
        self._cache, self._cache_ids = fresh, ids.copy()
        return fresh

    def __call__(self, dem):
        st = dem.state
        n = dem.n_owned
        step = dem.step_count
        if self._time_dependent and step - self._field_step >= self.field_interval:
            self._field_step = step
            self.fields = self._fields_at(dem.time)
            self.sampler = ParticleSampler(self.grid, self.fields)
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
