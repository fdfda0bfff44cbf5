"""From a validated :class:`Case` to a ready :class:`Simulation` (the command line's and
the examples' one way in): walls, particles, grid, fluid coupling, outlets."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .case import Case, CaseError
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
    import fluid
    if "medium" in spec:
        return {"air": fluid.AIR, "water": fluid.WATER}[spec["medium"]]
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
        try:
            return fluid.import_velocity(spec["file"], grid)
        except (OSError, ValueError) as exc:
            raise CaseError(f"fluid.file: {exc}") from None
    inlet = None
    if any(f.kind == "inlet" for b in grid.blocks for f in b.faces.values()):
        if spec.get("inlet_mean_velocity") is None:
            raise CaseError("fluid.inlet_mean_velocity is needed: the grid has inlets")
        inlet = fluid.poiseuille_inlets(grid, spec["inlet_mean_velocity"])
    solve = fluid.solve_stokes if flow == "stokes" else fluid.solve_navier_stokes
    return solve(grid, medium, inlet_profile=inlet)


def layout_for(case: Case, n_ranks: int, grid=None):
    """The rank layout of a parallel run: the drum's axial sub-blocks, else the grid's
    blocks; a layout that does not fit is a CaseError."""
    from particles.parallel import GridLayout, SlabLayout
    if case.drum is not None:
        try:
            return SlabLayout.drum(case.drum, n_ranks, case.sub_blocks)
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
    import grids.builders
    try:
        return getattr(grids.builders, case.grid["builder"])(**case.grid.get("options", {}))
    except (TypeError, ValueError) as exc:
        raise CaseError(f"grid: {exc}") from None


def build(case: Case, n_ranks: int = 1, exit_check_every: int = 100, comm=None, parallel: bool = False) -> Run:
    """Walls, particles, fluid and outlets of ``case``, ready to run (on ``n_ranks``
    MPI ranks when more than one: every rank calls this)."""
    from particles.fluid_forces import FluidForceModel
    from particles.timestep import TimeStepError

    walls = list(case.walls)
    grid = None
    if case.grid is not None:
        from .transport import grid_walls
        grid = make_grid(case)
        walls.append(grid_walls(grid))
    layout = layout_for(case, n_ranks, grid) if (n_ranks > 1 or parallel) else None
    try:
        if case.fill is not None:
            from .fill import fill_drum
            state = fill_drum(case.drum, case.species, case.fill["counts"], method=case.fill["method"],
                              arrangement=case.fill["arrangement"], seed=case.fill["seed"], gap=case.fill["gap"])
        else:
            from .transport import release_in_box
            r = case.release
            state = release_in_box(case.species, r["counts"], r["lower"], r["upper"], seed=r["seed"],
                                   velocity=r["velocity"])
    except ValueError as exc:
        raise CaseError(f"{'fill' if case.fill is not None else 'release'}: {exc}") from None
    sim = Simulation(case.species, walls=walls, dt=case.dt, gravity=case.gravity, skin=case.skin, layout=layout,
                     comm=comm)
    sim.add_state(state)
    try:
        sim._start()
    except TimeStepError as exc:
        raise CaseError(f"time.step: {exc}") from None
    run = Run(case=case, sim=sim, grid=grid)
    if case.fluid is not None:
        from .fluid_coupling import FluidCoupling
        medium = fluid_of(case.fluid)
        model = FluidForceModel(medium, drag=case.fluid["drag"], lift=case.fluid["lift"],
                                torque=case.fluid["torque"], buoyancy=case.fluid["buoyancy"])
        velocity = flow_of(case.fluid, grid, medium)
        run.coupling = FluidCoupling(grid, velocity, model, interval=case.fluid.get("interval"),
                                     method=case.fluid["method"]).attach(sim.dem)
    if grid is not None and any(f.kind in ("inlet", "outlet") for b in grid.blocks for f in b.faces.values()):
        import grids
        from .transport import ExitRecorder
        sampler = run.coupling.sampler if run.coupling is not None else grids.ParticleSampler(grid)
        run.exits = ExitRecorder(sampler)
        sim.every(exit_check_every, run.exits)
    return run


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
        for ax, (a, b) in zip(axes, ((0, 1), (0, 2))):
            ax.scatter(tri[:, :, a].ravel() * 1e3, tri[:, :, b].ravel() * 1e3, s=0.2, c="0.8")
    cmap = plt.get_cmap("viridis")
    for k, (pid, pts) in enumerate(sorted(tracks.items())):
        p = np.asarray(pts) * 1e3
        for ax, (a, b) in zip(axes, ((0, 1), (0, 2))):
            ax.plot(p[:, a], p[:, b], "-", lw=0.8, color=cmap(k / max(1, len(tracks) - 1)))
            ax.plot(p[-1, a], p[-1, b], "o", ms=2, color=cmap(k / max(1, len(tracks) - 1)))
    for ax, labels in zip(axes, (("x [mm]", "y [mm]"), ("x [mm]", "z [mm]"))):
        ax.set_xlabel(labels[0]); ax.set_ylabel(labels[1]); ax.set_aspect("equal")
    axes[0].set_title("top view"); axes[1].set_title("side view")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    from .output import _atomic
    from pathlib import Path
    _atomic(Path(path), lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)
