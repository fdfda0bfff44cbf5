"""Velocity fields read with meshio and interpolated onto grid nodes (fluid/imported.py)."""
import meshio
import numpy as np
import pytest

import grids.builders as gb
from fluid.imported import OutsideDataError, import_velocity, read_velocity_field


def linear_field(x):
    x = np.asarray(x)
    return np.stack([1 + 2 * x[..., 0] - x[..., 1], 0.5 * x[..., 2] + x[..., 0],
                     0.1 - 3 * x[..., 1]], axis=-1)


def structured_points(lower, upper, n, wobble=0.0):
    axes = [np.linspace(lower[a], upper[a], n[a]) for a in range(3)]
    p = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    if wobble:                 # curved, non-affine cells that keep the outer box
        inside = (p > np.array(lower)) & (p < np.array(upper))
        p = p + wobble * np.sin(7 * p[..., [1, 2, 0]]) * inside
    return p


def hexahedra(n):
    index = np.arange(np.prod(n)).reshape(n)
    ni, nj, nk = n
    corners = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]
    return np.stack([index[a:ni - 1 + a, b:nj - 1 + b, c:nk - 1 + c].reshape(-1)
                     for a, b, c in corners], axis=1)


def write_hex_file(path, lower, upper, n, field, wobble=0.0, name="velocity"):
    p = structured_points(lower, upper, n, wobble).reshape(-1, 3)
    meshio.Mesh(p, [("hexahedron", hexahedra(n))], point_data={name: field(p)}).write(path)
    return path


def pipe_grid():
    return gb.pipe(radius=0.01, length=0.03, cells_around=8, cells_radial=2, cells_axial=6, axial_blocks=2)


def test_linear_field_on_hexahedra_is_reproduced_exactly(tmp_path):
    path = write_hex_file(tmp_path / "data.vtu", (-0.005, -0.011, -0.011), (0.035, 0.011, 0.011),
                          (9, 7, 7), linear_field, wobble=0.0005)
    grid = pipe_grid()
    velocity = import_velocity(path, grid)
    assert set(velocity) == {b.name for b in grid.blocks}
    for block in grid.blocks:
        assert velocity[block.name].shape == block.nodes.shape
        np.testing.assert_allclose(velocity[block.name], linear_field(block.nodes), rtol=0, atol=1e-13)


@pytest.mark.parametrize("suffix", [".vtu", ".vtk"])
def test_linear_field_on_tetrahedra_and_legacy_vtk(tmp_path, suffix):
    rng = np.random.default_rng(4)
    box = structured_points((-0.002, -0.012, -0.012), (0.032, 0.012, 0.012), (5, 5, 5)).reshape(-1, 3)
    points = np.concatenate([box, rng.uniform((0, -0.01, -0.01), (0.03, 0.01, 0.01), (300, 3))])
    from scipy.spatial import Delaunay
    tets = Delaunay(points).simplices
    path = tmp_path / f"tets{suffix}"
    meshio.Mesh(points, [("tetra", tets)], point_data={"U": linear_field(points)}).write(path)
    grid = pipe_grid()
    velocity = import_velocity(path, grid)
    for block in grid.blocks:
        np.testing.assert_allclose(velocity[block.name], linear_field(block.nodes), rtol=0, atol=1e-12)


def test_point_cloud_is_interpolated_in_its_delaunay_tetrahedra(tmp_path):
    points = structured_points((-0.002, -0.012, -0.012), (0.032, 0.012, 0.012), (6, 6, 6)).reshape(-1, 3)
    path = tmp_path / "cloud.vtu"
    meshio.Mesh(points, [("vertex", np.arange(len(points))[:, None])],
                point_data={"vel": linear_field(points)}).write(path)
    field = read_velocity_field(path)
    assert "point cloud" in field.source
    grid = pipe_grid()
    velocity = import_velocity(field, grid)
    for block in grid.blocks:
        np.testing.assert_allclose(velocity[block.name], linear_field(block.nodes), rtol=0, atol=1e-12)


def smooth_field(x):
    x = np.asarray(x)
    return np.stack([np.cos(80 * x[..., 1]) * np.cos(80 * x[..., 2]), np.sin(60 * x[..., 0]),
                     x[..., 1] * x[..., 2] * 1e4], axis=-1)


def test_smooth_field_converges_at_second_order_in_the_data_spacing(tmp_path):
    grid = pipe_grid()
    errors = []
    for n in (9, 17, 33):
        path = write_hex_file(tmp_path / f"p{n}.vtu", (0.0, -0.0125, -0.0125), (0.03, 0.0125, 0.0125),
                              (n, n, n), smooth_field)
        velocity = import_velocity(path, grid)
        errors.append(max(np.abs(velocity[b.name] - smooth_field(b.nodes)).max() for b in grid.blocks))
    assert errors[2] < 0.01
    assert errors[0] / errors[1] > 3.0 and errors[1] / errors[2] > 3.0    # h² → 4


def test_grid_outside_the_data_is_a_clear_error(tmp_path):
    # the data stops at x = 0.025; the pipe runs to x = 0.03
    path = write_hex_file(tmp_path / "short.vtu", (0.0, -0.011, -0.011), (0.025, 0.011, 0.011),
                          (6, 5, 5), linear_field)
    with pytest.raises(OutsideDataError, match=r"grid nodes lie outside the data of .*short.vtu.*"
                                               r"the worst, block 's1\.[a-z0-9]+' node .* is 5\.000e-03 m outside"):
        import_velocity(path, pipe_grid())


def test_outside_tolerance_accepts_nodes_just_beyond_the_data(tmp_path):
    # data box 0.1 mm inside the pipe wall's reach
    path = write_hex_file(tmp_path / "tight.vtu", (0.0, -0.0099, -0.0099), (0.03, 0.0099, 0.0099),
                          (4, 6, 6), linear_field)
    grid = pipe_grid()
    with pytest.raises(OutsideDataError, match="1.000e-04 m outside"):
        import_velocity(path, grid)
    velocity = import_velocity(path, grid, outside_tolerance=2e-4)
    for block in grid.blocks:
        nodes = np.clip(block.nodes, (0.0, -0.0099, -0.0099), (0.03, 0.0099, 0.0099))
        np.testing.assert_allclose(velocity[block.name], linear_field(nodes), rtol=0, atol=1e-12)


def test_velocity_field_is_found_by_name_or_asked_for(tmp_path):
    p = structured_points((0, 0, 0), (1, 1, 1), (3, 3, 3)).reshape(-1, 3)
    mesh = meshio.Mesh(p, [("hexahedron", hexahedra((3, 3, 3)))],
                       point_data={"a": linear_field(p), "b": 2 * linear_field(p), "T": p[:, 0]})
    mesh.write(tmp_path / "two.vtu")
    with pytest.raises(ValueError, match=r"give field=, one of \['a', 'b'\]"):
        read_velocity_field(tmp_path / "two.vtu")
    with pytest.raises(ValueError, match="'T' has shape"):
        read_velocity_field(tmp_path / "two.vtu", field="T")
    field = read_velocity_field(tmp_path / "two.vtu", field="b")
    np.testing.assert_allclose(field.velocity([[0.3, 0.6, 0.2]]), 2 * linear_field([[0.3, 0.6, 0.2]]))
    with pytest.raises(OutsideDataError, match="1 of 1 points"):
        field.velocity([[1.5, 0.5, 0.5]])
