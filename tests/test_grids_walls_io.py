"""Wall triangles for the DEM and meshio round trips."""
import numpy as np
import pytest

import grids
import grids.io
from grids import NodeFields, boundary_triangles, wall_triangles


def closed_surface_checks(tris):
    """Every edge is shared by exactly two triangles, once in each direction (a closed,
    consistently oriented surface); returns the enclosed volume (normals inward)."""
    v = tris.vertices
    scale = np.abs(v).max()
    keys = np.round(v.reshape(-1, 3) / (1e-9 * scale)).astype(np.int64)
    _, ids = np.unique(keys, axis=0, return_inverse=True)
    ids = ids.reshape(-1, 3)
    edges = np.concatenate([ids[:, [0, 1]], ids[:, [1, 2]], ids[:, [2, 0]]])
    directed = {tuple(e) for e in edges}
    assert len(directed) == len(edges), "an edge is used twice in the same direction"
    assert all((b, a) in directed for a, b in directed), "an edge has no opposite"
    # divergence theorem with inward normals: V = −(1/6) Σ v0 · (v1 × v2)
    return -np.einsum("ta,ta->", v[:, 0], np.cross(v[:, 1], v[:, 2])) / 6.0


def test_drum_wall_triangles_behave_like_the_cylinder():
    n_around = 32
    g = grids.drum(cells_around=n_around, cells_radial=3, cells_axial=12, axial_blocks=4)
    w = wall_triangles(g)
    r, half = 0.025, 0.045
    v = w.vertices.reshape(-1, 3)
    radius = np.hypot(v[:, 1], v[:, 2])
    on_side = np.abs(np.abs(v[:, 0]) - half) > 1e-12
    assert np.abs(radius[on_side] - r).max() < 1e-8 * r  # vertices on the cylinder (spline: < 1e-8 R)
    assert (radius <= r * (1 + 1e-8)).all()
    nrm = w.normals
    c = w.vertices.mean(axis=1)
    end = np.abs(np.abs(c[:, 0]) - half) < 1e-12
    assert np.allclose(nrm[end, 0], -np.sign(c[end, 0]), atol=1e-12)  # end walls: normals point inward
    radial = c[~end, 1:] / np.linalg.norm(c[~end, 1:], axis=1, keepdims=True)
    assert (np.einsum("ta,ta->t", nrm[~end, 1:], -radial) > np.cos(np.pi / n_around) - 1e-9).all()
    assert np.abs(nrm[~end, 0]).max() < 1e-12
    side = w.vertices[~end]  # side triangles: all three corners on the cylinder, so the chord
    assert np.abs(np.hypot(side[..., 1], side[..., 2]) - r).max() < 1e-8 * r  # is within the sagitta
    # wall velocity is the drum's rotation at any point of the wall
    omega = np.array([0.93 * 2 * np.pi, 0, 0])
    assert np.allclose(w.wall_velocity(w.vertices[:, 0], np.arange(len(w))), np.cross(omega, w.vertices[:, 0]),
                       rtol=0, atol=1e-15)
    # closed and bounding exactly the grid's cells
    volume = closed_surface_checks(w)
    assert volume == pytest.approx(g.volume, rel=1e-12)
    polygon = 0.5 * n_around * r**2 * np.sin(2 * np.pi / n_around)
    assert volume == pytest.approx(polygon * 2 * half, rel=1e-7)
    assert set(np.unique(w.face)) <= {grids.FACE_NAMES.index(f) for f in ("imax", "kmin", "kmax")}


@pytest.mark.parametrize("make", [
    lambda: grids.t_junction(cells_around=16, cells_radial=2, cells_arm=6),
    lambda: grids.pipe_bend(cells_around=8, cells_radial=2, cells_bend=8, cells_leg=2),
    lambda: grids.box(shape=(3, 4, 5)),
])
def test_boundary_triangles_close_every_multiblock_domain(make):
    g = make()
    tris = boundary_triangles(g, ("wall", "inlet", "outlet"))
    assert closed_surface_checks(tris) == pytest.approx(g.volume, rel=1e-12)
    walls = wall_triangles(g)
    assert 0 < len(walls) <= len(tris)
    assert (np.linalg.norm(walls.velocity, axis=1) == 0).all()


def test_io_round_trip(tmp_path):
    g = grids.t_junction(cells_around=16, cells_radial=2, cells_arm=6)
    f = NodeFields.from_function(g, lambda x: np.stack([np.sin(50 * x[:, 2]), x[:, 0] * x[:, 1], 0 * x[:, 0] + 1], 1))
    path = grids.io.write(tmp_path / "tee.vtu", g, f)
    g2, f2 = grids.io.read(path)
    assert [b.name for b in g2.blocks] == [b.name for b in g.blocks]
    for a, b in zip(g.blocks, g2.blocks, strict=True):
        assert np.array_equal(a.nodes, b.nodes) and a.group == b.group
        assert dict(a.faces) == dict(b.faces)
    assert g2.connections.keys() == g.connections.keys()
    for name in ("velocity", "vorticity", "contravariant_velocity", "mapped_vorticity", "basis_matrix"):
        for a, b in zip(getattr(f, name), getattr(f2, name), strict=True):
            assert np.array_equal(a, b), name


def test_io_keeps_moving_walls_and_reads_without_fields(tmp_path):
    g = grids.drum(cells_around=16, cells_radial=2, cells_axial=8, axial_blocks=2, angular_velocity=2.5)
    g2, f2 = grids.io.read(grids.io.write(tmp_path / "drum.vtu", g))
    assert f2 is None
    walls = g2.faces_of_kind("wall")
    assert walls and all(np.allclose(face.angular_velocity, [2.5, 0, 0]) for _, _, face in walls)
    import meshio
    mesh = meshio.read(tmp_path / "drum.vtu")
    assert mesh.cells[0].type == "hexahedron" and len(mesh.cells[0].data) == g.n_cells
    # every hexahedron has positive volume in VTK order (ParaView shows it right side out)
    p = mesh.points[mesh.cells[0].data]
    vol = np.einsum("na,na->n", p[:, 1] - p[:, 0], np.cross(p[:, 3] - p[:, 0], p[:, 4] - p[:, 0]))
    assert (vol > 0).all()
    with pytest.raises(ValueError, match="vtu"):
        grids.io.write(tmp_path / "drum.xdmf", g)
