"""From a validated :class:`Case` to a ready :class:`Simulation` (the command line's and
the examples' one way in): walls, particles, grid, fluid coupling, outlets."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .case import Case, CaseError
from .fluid_coupling import check_coupling_step, flow_scales, medium_of, settling_scale
from .guards import EscapeGuard, SpeedGuard, check_travel, speed_bound, speed_scales  # noqa: F401 (EscapeGuard: API)
from .simulation import Simulation


@dataclass
class Run:
    """A built run: the simulation and the parts a caller may want to look at."""

    case: Case
    sim: Simulation
    grid: object = None
    coupling: object = None
    exits: object = None


def fluid_of(spec: dict):
    """The fluid of a [fluid] table: its medium by name, or its density and viscosity."""
    import fluid
    if "medium" in spec:
        return medium_of(spec["medium"])
    return fluid.Fluid(density=spec["density"], viscosity=spec["viscosity"])


def flow_of(spec: dict, grid, medium):
    """The fluid velocity the [fluid] table asks for, on ``grid``."""
    import fluid
    flow = spec["flow"]
    if flow == "still":
        return fluid.UniformFlow((0.0, 0.0, 0.0))
    if flow == "uniform":
        return fluid.UniformFlow(spec["velocity"])
    if flow == "solid-body":
        return fluid.SolidBodyRotation(spec["angular_velocity"])
    if flow == "file":
        return _imported_velocity(spec["file"], grid)
    inlet = None
    if any(f.kind == "inlet" for b in grid.blocks for f in b.faces.values()):
        if spec.get("inlet_mean_velocity") is None:
            raise CaseError("fluid.inlet_mean_velocity is needed: the grid has inlets")
        inlet = fluid.poiseuille_inlets(grid, spec["inlet_mean_velocity"])
    solve = fluid.solve_stokes if flow == "stokes" else fluid.solve_navier_stokes
    return solve(grid, medium, inlet_profile=inlet)


def _imported_velocity(path: str, grid):
    """The velocity of ``fluid.file`` on the grid; a file that is missing or that the
    reader cannot take is a CaseError (whatever the reader raises: it is the user's file)."""
    import os

    import fluid
    if not os.path.isfile(path) or not os.access(path, os.R_OK):
        raise CaseError(f"fluid.file = {path!r} is not a readable file; allowed: a velocity field that meshio "
                        f"reads (.vtu, .vtk, .xdmf, ...), its path relative to where bfcdem runs")
    try:
        return fluid.import_velocity(path, grid)
    except Exception as exc:          # noqa: BLE001 (third-party readers raise anything)
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise CaseError(f"fluid.file = {path!r} cannot be used: {text}") from None


def layout_for(case: Case, n_ranks: int, grid=None):
    """The rank layout of a parallel run: the drum's axial sub-blocks, else the grid's
    blocks; a layout that does not fit is a CaseError."""
    from particles.parallel import GridLayout, SlabLayout
    if case.drum is not None:
        try:
            return SlabLayout.drum(case.drum, n_ranks, case.sub_blocks,
                                   balance=True if case.balance is None else case.balance)
        except ValueError as exc:
            raise CaseError(f"parallel.sub_blocks: {exc}") from None
    try:
        if grid is None and case.grid is not None:
            grid = make_grid(case)
        if grid is not None:
            return GridLayout(grid, n_ranks)
    except ValueError as exc:
        raise CaseError(f"parallel: {exc}") from None
    raise CaseError("parallel runs need a [drum] or a [grid] to split into sub-blocks")


def make_grid(case: Case):
    """The grid of the case's [grid] table, from its builder (a CaseError on bad options)."""
    import grids.builders
    try:
        return getattr(grids.builders, case.grid["builder"])(**case.grid.get("options", {}))
    except (TypeError, ValueError) as exc:
        raise CaseError(f"grid: {exc}") from None


def build(case: Case, n_ranks: int = 1, exit_check_every: int = 100, comm=None, parallel: bool = False) -> Run:
    """Walls, particles, fluid and outlets of ``case``, ready to run (on ``n_ranks``
    MPI ranks when more than one: every rank calls this).  The parts are added through
    the script API (:meth:`Simulation.add_grid`, :meth:`Simulation.add_fluid`), as a
    script would add them; the case's checks of the time step and speeds come on top."""
    from particles.timestep import TimeStepError

    grid = make_grid(case) if case.grid is not None else None
    layout = layout_for(case, n_ranks, grid) if (n_ranks > 1 or parallel) else None
    sim = Simulation(case.species, walls=case.walls, dt=case.dt, gravity=case.gravity, skin=case.skin,
                     layout=layout, comm=comm, law=case.contact_laws)
    if grid is not None:        # walls = false: the grid only carries the fluid
        sim.add_grid(grid, walls=case.grid.get("walls", True), exit_check_every=exit_check_every)
    state = _initial_particles(case)
    check_start(state, case.drum, grid, sim.walls)
    sim.add_state(state)
    try:
        sim.start()
    except TimeStepError as exc:
        raise CaseError(f"{exc.key}: {exc}") from None
    run = Run(case=case, sim=sim, grid=grid)
    if case.drum is not None:
        sim.every(exit_check_every, EscapeGuard(case.drum))
    fluid_speed, settling = 0.0, math.inf
    if case.fluid is not None:
        f = case.fluid
        medium = fluid_of(f)
        # (added after the start: a time step the contacts refuse is told before a flow solve)
        coupling = sim.add_fluid(medium, flow_of(f, grid, medium), drag=f["drag"], lift=f["lift"],
                                 torque=f["torque"], buoyancy=f["buoyancy"], interval=f.get("interval"),
                                 method=f["method"], check_step=False)     # checked below, with the case's scales
        slip = _slip_scales(case, grid, coupling)
        settling = settling_scale(case, coupling.model)
        check_travel(case, speed_scales(case, sim.dem, grid, slip["fluid"], settling))
        fluid_speed = check_coupling_step(case, coupling, sim.dem, slip)
        run.coupling = coupling
    scales = speed_scales(case, sim.dem, grid, fluid_speed, settling)
    check_travel(case, scales)
    bound, why = speed_bound(scales)
    sim.every(exit_check_every, SpeedGuard(bound, why))     # before the outlets take anyone out
    sim.guard_exits()
    run.exits = sim.exit_recorder
    return run


def _initial_particles(case: Case):
    """The case's fill of the drum or release in a box (a CaseError naming the table)."""
    try:
        if case.fill is not None:
            from .fill import fill_drum
            f = case.fill
            return fill_drum(case.drum, case.species, f["counts"], method=f["method"], arrangement=f["arrangement"],
                             seed=f["seed"], gap=f["gap"])
        from .transport import release_in_box
        r = case.release
        return release_in_box(case.species, r["counts"], r["lower"], r["upper"], seed=r["seed"],
                              velocity=r["velocity"])
    except ValueError as exc:
        raise CaseError(f"{'fill' if case.fill is not None else 'release'}: {exc}") from None


def _slip_scales(case: Case, grid, coupling) -> dict:
    """Speeds [m/s] for the Reynolds numbers of the coupling check: the fastest wall,
    the fluid, the release, and a free fall across the domain."""
    from .guards import domain_extent, wall_speed
    fluid_speed, vorticity = flow_scales(coupling, np.zeros((0, 3)))     # a case's fluid is on its grid
    release = float(np.linalg.norm(case.release["velocity"])) if case.release is not None else 0.0
    walls = wall_speed(case.walls, grid if case.grid.get("walls", True) else None)
    g = float(math.hypot(*case.gravity))
    return {"fluid": fluid_speed, "vorticity": vorticity, "walls": walls, "release": release,
            "free fall": float(np.sqrt(2.0 * g * domain_extent(case, grid)))}


#: overlap allowed between particles at the start, as a fraction of the smaller diameter
START_OVERLAP_TOLERANCE = 0.01


def check_start(state, drum=None, grid=None, walls=()):
    """The initial particles must lie inside the domain and overlap each other and the
    ``walls`` at most by :data:`START_OVERLAP_TOLERANCE`; a CaseError names the first
    offender."""
    from scipy.spatial import cKDTree
    if state.n == 0:
        return
    if drum is not None:
        inside = drum.contains(state.position, state.radius)
        if not inside.all():
            p = int(np.flatnonzero(~inside)[0])
            raise CaseError(f"particle {int(state.ids[p])} at {state.position[p].tolist()} (radius "
                            f"{state.radius[p]:.3g} m) is not inside the drum at the start")
    if grid is not None:
        import grids
        loc = grids.ParticleSampler(grid).locate(state.position)
        if loc.outside.any():
            p = int(np.flatnonzero(loc.outside)[0])
            raise CaseError(f"particle {int(state.ids[p])} at {state.position[p].tolist()} is outside the grid "
                            f"at the start")
    _check_wall_overlaps(state, walls)
    tree = cKDTree(state.position)
    pairs = tree.query_pairs(2.0 * float(state.radius.max()), output_type="ndarray")
    if len(pairs):
        a, b = pairs[:, 0], pairs[:, 1]
        d = np.linalg.norm(state.position[a] - state.position[b], axis=1)
        overlap = state.radius[a] + state.radius[b] - d
        limit = START_OVERLAP_TOLERANCE * 2.0 * np.minimum(state.radius[a], state.radius[b])
        bad = np.flatnonzero(overlap > limit)
        if len(bad):
            k = bad[0]
            raise CaseError(f"particles {int(state.ids[a[k]])} and {int(state.ids[b[k]])} overlap by "
                            f"{overlap[k]:.3g} m at the start; allowed: {START_OVERLAP_TOLERANCE:.0%} of the "
                            f"smaller diameter")


def _check_wall_overlaps(state, walls):
    """No particle may start inside or behind a wall (beyond the overlap tolerance)."""
    from particles.walls import WallSet, deepest_wall_overlaps
    wall_set = WallSet(list(walls))
    if not wall_set.n_elements:
        return
    overlap, element = deepest_wall_overlaps(state.position, state.radius, wall_set.element_type,
                                             wall_set.element_params)
    bad = np.flatnonzero(overlap > START_OVERLAP_TOLERANCE * 2.0 * state.radius)
    if len(bad):
        p = int(bad[0])
        wall = wall_set.walls[wall_set.element_wall[element[p]]]
        raise CaseError(f"particle {int(state.ids[p])} at {state.position[p].tolist()} "
                        f"(radius {state.radius[p]:.3g} m) "
                        f"overlaps the wall {getattr(wall, 'name', type(wall).__name__)!r} by {overlap[p]:.3g} m at "
                        f"the start (it lies in or behind it); allowed: {START_OVERLAP_TOLERANCE:.0%} of its diameter")


def trajectories_png(path, tracks: dict, grid=None, title: str = ""):
    """Particle paths (``tracks[id]`` = list of positions) over the grid's wall outline:
    top (x–y) and side (x–z) views."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    if grid is not None:
        import grids
        tri = grids.wall_triangles(grid).vertices
        for ax, (a, b) in zip(axes, ((0, 1), (0, 2)), strict=True):
            ax.scatter(tri[:, :, a].ravel() * 1e3, tri[:, :, b].ravel() * 1e3, s=0.2, c="0.8")
    cmap = plt.get_cmap("viridis")
    for k, (_pid, pts) in enumerate(sorted(tracks.items())):
        p = np.asarray(pts) * 1e3
        for ax, (a, b) in zip(axes, ((0, 1), (0, 2)), strict=True):
            ax.plot(p[:, a], p[:, b], "-", lw=0.8, color=cmap(k / max(1, len(tracks) - 1)))
            ax.plot(p[-1, a], p[-1, b], "o", ms=2, color=cmap(k / max(1, len(tracks) - 1)))
    for ax, labels in zip(axes, (("x [mm]", "y [mm]"), ("x [mm]", "z [mm]")), strict=True):
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
        ax.set_aspect("equal")
    axes[0].set_title("top view")
    axes[1].set_title("side view")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    from pathlib import Path

    from .output import _atomic
    _atomic(Path(path), lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)
