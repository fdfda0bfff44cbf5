"""Steady Stokes / Navier–Stokes with scikit-fem on the grids' own hexahedral meshes."""
from types import SimpleNamespace

import numpy as np
import pytest
from skfem import Basis, ElementHex1, ElementHex2, ElementVector, Functional, MeshHex, asm

import grids.builders as gb
from fluid import AIR, Fluid, LinearShearFlow, PoiseuilleFlow, SolidBodyRotation, fem
from grids import Face


@Functional
def _one(w):
    return 1.0 + 0.0 * w.x[0]


def test_merged_mesh_keeps_every_cell_and_tags_every_boundary_facet():
    grid = gb.pipe(radius=0.01, length=0.02, cells_around=8, cells_radial=2, cells_axial=4, axial_blocks=2)
    gm = fem.grid_hex_mesh(grid)
    assert gm.mesh.nelements == sum(b.n_cells for b in grid.blocks)
    # shared nodes merged: an O-grid pipe section of 8 around, 2 radial has 3x3 core + 8x2 ring nodes
    assert gm.mesh.nvertices == (9 + 16) * 5
    volume = _one.assemble(Basis(gm.mesh, ElementHex1()))
    assert volume == pytest.approx(sum(b.cell_volumes.sum() for b in grid.blocks), rel=1e-12)
    kinds = {p.kind: 0 for p in gm.boundary}
    for p in gm.boundary:
        kinds[p.kind] += len(p.facets)
    section_cells = 2 * 2 + 4 * 2 * 2        # core 2x2, four ring blocks of 2 around x 2 radial
    assert kinds == {"inlet": section_cells, "outlet": section_cells, "wall": 8 * 4}
    assert sum(kinds.values()) == len(gm.mesh.boundary_facets())
    for block in grid.blocks:
        # a merged vertex takes one block's copy of the node: equal to round-off
        np.testing.assert_allclose(gm.mesh.p.T[gm.block_vertices[block.name]], block.nodes,
                                   rtol=0, atol=1e-15)


def test_a_connection_face_without_a_partner_is_an_error():
    nodes = np.stack(np.meshgrid(*[np.linspace(0, 1, 3)] * 3, indexing="ij"), axis=-1)
    faces = {f: Face("wall") for f in fem.FACE_NAMES}
    faces["imax"] = Face("connection")
    grid = SimpleNamespace(blocks=(SimpleNamespace(name="lonely", nodes=nodes, faces=faces),))
    with pytest.raises(ValueError, match="'imax' is a connection but its nodes did not merge"):
        fem.grid_hex_mesh(grid)


def test_fast_assembly_equals_scikit_fem_forms():
    mesh = MeshHex.init_tensor(np.linspace(0, 1, 4), np.linspace(0, 1, 3), np.linspace(0, 2, 3))
    mesh = MeshHex(mesh.p + 0.05 * np.sin(3 * mesh.p[[1, 2, 0]]), mesh.t)      # curved cells
    ub = Basis(mesh, ElementVector(ElementHex2()), intorder=4)
    pb = Basis(mesh, ElementHex1(), quadrature=ub.quadrature)
    fast = fem._TaylorHoodAssembler(ub, pb)
    wind = np.random.default_rng(0).normal(size=ub.N)
    field = ub.interpolate(wind)
    pairs = [
        (fast.viscous(0.3), asm(fem.viscous_form, ub, viscosity=0.3)),
        (fast.divergence(), asm(fem.divergence_form, ub, pb)),
        (fast.convection(wind, 1.7, newton=False), asm(fem.convection_form, ub, wind=field, density=1.7)),
        (fast.convection(wind, 1.7, newton=True),
         asm(fem.convection_form, ub, wind=field, density=1.7)
         + asm(fem.convection_newton_form, ub, wind=field, density=1.7)),
    ]
    for got, reference in pairs:
        assert got.shape == reference.shape
        assert abs(got - reference).max() <= 1e-13 * abs(reference).max()


def test_poiseuille_flow_in_the_bfc_pipe():
    radius, length = 0.01, 0.04
    grid = gb.pipe(radius=radius, length=length, cells_around=32, cells_radial=2, cells_axial=4)
    exact = PoiseuilleFlow(radius=radius, mean_velocity=0.02, axis=(1.0, 0.0, 0.0))
    solution = fem.stokes_flow(grid, AIR, inlet_profile=exact)
    assert solution.relative_l2_error(exact.velocity) < 0.01
    on_nodes = solution.on_blocks()
    error = sum(np.sum((on_nodes[b.name] - exact.velocity(b.nodes)) ** 2) for b in grid.blocks)
    norm = sum(np.sum(exact.velocity(b.nodes) ** 2) for b in grid.blocks)
    assert np.sqrt(error / norm) < 0.01
    # the do-nothing outlet fixes the pressure level: p = 0 on average at the outlet,
    # and the pressure drop is Poiseuille's 8 μ L Ū / R²
    pressure = solution.pressure_on_blocks()
    core = grid.blocks[0].name
    drop = pressure[core][..., 0].mean() - pressure[core][..., -1].mean()
    assert drop == pytest.approx(8 * AIR.viscosity * length * 0.02 / radius**2, rel=0.03)


def test_linear_shear_between_a_moving_and_a_fixed_wall_is_exact():
    shear = LinearShearFlow(50.0, flow_direction=(1.0, 0.0, 0.0), gradient_direction=(0.0, 1.0, 0.0))
    faces = {"imin": Face("inlet"), "imax": Face("outlet"), "jmin": Face("wall"),
             "jmax": Face("wall", velocity=(50.0 * 0.02, 0.0, 0.0)),
             "kmin": Face("inlet"), "kmax": Face("inlet")}
    grid = gb.box(lower=(0, 0, 0), upper=(0.04, 0.02, 0.01), shape=(4, 2, 2), faces=faces)
    velocity = fem.solve_navier_stokes(grid, AIR, inlet_profile=shear)
    block = grid.blocks[0]
    np.testing.assert_allclose(velocity[block.name], shear.velocity(block.nodes), atol=1e-12)


def test_air_in_a_closed_rotating_drum_turns_as_a_solid_body():
    omega = gb.DRUM_ANGULAR_VELOCITY                     # the paper's 0.93 rev/s
    rotation = SolidBodyRotation((omega, 0.0, 0.0))
    scale = omega * 0.5 * gb.DRUM_DIAMETER
    coarse = gb.drum(cells_around=16, cells_radial=2, cells_axial=4, axial_blocks=2)
    # Stokes: solid-body rotation lies in the Q2 space, so it is reproduced to round-off
    stokes = fem.solve_stokes(coarse, AIR)
    for block in coarse.blocks:
        assert np.abs(stokes[block.name] - rotation.velocity(block.nodes)).max() < 1e-10 * scale
    # Navier–Stokes at Re = Ω R² / ν ≈ 240: the centripetal pressure ρΩ²r²/2 is not in Q1,
    # so the velocity is off by O(Re h²); on this grid by less than 1 %
    grid = gb.drum(cells_around=24, cells_radial=3, cells_axial=4, axial_blocks=2)
    solution = fem.navier_stokes_flow(grid, AIR)
    assert solution.relative_l2_error(rotation.velocity) < 0.01
    on_nodes = solution.on_blocks()
    worst = max(np.abs(on_nodes[b.name] - rotation.velocity(b.nodes)).max() for b in grid.blocks)
    assert worst < 0.01 * scale
    assert solution.iterations <= 5


class Kovasznay:
    """Kovasznay (1948) flow, an exact steady Navier–Stokes solution (U = 1, L = 1)."""

    def __init__(self, reynolds):
        self.lam = reynolds / 2 - np.sqrt(reynolds**2 / 4 + 4 * np.pi**2)

    def velocity(self, x):
        x = np.asarray(x, dtype=float)
        e = np.exp(self.lam * x[..., 0])
        u = np.zeros_like(x)
        u[..., 0] = 1 - e * np.cos(2 * np.pi * x[..., 1])
        u[..., 1] = self.lam / (2 * np.pi) * e * np.sin(2 * np.pi * x[..., 1])
        return u


def kovasznay_box(cells):
    faces = {f: Face("inlet") for f in fem.FACE_NAMES}
    return gb.box(lower=(-0.5, -0.5, 0.0), upper=(1.0, 0.5, 0.25), shape=cells, faces=faces)


def test_navier_stokes_converges_to_kovasznay_flow_at_third_order():
    fluid = Fluid(density=1.0, viscosity=1.0 / 40.0)
    exact = Kovasznay(40.0)
    errors = []
    for cells in ((6, 4, 2), (12, 8, 2)):
        solution = fem.navier_stokes_flow(kovasznay_box(cells), fluid, exact, method="newton")
        errors.append(solution.relative_l2_error(exact.velocity))
        history = solution.update_history
        # Newton: quadratic convergence once close
        assert solution.iterations <= 5 and history[-1] < 1e-10
        assert history[-2] < 10 * history[-3] ** 2 + 1e-12
    assert errors[1] < 2e-3
    assert errors[0] / errors[1] > 6.0                          # Q2 in L2: h³ → 8
    stokes = fem.stokes_flow(kovasznay_box((12, 8, 2)), fluid, exact)
    assert stokes.relative_l2_error(exact.velocity) > 20 * errors[1]   # the nonlinearity matters


def test_picard_reaches_the_newton_solution():
    fluid = Fluid(density=1.0, viscosity=1.0 / 40.0)
    exact = Kovasznay(40.0)
    grid = kovasznay_box((6, 4, 2))
    newton = fem.navier_stokes_flow(grid, fluid, exact, method="newton", tolerance=1e-11)
    picard = fem.navier_stokes_flow(grid, fluid, exact, method="picard", tolerance=1e-11)
    assert picard.iterations > newton.iterations
    assert np.abs(picard.velocity_dofs - newton.velocity_dofs).max() < 1e-9


def test_solver_argument_errors():
    grid = kovasznay_box((2, 2, 2))
    with pytest.raises(ValueError, match=r"unknown nonlinear method 'anderson'; valid: 'newton', 'picard'"):
        fem.navier_stokes_flow(grid, AIR, Kovasznay(40.0), method="anderson")
    with pytest.raises(ValueError, match="is an inlet: give inlet_profile"):
        fem.solve_stokes(grid, AIR)
    with pytest.raises(RuntimeError, match="did not converge in 1 iterations"):
        fem.navier_stokes_flow(grid, Fluid(1.0, 1.0 / 40), Kovasznay(40.0), max_iterations=1)


def test_fitted_poiseuille_inlet_and_mass_conservation_in_a_pipe_bend():
    grid = gb.pipe_bend(radius=0.01, cells_around=16, cells_radial=2, cells_bend=8, cells_leg=4)
    profiles = fem.poiseuille_inlets(grid, mean_velocity=0.05)
    assert len({id(p) for p in profiles.values()}) == 1          # one opening of five blocks
    inlet = next(iter(profiles.values()))
    assert inlet.radius == pytest.approx(0.01, rel=1e-12)
    solution = fem.stokes_flow(grid, AIR, inlet_profile=profiles)
    inflow, outflow, wall = (solution.boundary_flux(k) for k in ("inlet", "outlet", "wall"))
    assert inflow < 0 < outflow
    assert abs(inflow + outflow + wall) < 1e-10 * outflow     # ∫ ∇·u = 0 exactly for Q2–Q1
    assert abs(wall) < 1e-12 * outflow
    # the inscribed 16-gon misses a rim of the circle where u is smallest: its Poiseuille
    # flux lies between its area fraction (8 sin(π/8)/π = 0.9745) and the circle's
    area_fraction = 8 * np.sin(np.pi / 8) / np.pi
    assert area_fraction < -inflow / (np.pi * 0.01**2 * 0.05) < 1.0
