"""Node fields, location and interpolation at particles (mapped-space procedure)."""
import numpy as np
import pytest

import grids
from grids import NodeFields, ParticleSampler
from grids.fields import velocity_gradient

R, L = 0.025, 0.09  # drum
A, RB, ANGLE = 0.01, 0.03, 0.5 * np.pi  # bend
#: resolutions of the convergence study (spacing halves each level); the coarsest
#: grids (resolution 1: 8 cells around the bend) are not yet in the asymptotic range
LEVELS = (2, 4, 8)


def drum_grid(res):
    return grids.drum(cells_around=16, cells_radial=2, cells_axial=8, axial_blocks=2, resolution=res)


def bend_grid(res):
    return grids.pipe_bend(cells_around=8, cells_radial=2, cells_bend=8, cells_leg=2, resolution=res)


def drum_points(n, seed=1):
    rng = np.random.default_rng(seed)
    r = R * np.cos(np.pi / 16) * 0.999 * np.sqrt(rng.random(n))  # inside the coarsest polygon
    th = 2 * np.pi * rng.random(n)
    return np.stack([rng.uniform(-L / 2, L / 2, n), r * np.cos(th), r * np.sin(th)], 1)


def bend_points(n, seed=2):
    rng = np.random.default_rng(seed)
    rho = 0.9 * A * np.sqrt(rng.random(n))  # inside the coarsest faceted torus
    th, phi = 2 * np.pi * rng.random(n), ANGLE * rng.random(n)
    r = RB + rho * np.cos(th)
    return np.stack([r * np.cos(phi), r * np.sin(phi), rho * np.sin(th)], 1)


# ---------------------------------------------------------------- analytic flows (u, ω)
def solid_body(axis):
    om = np.asarray(axis, float)
    return (lambda x: np.cross(om, x)), (lambda x: np.broadcast_to(2 * om, x.shape))


def poiseuille_x(x):
    return np.stack([0.1 * (1 - (x[:, 1] ** 2 + x[:, 2] ** 2) / R**2), 0 * x[:, 0], 0 * x[:, 0]], 1)


def poiseuille_x_vorticity(x):
    return np.stack([0 * x[:, 0], -0.2 * x[:, 2] / R**2, 0.2 * x[:, 1] / R**2], 1)


def poiseuille_bend(x):
    """Parabolic profile around the bend's centreline circle, along e_φ."""
    r = np.hypot(x[:, 0], x[:, 1])
    u_phi = 0.1 * (1 - ((r - RB) ** 2 + x[:, 2] ** 2) / A**2)
    return np.stack([-u_phi * x[:, 1] / r, u_phi * x[:, 0] / r, 0 * r], 1)


def poiseuille_bend_vorticity(x):
    r, z = np.hypot(x[:, 0], x[:, 1]), x[:, 2]
    u_phi = 0.1 * (1 - ((r - RB) ** 2 + z**2) / A**2)
    w_r, w_z = 0.2 * z / A**2, u_phi / r - 0.2 * (r - RB) / A**2
    return np.stack([w_r * x[:, 0] / r, w_r * x[:, 1] / r, w_z], 1)


K = 2 * np.pi / 0.06


def abc(x):
    """Arnold–Beltrami–Childress flow, fully 3-D; ω = K u."""
    return 0.1 * np.stack([np.sin(K * x[:, 2]) + np.cos(K * x[:, 1]), np.sin(K * x[:, 0]) + np.cos(K * x[:, 2]),
                           np.sin(K * x[:, 1]) + np.cos(K * x[:, 0])], 1)


def abc_vorticity(x):
    return K * abc(x)


FLOWS = {
    ("drum", "solid_body"): solid_body((3.0, 0, 0)),
    ("drum", "poiseuille"): (poiseuille_x, poiseuille_x_vorticity),
    ("drum", "abc"): (abc, abc_vorticity),
    ("bend", "solid_body"): solid_body((0, 0, 3.0)),
    ("bend", "poiseuille"): (poiseuille_bend, poiseuille_bend_vorticity),
    ("bend", "abc"): (abc, abc_vorticity),
}
GRID = {"drum": (drum_grid, drum_points), "bend": (bend_grid, bend_points)}


def rms(e):
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


@pytest.fixture(scope="module")
def errors():
    """RMS errors of u and ω at 4000 fixed points, per (grid, flow, method, resolution)."""
    out = {}
    for gname, (make, points) in GRID.items():
        pts = points(4000)
        for res in LEVELS:
            g = make(res)
            for (gn, fname), (u, w) in FLOWS.items():
                if gn != gname:
                    continue
                s = ParticleSampler(g, NodeFields.from_function(g, u))
                for method in ("mapped", "physical"):
                    uu, ww, inside = s.sample(pts, method=method)
                    assert inside.all()
                    out[gname, fname, method, res] = (rms(uu - u(pts)), rms(ww - w(pts)),
                                                      rms(u(pts)), rms(w(pts)))
    return out


@pytest.mark.parametrize("grid_name,flow", sorted(FLOWS))
def test_mapped_interpolation_converges_at_second_order(errors, grid_name, flow):
    eu = [errors[grid_name, flow, "mapped", r][0] for r in LEVELS]
    assert eu[0] / eu[1] >= 3.5 and eu[1] / eu[2] >= 3.5, eu
    if flow != "solid_body":  # solid body: vorticity exact, see below
        ew = [errors[grid_name, flow, "mapped", r][1] for r in LEVELS]
        assert ew[0] / ew[1] >= 3.5 and ew[1] / ew[2] >= 3.5, ew


@pytest.mark.parametrize("grid_name", ["drum", "bend"])
def test_solid_body_vorticity_is_twice_omega(errors, grid_name):
    """Chain-rule differences reproduce ∇u of a linear field exactly, and C_p⁻¹(Σ w C_n)·2Ω = 2Ω:
    the vorticity of solid-body rotation is 2Ω to round-off at every resolution."""
    for r in LEVELS:
        eu, ew, su, sw = errors[grid_name, "solid_body", "mapped", r]
        assert ew < 1e-12 * sw
        assert eu > 1e-8 * su  # whereas the velocity has a genuine O(h²) error


@pytest.mark.parametrize("grid_name", ["drum", "bend"])
def test_physical_interpolation_is_exact_for_fields_linear_in_x(errors, grid_name):
    for r in LEVELS:
        eu, ew, su, sw = errors[grid_name, "solid_body", "physical", r]
        assert eu < 1e-12 * su and ew < 1e-12 * sw


def test_node_vorticity_chain_rule():
    g = bend_grid(1)
    b = g.blocks[3]
    om = np.array([0.4, -1.3, 2.2])
    grad = velocity_gradient(b, np.cross(om, b.nodes))
    skew = np.array([[0, -om[2], om[1]], [om[2], 0, -om[0]], [-om[1], om[0], 0]])
    assert np.abs(grad - skew).max() < 1e-12 * np.abs(om).max()
    f = NodeFields.from_function(g, lambda x: np.cross(om, x))
    for w, gam, c in zip(f.vorticity, f.mapped_vorticity, f.basis_matrix, strict=True):
        assert np.abs(w - 2 * om).max() < 1e-11
        assert np.allclose(gam, np.einsum("...ij,j->...i", c, 2 * om), rtol=0, atol=1e-9)


def test_uniform_flow_is_reproduced_exactly():
    """U = C u with u constant: C_p⁻¹ (Σ w C_n) u = u at any point."""
    g = drum_grid(1)
    u0 = np.array([0.3, -0.2, 0.05])
    s = ParticleSampler(g, NodeFields.from_function(g, lambda x: np.broadcast_to(u0, x.shape)))
    uu, ww, inside = s.sample(drum_points(2000))
    assert inside.all() and np.abs(uu - u0).max() < 1e-14 and np.abs(ww).max() < 1e-10


def test_interpolation_is_exact_for_fields_linear_in_xi():
    """Node velocities whose contravariant components are linear in ξ: the interpolated
    U_p is that linear function at the exact mapped position, and u_p = C_p⁻¹ U_p."""
    g = bend_grid(1)
    rng = np.random.default_rng(5)
    a0, bm = rng.normal(size=3), rng.normal(size=(3, 3))
    vel = []
    for b in g.blocks:
        xi = np.stack(np.meshgrid(*[np.arange(n) for n in b.shape], indexing="ij"), axis=-1).astype(float)
        vel.append(np.einsum("...ij,...j->...i", b.dx_dxi, a0 + xi @ bm.T))  # u = C⁻¹ U
    s = ParticleSampler(g, NodeFields.from_arrays(g, vel))
    pts = bend_points(3000)
    loc = s.locate(pts)
    assert not loc.outside.any()
    u_p, gamma_p, c_p = s.mapped_values(loc)
    expected = a0 + loc.mapped @ bm.T
    assert np.abs(u_p - expected).max() < 1e-12 * np.abs(expected).max()
    uu, _, _ = s.sample(pts)
    assert np.abs(np.einsum("nij,nj->ni", c_p, uu) - expected).max() < 1e-10 * np.abs(expected).max()


def test_mapped_position_is_exact_for_the_cells_trilinear_map():
    g = drum_grid(1)
    s = ParticleSampler(g)
    pts = drum_points(3000)
    loc = s.locate(pts)
    x = np.empty_like(pts)
    for n in range(len(pts)):  # reference: evaluate the trilinear map in plain Python
        b = g.blocks[loc.block[n]]
        i, j, k = loc.cell[n]
        a, bb, c = loc.local[n]
        corner = b.nodes[i:i + 2, j:j + 2, k:k + 2]
        w = np.einsum("a,b,c->abc", [1 - a, a], [1 - bb, bb], [1 - c, c])
        x[n] = np.einsum("abc,abcd->d", w, corner)
        assert (loc.local[n] >= -1e-10).all() and (loc.local[n] <= 1 + 1e-10).all()
    assert np.abs(x - pts).max() < 1e-14


def test_sampler_rejects_unknown_method():
    g = grids.box(shape=(3, 3, 3))
    s = ParticleSampler(g, NodeFields.from_function(g, lambda x: x))
    with pytest.raises(ValueError, match="mapped, physical"):
        s.sample(np.full((1, 3), 0.5), method="spline")
