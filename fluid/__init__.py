"""Where the fluid velocity comes from (see docs/fluid.md).

* :mod:`fluid.properties` — :class:`Fluid` (ρ_f, μ) and the presets :data:`AIR`, :data:`WATER`;
* :mod:`fluid.analytic`   — uniform, solid-body rotation, Couette, Poiseuille, linear shear;
* :mod:`fluid.fem`        — steady Stokes / Navier–Stokes (Q2–Q1, scikit-fem) on a grid;
* :mod:`fluid.imported`   — velocity fields from other solvers' files (meshio).

Every source hands back the velocity at each block's nodes as
``{block name: (ni, nj, nk, 3) array}``.
"""
from .analytic import (
    CouetteFlow,
    LinearShearFlow,
    PoiseuilleFlow,
    SolidBodyRotation,
    UniformFlow,
    velocity_at_nodes,
    vorticity_at_nodes,
)
from .fem import (
    FlowSolution,
    grid_hex_mesh,
    navier_stokes_flow,
    poiseuille_inlets,
    solve_navier_stokes,
    solve_stokes,
    stokes_flow,
)
from .imported import ImportedField, OutsideDataError, import_velocity, read_velocity_field
from .properties import AIR, WATER, Fluid, air_at

__all__ = ["Fluid", "AIR", "WATER", "air_at",
           "UniformFlow", "SolidBodyRotation", "CouetteFlow", "PoiseuilleFlow",
           "LinearShearFlow", "velocity_at_nodes", "vorticity_at_nodes",
           "solve_stokes", "solve_navier_stokes", "stokes_flow", "navier_stokes_flow",
           "FlowSolution", "grid_hex_mesh", "poiseuille_inlets",
           "import_velocity", "read_velocity_field", "ImportedField", "OutsideDataError"]
