"""The script API: species, walls and particles from Python, a fluid, a run, arrays back.

    sim = Simulation([glass], dt=1e-7, gravity=(0, 0, 0))
    sim.add_particles("glass", positions=[[0, 0, 0], [2.1e-3, 0, 0]],
                      velocities=[[0.5, 0, 0], [-0.5, 0, 0]])
    sim.run(steps=2000)
    sim.state()["velocity"]

A one-way coupled study adds a grid (its walls, inlets and outlets) and a fluid, by the
same calls that a case file's ``[grid]`` and ``[fluid]`` tables make:

    sim.add_grid(grids.pipe(radius=0.005, length=0.1))
    sim.add_fluid("water", fluid.PoiseuilleFlow(0.005, 0.02), drag="schiller-naumann",
                  lift="none", torque="stokes")

Still fluid needs no grid: ``sim.add_fluid("water")``.  A wall from a mesh file:
``sim.add_mesh_wall("drum.stl", angular_velocity=(5.8, 0, 0), moves="surface")``.  Arrays handed back are copies, in
the order of the particles' global ids.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Iterable

import numpy as np

from particles.comm import any_rank
from particles.dem import DEM, Contacts
from particles.laws import DEFAULT_LAW, contact_laws
from particles.species import Species
from particles.state import ParticleState

from .fluid_coupling import FluidCoupling, check_script_step, medium_of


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
    law : the contact laws, a ``particles.laws.ContactLaws`` (per species pair, for the
        walls, the walls' material), or one law's name in ``particles.laws.LAWS`` for every
        contact (default ``"linear"``, the paper's)

    Attributes
    ----------
    grid : the grid given to :meth:`add_grid`, or None
    coupling : the :class:`coupling.FluidCoupling` made by :meth:`add_fluid`, or None
    exit_recorder : the ``ExitRecorder`` of a grid with inlets or outlets (see :attr:`exits`)
    """

    def __init__(self, species: list[Species], walls: Iterable = (), dt: float = 1e-5,
                 gravity=(0.0, 0.0, -9.81), skin: float | None = None, layout=None, comm=None,
                 law=DEFAULT_LAW):
        self.species = list(species)
        self.law = contact_laws(law)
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
        self.grid = None
        self._exit_check_every = 100
        self._exits_guarded = False
        self.exit_recorder = None
        self.coupling: FluidCoupling | None = None

    # -- particles -------------------------------------------------------------
    def species_index(self, name: str | int) -> int:
        """The index of a species given by name or index (a ValueError naming the valid ones)."""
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

    # -- walls -------------------------------------------------------------------
    def add_mesh_wall(self, file, scale: float = 1.0, offset=(0.0, 0.0, 0.0), flip: bool = False,
                      open: bool = False, velocity=(0.0, 0.0, 0.0), angular_velocity=(0.0, 0.0, 0.0),
                      origin=(0.0, 0.0, 0.0), moves: str = "triangles", name: str | None = None,
                      orient: str | None = None):
        """Add the triangle mesh in ``file`` (STL, OBJ, anything meshio reads) as a wall,
        as a case file's ``[[walls]] type = "mesh"`` does; returns the wall
        (``particles.walls.Triangles``).  x → ``scale`` x + ``offset``; ``flip`` reverses
        every normal (they must point to the particles); ``open`` allows edges of one
        triangle (a plate, a chute); ``orient`` ("inward" or "outward") re-winds a closed
        mesh whose triangles disagree, its normals into or out of the volume it encloses;
        the rigid motion is ``velocity`` and
        ``angular_velocity`` [rad/s] about ``origin``, followed by the triangles
        (``moves="triangles"``) or only by the surface velocity (``"surface"``: a surface
        of revolution turning about its own axis).  Only before the first step."""
        from .mesh_walls import mesh_wall
        if self.dem is not None:
            raise RuntimeError("walls can only be added before the first step")
        wall = mesh_wall(file, scale, offset, flip, open, velocity, angular_velocity, origin, moves, name, orient)
        self.walls.append(wall)
        return wall

    # -- the grid and the fluid ----------------------------------------------------
    def add_grid(self, grid, walls: bool = True, exit_check_every: int = 100) -> None:
        """Add a multi-block grid (``grids.pipe``, ``grids.pipe_bend``, ``grids.box``, ...).

        Its wall faces become DEM walls (unless ``walls=False``: the grid only carries
        the fluid).  Every ``exit_check_every`` steps the particles that have left it
        through an inlet or outlet are taken out of the run and recorded (:attr:`exits`);
        one that left it anywhere else stops the run.  One grid, before the first step.
        """
        import grids
        if self.dem is not None:
            raise RuntimeError("the grid can only be added before the first step")
        if self.grid is not None:
            raise ValueError("add_grid: this simulation has a grid already; allowed: one grid")
        if not isinstance(grid, grids.MultiBlockGrid):
            raise ValueError(f"add_grid: grid = {type(grid).__name__} is invalid; allowed: a grids.MultiBlockGrid "
                             f"(grids.pipe, grids.pipe_bend, grids.box, ...)")
        if not isinstance(walls, bool):
            raise ValueError(f"add_grid: walls = {walls!r} is invalid; allowed: True or False")
        if not (isinstance(exit_check_every, int) and exit_check_every > 0):
            raise ValueError(f"add_grid: exit_check_every = {exit_check_every!r} is invalid; allowed: an integer > 0")
        if walls:
            from .transport import grid_walls
            self.walls.append(grid_walls(grid))
        self.grid = grid
        self._exit_check_every = exit_check_every

    def add_fluid(self, fluid, flow="still", *, drag: str = "schiller-naumann",
                  lift: str = "oesterle-bui-dinh", torque: str = "dennis-singh-ingham", buoyancy: bool = True,
                  interval: int | None = None, method: str | None = None, check_step: bool = True) -> FluidCoupling:
        """Add a fluid that pushes the particles (one-way coupling); returns the coupling.

        fluid : ``"air"``, ``"water"`` or a ``fluid.Fluid(density, viscosity)``
        flow : ``"still"``; an analytic flow (``fluid.UniformFlow``, ``fluid.PoiseuilleFlow``,
            ``fluid.SolidBodyRotation``, ...); or, on the grid of :meth:`add_grid`, a
            solver's node velocities (``fluid.solve_stokes``, ``fluid.solve_navier_stokes``),
            an imported field (``fluid.import_velocity``) or a callable u(x) or u(x, t)
        drag, lift, torque : the laws by name (``particles.fluid_forces.DRAG_LAWS``,
            ``LIFT_LAWS``, ``TORQUE_LAWS``: drag, Magnus lift, rotational damping)
        buoyancy : add −ρ_f V g
        interval : steps between fluid-force evaluations (default: from the response time)
        method : ``"mapped"`` (default with a grid) or ``"physical"`` interpolation on the
            grid, or ``"exact"``: the analytic flow's own values (default without a grid,
            where the fluid fills all space)
        check_step : check the time step and interval against the fluid forces' response
            times when the engine starts (``fluid_coupling.check_script_step``: at the
            flow's, the walls' and the particles' speeds plus the fastest terminal speed);
            a case file's run checks them itself, with the case's own scales

        Before the first step the fluid acts from the first step on; later, from the next.
        """
        import fluid as fluid_package
        from particles.fluid_forces import FluidForceModel
        if self.coupling is not None:
            raise ValueError("add_fluid: this simulation has a fluid already; allowed: one fluid")
        if isinstance(flow, str):
            if flow != "still":
                raise ValueError(f"add_fluid: flow = {flow!r} is unknown; allowed: 'still', an analytic flow "
                                 f"(fluid.UniformFlow, ...), node velocities (fluid.solve_stokes) or a callable")
            flow = fluid_package.UniformFlow((0.0, 0.0, 0.0))
        if method is None:
            method = "exact" if self.grid is None else "mapped"
        model = FluidForceModel(medium_of(fluid), drag=drag, lift=lift, torque=torque, buoyancy=buoyancy)
        self.coupling = FluidCoupling(self.grid, flow, model, interval=interval, method=method)
        self._check_fluid_step = bool(check_step)
        if self.dem is not None:
            self._attach_fluid()
        return self.coupling

    def _attach_fluid(self):
        if self._check_fluid_step:
            check_script_step(self, self.coupling)
        self.coupling.attach(self.dem)

    def guard_exits(self) -> None:
        """Start watching the grid's openings (see :meth:`add_grid`) now, among the
        :meth:`every` callbacks given so far; the first :meth:`run` does it otherwise.
        In a closed grid with a fluid the coupling's own location watches (no extra cost)."""
        if self.grid is None or self._exits_guarded:
            return
        import grids

        from .transport import ExitRecorder
        self.start()
        self._exits_guarded = True
        openings = any(f.kind in ("inlet", "outlet") for b in self.grid.blocks for f in b.faces.values())
        on_grid = self.coupling is not None and self.coupling.grid is self.grid
        if on_grid and not openings:
            self.coupling.outside = "error"
            return
        sampler = self.coupling.sampler if on_grid else grids.ParticleSampler(self.grid)
        recorder = ExitRecorder(sampler, check_time=self._exit_check_every * self.dem.dt)
        self.every(self._exit_check_every, recorder)
        if openings:
            self.exit_recorder = recorder

    @property
    def exits(self) -> list:
        """The particles taken out through the grid's inlets and outlets, in order:
        (time [s], id, position (3,), velocity (3,)) each."""
        return [] if self.exit_recorder is None else list(self.exit_recorder.exits)

    # -- the engine ----------------------------------------------------------------
    def start(self) -> Simulation:
        """Build the engine now (the first :meth:`run` does it otherwise): the time step
        is checked, the forces of the initial state computed and the fluid attached."""
        if self.dem is None:
            state = ParticleState.concatenate(self._pending) if self._pending else ParticleState.empty()
            if self.layout is not None:
                from particles.parallel import ParallelDEM
                self.dem = ParallelDEM(self.species, state, self.layout, walls=self.walls, dt=self.dt,
                                       gravity=self.gravity, skin=self.skin, comm=self.comm, law=self.law)
            else:
                self.dem = DEM(self.species, state, walls=self.walls, dt=self.dt, gravity=self.gravity,
                               skin=self.skin, law=self.law)
            self._pending = []
            if self.coupling is not None:
                self._attach_fluid()
        return self

    # -- running -----------------------------------------------------------------
    def every(self, steps: int, callback: Callable[[Simulation], None]) -> None:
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
        return any_rank(self.dem.comm if self.layout is not None else None, self._stop_requested)

    def run(self, steps: int | None = None, duration: float | None = None,
            progress: Callable[[int, int, float], None] | None = None) -> Simulation:
        """Advance by ``steps`` steps or by ``duration`` seconds of simulated time."""
        if (steps is None) == (duration is None):
            raise ValueError("run: give exactly one of steps or duration")
        self.start()
        self.guard_exits()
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
        """The simulated time [s]."""
        return 0.0 if self.dem is None else self.dem.time

    @property
    def step_count(self) -> int:
        """The steps taken."""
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
        self.start()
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
        self.start()
        return self.dem.contacts()

    def kinetic_energy(self) -> float:
        """Translational plus rotational kinetic energy [J] (of this rank's own particles in a parallel run)."""
        self.start()
        return self.dem.kinetic_energy()
