"""Triangle-mesh walls: the binned candidate search, edge and vertex contacts counted
once, and the grid's drum mesh against the analytic ``Drum``."""
import math
import warnings

import numpy as np
import pytest
from test_contact_closed_form import closed_form

import grids
from particles import walls as W
from particles.dem import DEM
from particles.species import Species
from particles.state import ParticleState
from particles.timestep import ContactResolutionWarning
from particles.walls import Drum, Plane, Triangles

R = 1.65e-3                  # N3 nylon sphere
RHO = 1140.0
D_DRUM, L_DRUM = 0.05, 0.09
R_DRUM = 0.5 * D_DRUM


def mesh_wall(wt):
    return Triangles(wt.vertices, wt.velocity, wt.angular_velocity, wt.origin, name="mesh")


def drum_mesh(cells_around, angular_velocity=0.0, cells_axial=9):
    grid = grids.drum(D_DRUM, L_DRUM, axial_blocks=1, cells_around=cells_around, cells_axial=cells_axial,
                      angular_velocity=angular_velocity)
    return mesh_wall(grids.wall_triangles(grid))


# -- candidate search ------------------------------------------------------------------

def test_the_quick_rejection_never_turns_away_a_touching_candidate():
    """``walls.clearly_apart`` skips the exact geometry of candidates that cannot touch:
    it must say so only where the exact gap is at least the radius, including spheres
    that graze the element (gap within 1e-12 of r) and spheres behind triangles."""
    rng = np.random.default_rng(11)
    wt = grids.wall_triangles(grids.drum(cells_around=24))
    ws = W.WallSet([mesh_wall(wt), Drum(D_DRUM, L_DRUM), Plane((0, 0, -0.02), (0, 0, 1))])
    P, types = ws.element_params, ws.element_type
    rejected = grazing = 0
    for e in rng.choice(len(types), 400, replace=False).tolist() + [len(types) - 4 + q for q in range(4)]:
        for _ in range(40):
            x, y, z = rng.uniform(-0.5, 0.5, 3) * (L_DRUM + 0.01, D_DRUM + 0.01, D_DRUM + 0.01)
            gap = W.element_gap(types[e], P, e, x, y, z)[0]
            if gap >= 1e299:
                continue
            for r in (abs(gap) * (1 + rng.uniform(-0.5, 0.5)), abs(gap) * (1 + 1e-12), abs(gap) * (1 - 1e-12)):
                apart = W.clearly_apart(types[e], P, e, x, y, z, r)
                assert not (apart and r - gap > 0.0), (e, types[e], gap, r)
                rejected += apart
                grazing += r - gap > 0.0 and abs(r - gap) < 1e-12 * abs(gap) + 1e-300
    assert rejected > 1000 and grazing > 100     # both sides of the test were exercised



def test_binned_candidates_equal_brute_force():
    rng = np.random.default_rng(3)
    wt = grids.wall_triangles(grids.drum())                     # 8,640 triangles
    ws = W.WallSet([Plane((0, 0, -0.02), (0, 0, 1)), mesh_wall(wt), Drum(D_DRUM, L_DRUM)])
    n = 2000
    radius = rng.uniform(0.4e-3, 1.65e-3, n)
    # half near the side wall, a quarter near the ends, a quarter anywhere (some outside)
    phi = rng.uniform(0, 2 * np.pi, n)
    rho = rng.uniform(R_DRUM - 4e-3, R_DRUM + 5e-4, n)
    x = rng.uniform(-0.046, 0.046, n)
    pos = np.stack([x, rho * np.cos(phi), rho * np.sin(phi)], axis=1)
    ends = slice(n // 2, 3 * n // 4)
    pos[ends, 0] = np.sign(x[ends]) * rng.uniform(0.040, 0.0455, n // 4)
    pos[ends, 1:] *= rng.uniform(0, 1, (n // 4, 1))
    pos[3 * n // 4:] = rng.uniform(-0.05, 0.05, (n - 3 * n // 4, 3))
    skin = 6e-4
    args = (pos, radius, ws.element_type, ws.element_params, skin)
    rs, el, over = W.build_wall_list(*args, 100000)
    rs_ref, el_ref, over_ref = W.build_wall_list_brute_force(*args, 100000)
    assert not over and not over_ref
    assert rs[-1] > n                        # many particles have several candidates
    np.testing.assert_array_equal(rs, rs_ref)
    np.testing.assert_array_equal(el[:rs[-1]], el_ref[:rs[-1]])
    assert np.all(np.diff(el[:rs[-1]])[np.diff(np.repeat(np.arange(n), np.diff(rs))) == 0] > 0)
    # too small a capacity is reported, never silently truncated
    assert W.build_wall_list(*args, rs[-1] - 1)[2]


# -- flat meshes: one contact whatever lies beneath --------------------------------------

def flat_mesh(half, k):
    """The square [−half, half]² at z = 0 in k × k quads, each split along its diagonal
    (normals +z): an interior vertex is shared by 6 triangles."""
    t = np.linspace(-half, half, k + 1)
    tris = []
    for i in range(k):
        for j in range(k):
            p00, p10 = (t[i], t[j], 0.0), (t[i + 1], t[j], 0.0)
            p11, p01 = (t[i + 1], t[j + 1], 0.0), (t[i], t[j + 1], 0.0)
            tris += [(p00, p10, p11), (p00, p11, p01)]
    return Triangles(np.array(tris))


def collide(wall, xy, velocity, e=0.77, mu=0.3, kn=5e6, n_steps=1500):
    """Drop one sphere onto ``wall`` at (x, y); (v, ω, forced steps, peak |F|, peak δ,
    most contacts at once)."""
    sp = [Species("s", 2 * R, RHO, e, mu, kn)]
    vn = -velocity[2]
    duration, _ = closed_form(e, sp[0].mass, kn=kn, v0=vn)
    dt = duration / 1000
    st = ParticleState.from_species(sp, [0], [[xy[0], xy[1], R + 0.37 * dt * vn]], velocity=[velocity])
    dem = DEM(sp, st, walls=[wall], dt=dt, gravity=(0, 0, 0))
    forced, f_peak, d_peak, most = 0, 0.0, 0.0, 0
    for _ in range(n_steps):
        dem.step()
        c = dem.contacts()
        most = max(most, len(c.wall_overlap))
        if len(c.wall_overlap):
            f = np.linalg.norm(c.wall_force.sum(axis=0))
            d_peak = max(d_peak, c.wall_overlap.max())
            f_peak = max(f_peak, f)
            forced += f > 0
    v, w = dem.synchronized_velocities()
    return v[0], w[0], forced, f_peak, d_peak, most


PLANE = Plane((0, 0, 0), (0, 0, 1))
SPOTS = {
    "diagonal of 2 triangles": (flat_mesh(0.01, 1), (0.003, 0.003)),
    "vertex of 6 triangles": (flat_mesh(0.01, 4), (0.0, 0.0)),
    "edge between 2 quads": (flat_mesh(0.01, 4), (0.0, 0.0021)),
    "just off a vertex": (flat_mesh(0.01, 4), (1e-9, -2e-9)),
}


@pytest.mark.parametrize("spot", list(SPOTS))
@pytest.mark.parametrize("velocity", [(0.0, 0.0, -0.5), (3.0, -1.0, -0.5)], ids=["head-on", "sliding"])
def test_flat_mesh_edge_and_vertex_contacts_count_once(spot, velocity):
    mesh, xy = SPOTS[spot]
    ref = collide(PLANE, xy, velocity)
    got = collide(mesh, xy, velocity)
    assert got[5] == 1 and ref[5] == 1                    # never two contacts at once
    np.testing.assert_allclose(got[0], ref[0], rtol=1e-9, atol=1e-12)   # v: restitution, ΔV_t
    np.testing.assert_allclose(got[1], ref[1], rtol=1e-9, atol=1e-9)    # ω
    assert got[2] == ref[2]                               # contact duration, in steps
    assert got[3] == pytest.approx(ref[3], rel=1e-9)      # peak force
    assert got[4] == pytest.approx(ref[4], rel=1e-9)      # peak overlap
    assert ref[0][2] / -velocity[2] == pytest.approx(0.77, rel=5e-3)


def test_corner_faces_both_count_and_a_convex_ridge_once():
    sp = [Species("s", 2 * R, RHO, 0.77, 0.3, 5e4)]
    kn = sp[0].normal_stiffness
    d = 1e-5
    # concave 90° corner: floor z = 0 and wall x = 0, one mesh; sphere pressed into both
    a = 0.01
    floor = [((0, -a, 0), (a, -a, 0), (a, a, 0)), ((0, -a, 0), (a, a, 0), (0, a, 0))]
    wall = [((0, -a, 0), (0, a, a), (0, -a, a)), ((0, -a, 0), (0, a, 0), (0, a, a))]
    corner = Triangles(np.array(floor + wall))
    st = ParticleState.from_species(sp, [0], [[R - d, 0.0, R - d]])
    c = DEM(sp, st, walls=[corner], dt=1e-6, gravity=(0, 0, 0)).contacts()
    assert len(c.wall_overlap) == 2
    np.testing.assert_allclose(c.wall_overlap, [d, d], rtol=1e-9)
    np.testing.assert_allclose(c.wall_force.sum(axis=0), [kn * d, 0, kn * d], rtol=1e-9, atol=1e-12)
    # convex ridge along y (a roof, faces sloping down at 30°): the edge is the contact
    s, h = math.cos(math.radians(30)), math.sin(math.radians(30))
    left = [((-s * a, -a, -h * a), (0, -a, 0), (0, a, 0)), ((-s * a, -a, -h * a), (0, a, 0), (-s * a, a, -h * a))]
    right = [((0, -a, 0), (s * a, -a, -h * a), (s * a, a, -h * a)), ((0, -a, 0), (s * a, a, -h * a), (0, a, 0))]
    roof = Triangles(np.array(left + right))
    for x in (0.0, 0.2 * R):             # over the ridge: both faces report the edge
        z = math.sqrt((R - d) ** 2 - x * x)
        st = ParticleState.from_species(sp, [0], [[x, 0.0, z]])
        c = DEM(sp, st, walls=[roof], dt=1e-6, gravity=(0, 0, 0)).contacts()
        assert len(c.wall_overlap) == 1
        assert c.wall_overlap[0] == pytest.approx(d, rel=1e-9)
        np.testing.assert_allclose(c.wall_force[0], kn * d * np.array([x, 0, z]) / (R - d), rtol=1e-9, atol=1e-12)


# -- the grid's drum mesh against the analytic drum ----------------------------------------

def drum_impact(wall, angle_deg, vn, vt, inner, e=0.77, mu=0.3, kn=5e6):
    """A sphere thrown radially outward at the side wall at ``angle_deg`` about the axis,
    with ``vt`` along the axis; starts 20 µm inside radius ``inner`` − r.  (v, ω, û)."""
    sp = [Species("s", 2 * R, RHO, e, mu, kn)]
    duration, _ = closed_form(e, sp[0].mass, kn=kn, v0=vn)
    dt = duration / 1000
    a = math.radians(angle_deg)
    u = np.array([0.0, math.cos(a), math.sin(a)])
    rho = inner - R - 2e-5
    st = ParticleState.from_species(sp, [0], [rho * u], velocity=[vn * u + np.array([vt, 0.0, 0.0])])
    dem = DEM(sp, st, walls=[wall], dt=dt, gravity=(0, 0, 0))
    dem.step(int((R_DRUM - R - rho) / vn / dt) + 1300)
    v, w = dem.synchronized_velocities()
    return v[0], w[0], u


N_AROUND = 192                     # sagitta R(1 − cos(π/192)) = 3.3 µm
FACET = 360.0 / N_AROUND           # facets from −180° in steps of 1.875°: a fold at −90°
ANGLES = {"facet centre": -90.0 + 0.5 * FACET, "fold": -90.0, "near the fold": -90.0 + 0.05 * FACET,
          "generic": -90.0 + 0.37 * FACET + 40 * FACET}


@pytest.fixture(scope="module")
def still_drum_mesh():
    return drum_mesh(N_AROUND)


@pytest.mark.parametrize("where", list(ANGLES))
def test_mesh_drum_normal_impact_restitution(still_drum_mesh, where):
    inner = R_DRUM * math.cos(math.pi / N_AROUND)      # the facets' distance from the axis
    vm, _, u = drum_impact(still_drum_mesh, ANGLES[where], 0.5, 0.0, inner)
    va, _, _ = drum_impact(Drum(D_DRUM, L_DRUM), ANGLES[where], 0.5, 0.0, inner)
    e_mesh, e_drum = np.linalg.norm(vm) / 0.5, np.linalg.norm(va) / 0.5
    assert vm @ u < 0 and va @ u < 0
    assert e_mesh == pytest.approx(e_drum, rel=5e-3)
    assert e_drum == pytest.approx(0.77, rel=5e-3)


@pytest.mark.parametrize("where", list(ANGLES))
def test_mesh_drum_fully_sliding_oblique_impact(still_drum_mesh, where):
    mu, e, vn, vt = 0.3, 0.77, 0.5, 3.0                # vt > 7/2 μ(1+e) vn: slides throughout
    inner = R_DRUM * math.cos(math.pi / N_AROUND)
    vm, wm, u = drum_impact(still_drum_mesh, ANGLES[where], vn, vt, inner, e=e, mu=mu)
    va, wa, _ = drum_impact(Drum(D_DRUM, L_DRUM), ANGLES[where], vn, vt, inner, e=e, mu=mu)
    dvt_mesh, dvt_drum = vm[0] - vt, va[0] - vt
    assert dvt_mesh == pytest.approx(dvt_drum, rel=5e-3)
    assert np.linalg.norm(wm) == pytest.approx(np.linalg.norm(wa), rel=5e-3)
    assert -(vm @ u) / vn == pytest.approx(-(va @ u) / vn, rel=5e-3)
    assert dvt_drum == pytest.approx(-mu * (1 + e) * vn, rel=5e-3)
    assert np.linalg.norm(wa) == pytest.approx(2.5 * mu * (1 + e) * vn / R, rel=5e-3)


def dragged_up(wall, start_rho, n_samples=30, every=1000):
    """One sphere left at the bottom of the turning drum: (angle [deg], radius) every
    ``every`` steps of 10 µs."""
    sp = [Species("n3", 2 * R, RHO, 0.77, 0.4, 5e4)]
    st = ParticleState.from_species(sp, [0], [[0.0, 0.0, -start_rho]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContactResolutionWarning)
        dem = DEM(sp, st, walls=[wall], dt=1e-5)
    out = []
    for _ in range(n_samples):
        dem.step(every)
        p = dem.state.position[0]
        out.append((math.degrees(math.atan2(p[2], p[1])), math.hypot(p[1], p[2])))
    return np.array(out)


def test_particle_dragged_up_the_turning_mesh_drum_like_the_analytic_drum():
    """0.93 rev/s; the sphere is carried about 6° up, rolls back and swings on: over
    0.3 s its angle on the 192-facet mesh stays within 0.3° of the analytic drum's (the
    swing is 12° peak to peak) and its distance from the axis within the sagitta.
    The facets are flat, so the slope under the sphere is piecewise constant and turns
    by 1.9° at each fold; at 96 facets the angle is off by 0.9°."""
    omega = 0.93 * 2 * math.pi
    ref = dragged_up(Drum(D_DRUM, L_DRUM, angular_velocity=omega), R_DRUM - R - 2e-6)
    assert ref[:, 0].max() > -85.0 and ref[:, 0].min() < -95.0       # it does swing
    errors = {}
    for n in (96, N_AROUND):
        got = dragged_up(drum_mesh(n, omega), R_DRUM - R / math.cos(math.pi / n) - 2e-6)
        errors[n] = np.abs(got[:, 0] - ref[:, 0]).max()
        sagitta = R_DRUM * (1 - math.cos(math.pi / n))
        assert np.abs(got[:, 1] - ref[:, 1]).max() <= 1.1 * sagitta
    assert errors[N_AROUND] < 0.3
    assert errors[N_AROUND] < 0.5 * errors[96]


def test_mesh_drum_run_is_independent_of_particle_order():
    sp = [Species("n3", 2 * R, RHO, 0.77, 0.4, 5e4)]
    rng = np.random.default_rng(7)
    g = np.arange(-6, 7) * 2.2 * R
    lattice = np.array([(x, y, z) for x in g[5:8] for y in g for z in g if math.hypot(y, z) < R_DRUM - 2 * R])
    pos = lattice + rng.uniform(-0.1, 0.1, lattice.shape) * R
    vel = rng.normal(0, 0.2, lattice.shape)
    wall = drum_mesh(48, angular_velocity=5.0)
    finals = []
    for perm in (np.arange(len(pos)), rng.permutation(len(pos))):
        st = ParticleState.from_species(sp, [0], pos[perm], velocity=vel[perm], ids=perm)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ContactResolutionWarning)
            dem = DEM(sp, st, walls=[wall], dt=1e-5)
        dem.step(3000)
        assert dem.n_wall_contacts > 0
        order = np.argsort(dem.state.ids)
        finals.append((dem.state.position[order], dem.state.velocity[order], dem.state.angular_velocity[order]))
    for a, b in zip(*finals, strict=True):
        np.testing.assert_array_equal(a, b)


# -- mesh walls from files, through the case file ----------------------------------------

MESH_CASE = """name = "stl-drum"
[time]
step = 1.0e-5
duration = 0.001
gravity = [0.0, 0.0, 0.0]
[[species]]
name = "N3"
diameter = 3.3e-3
density = 1140.0
restitution = 0.77
friction = 0.4
normal_stiffness = 5.0e4
[[walls]]
type = "mesh"
file = "meshes/drum.stl"
{motion}
[release]
counts = {{ N3 = 4 }}
lower = [-0.01, -0.01, -0.01]
upper = [0.01, 0.01, 0.01]
"""


def stl_drum_wall(folder, around=N_AROUND, motion=""):
    """The closed drum as a binary STL file (``grids.cylinder_surface``) in
    ``folder``/meshes, read through a case file in ``folder``: the case's mesh wall."""
    from coupling.case import load_case
    from grids.io import write_triangles
    (folder / "meshes").mkdir(exist_ok=True)
    surface = grids.cylinder_surface(D_DRUM, L_DRUM, around, 9)
    write_triangles(folder / "meshes" / "drum.stl", surface.points, surface.triangles)
    (folder / "case.toml").write_text(MESH_CASE.format(motion=motion))
    case = load_case(str(folder / "case.toml"))
    assert case.source["walls"][0]["file"] == str((folder / "meshes" / "drum.stl").resolve())
    (wall,) = case.meshes
    assert len(wall.vertices) == 2 * 9 * around + 2 * around
    return wall


@pytest.fixture(scope="module")
def stl_drum(tmp_path_factory):
    return stl_drum_wall(tmp_path_factory.mktemp("stl"))


@pytest.mark.parametrize("where", list(ANGLES))
def test_stl_drum_case_normal_impact_restitution(stl_drum, where):
    inner = R_DRUM * math.cos(math.pi / N_AROUND)
    vm, _, u = drum_impact(stl_drum, ANGLES[where], 0.5, 0.0, inner)
    va, _, _ = drum_impact(Drum(D_DRUM, L_DRUM), ANGLES[where], 0.5, 0.0, inner)
    assert vm @ u < 0
    assert np.linalg.norm(vm) / 0.5 == pytest.approx(np.linalg.norm(va) / 0.5, rel=5e-3)
    assert np.linalg.norm(vm) / 0.5 == pytest.approx(0.77, rel=5e-3)


@pytest.mark.parametrize("where", list(ANGLES))
def test_stl_drum_case_fully_sliding_oblique_impact(stl_drum, where):
    mu, e, vn, vt = 0.3, 0.77, 0.5, 3.0
    inner = R_DRUM * math.cos(math.pi / N_AROUND)
    vm, wm, u = drum_impact(stl_drum, ANGLES[where], vn, vt, inner, e=e, mu=mu)
    va, wa, _ = drum_impact(Drum(D_DRUM, L_DRUM), ANGLES[where], vn, vt, inner, e=e, mu=mu)
    assert vm[0] - vt == pytest.approx(va[0] - vt, rel=5e-3)
    assert vm[0] - vt == pytest.approx(-mu * (1 + e) * vn, rel=5e-3)
    assert np.linalg.norm(wm) == pytest.approx(2.5 * mu * (1 + e) * vn / R, rel=5e-3)
    assert -(vm @ u) / vn == pytest.approx(-(va @ u) / vn, rel=5e-3)


def test_a_drum_wound_every_which_way_is_refused_and_oriented_inward_on_request(tmp_path):
    """Exporters often wind some triangles against the rest: such a file is refused,
    naming the triangles, and ``orient = "inward"`` re-winds it into the drum's own."""
    from coupling.case import CaseError, load_case
    from grids.io import write_triangles
    (tmp_path / "meshes").mkdir()
    surface = grids.cylinder_surface(D_DRUM, L_DRUM, N_AROUND, 9)
    reversed_ = np.random.default_rng(3).random(len(surface.triangles)) < 0.3
    mixed = np.where(reversed_[:, None], surface.triangles[:, ::-1], surface.triangles)
    write_triangles(tmp_path / "meshes" / "drum.stl", surface.points, mixed)
    (tmp_path / "case.toml").write_text(MESH_CASE.format(motion=""))
    with pytest.raises(CaseError, match=r"traverse their shared edge .* in the same direction"):
        load_case(str(tmp_path / "case.toml"))
    for side, wound in (("inward", surface.triangles), ("outward", surface.triangles[:, ::-1])):
        (tmp_path / "case.toml").write_text(MESH_CASE.format(motion=f'orient = "{side}"'))
        (wall,) = load_case(str(tmp_path / "case.toml")).meshes
        assert np.allclose(wall.vertices, surface.points[wound], atol=1e-12)
    (tmp_path / "case.toml").write_text(MESH_CASE.format(motion='orient = "inward"\nflip = true'))
    with pytest.raises(CaseError, match=r"walls\[0\]: give flip or orient, not both"):
        load_case(str(tmp_path / "case.toml"))


# -- moving triangles ------------------------------------------------------------------

@pytest.mark.parametrize("v", [0.0, -0.2])
def test_a_translating_plate_hits_a_sphere_as_a_wall_of_infinite_mass(tmp_path, v):
    """A plate from an STL file (open: a plate has edges) moving at V along its normal
    hits a sphere moving at v: afterwards v' = −e (v − V) + V.  The sphere starts 2 mm
    (several skins) away, so the wall list is rebuilt only because the plate moves."""
    from coupling import Simulation
    from grids.io import write_triangles
    e, kn, V = 0.77, 5e6, 0.3
    a = 0.01
    points = np.array([(-a, -a, 0.0), (a, -a, 0.0), (a, a, 0.0), (-a, a, 0.0)])
    write_triangles(tmp_path / "plate.stl", points, np.array([[0, 1, 2], [0, 2, 3]]), binary=False)
    sp = Species("s", 2 * R, RHO, e, 0.3, kn)
    duration, _ = closed_form(e, sp.mass, kn=kn, v0=V - v)
    sim = Simulation([sp], dt=duration / 1000, gravity=(0, 0, 0))
    plate = sim.add_mesh_wall(tmp_path / "plate.stl", open=True, velocity=(0, 0, V))
    assert plate.moves and plate.name == "plate"
    sim.add_particles("s", positions=[[0, 0, R + 2e-3]], velocities=[[0, 0, v]])
    sim.run(steps=int(2e-3 / (V - v) / sim.dt) + 1500)
    assert sim.state()["velocity"][0] == pytest.approx([0.0, 0.0, -e * (v - V) + V], rel=5e-3, abs=1e-12)
    assert sim.dem.rebuilds > 1
    with pytest.raises(ValueError, match=r"^mesh_wall: file = '.*plate.stl' is not a valid wall: triangle 0's edge"):
        Simulation([sp]).add_mesh_wall(tmp_path / "plate.stl")         # closed by default: a plate has a hole


def test_turning_mesh_triangles_match_its_turning_surface():
    """The drum mesh turning as a mesh (its triangles move) drags a sphere up as the same
    mesh standing still with its surface velocity does (moves = "surface"), within the
    faceting: the facets now pass under the sphere (a fold every 1.9°)."""
    omega = 0.93 * 2 * math.pi
    spin = dict(angular_velocity=(omega, 0, 0), origin=(0, 0, 0))
    errors = {}
    for n in (96, N_AROUND):
        surface = grids.cylinder_surface(D_DRUM, L_DRUM, n, 9)
        start = R_DRUM - R / math.cos(math.pi / n) - 2e-6
        still = dragged_up(Triangles(surface.vertices, moves=False, **spin), start)
        turning = dragged_up(Triangles(surface.vertices, moves=True, **spin), start)
        assert still[:, 0].max() > -85.0 and still[:, 0].min() < -95.0
        errors[n] = np.abs(turning[:, 0] - still[:, 0]).max()
        sagitta = R_DRUM * (1 - math.cos(math.pi / n))
        assert np.abs(turning[:, 1] - still[:, 1]).max() <= 1.1 * sagitta
    assert errors[N_AROUND] < 0.3               # (0.24° measured; 0.97° at 96 facets)
    assert errors[N_AROUND] < 0.5 * errors[96]   # faceting: about 4× less per halving of the facets


def test_moving_triangles_are_placed_from_the_time_not_accumulated():
    """A turning, translating mesh is placed by its rigid motion at the time: after
    5,000 steps its vertices are the closed form o + v t + R(Ω t)(x₀ − o) to round-off,
    and a static wall's rows are untouched."""
    box = grids.box_surface((0.01, -0.002, -0.01), (0.02, 0.002, 0.01))
    omega, v, o = np.array([0.0, 0.0, 7.0]), np.array([0.05, 0.0, 0.0]), np.array([0.0, 0.0, 0.001])
    sp = [Species("s", 2 * R, RHO, 0.77, 0.3, 5e4)]
    st = ParticleState.from_species(sp, [0], [[-0.02, 0.0, 0.0]])
    floor = Plane((0, 0, -0.05), (0, 0, 1))
    dem = DEM(sp, st, walls=[floor, Triangles(box.vertices, v, omega, o, moves=True)], dt=1e-6, gravity=(0, 0, 0))
    before = dem.walls.element_params[0].copy()
    dem.step(5000)
    t = dem.time
    c, s = math.cos(7.0 * t), math.sin(7.0 * t)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    want = o + v * t + (box.vertices - o) @ rot.T
    got = dem.walls.element_params[1:, 9:18].reshape(-1, 3, 3)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(dem.walls.element_params[1:, 6:9], np.broadcast_to(o + v * t, (12, 3)))
    assert np.array_equal(dem.walls.element_params[0], before)
    assert dem.walls.moving_speed == pytest.approx(0.05 + 7.0 * math.hypot(0.02, 0.002))
