"""Blocks, metrics, face kinds, builders, multi-block matching."""
import numpy as np
import pytest

import grids
from grids import Block, Face, GridError, MultiBlockGrid


def curved_grids():
    return {
        "drum": grids.drum(cells_around=16, cells_radial=2, cells_axial=8, axial_blocks=2),
        "bend": grids.pipe_bend(cells_around=8, cells_radial=2, cells_bend=8, cells_leg=2),
        "tjunction": grids.t_junction(cells_around=16, cells_radial=2, cells_arm=6),
    }


@pytest.fixture(scope="module")
def curved():
    return curved_grids()


def test_basis_matrix_inverts_dx_dxi_on_curved_grids(curved):
    for g in curved.values():
        for b in g.blocks:
            prod = np.einsum("...ij,...jk->...ik", b.basis_matrix, b.dx_dxi)
            assert np.abs(prod - np.eye(3)).max() < 1e-12, b.name
            assert np.allclose(b.jacobian, np.linalg.det(b.dx_dxi), rtol=1e-13, atol=0)
            assert (b.jacobian > 0).all()


def test_affine_grid_metrics_are_exact():
    a = np.array([[0.9, 0.3, -0.1], [0.2, 1.1, 0.25], [-0.15, 0.05, 0.7]])  # x = A ξ h + x0
    h = 0.013
    ijk = np.stack(np.meshgrid(np.arange(6), np.arange(5), np.arange(4), indexing="ij"), axis=-1)
    nodes = (ijk * h) @ a.T + np.array([0.3, -0.2, 0.1])
    b = Block("affine", nodes, {f: Face("wall") for f in grids.FACE_NAMES})
    exact_c = np.linalg.inv(a * h)
    assert np.abs(b.dx_dxi - a * h).max() < 1e-15
    assert np.abs(b.basis_matrix - exact_c).max() < 1e-12 * np.abs(exact_c).max()
    assert np.allclose(b.jacobian, np.linalg.det(a * h), rtol=1e-13, atol=0)


def test_geometric_conservation_law(curved):
    for g in curved.values():
        for b in g.blocks:
            m = b.conservative_metrics
            assert np.abs(b.gcl_residual()).max() < 1e-12 * np.abs(m).max(), b.name


def test_conservative_metrics_converge_to_jacobian_times_basis():
    """J·C from the inverse and the conservative (GCL) form agree to second order."""
    diffs = []
    for res in (1, 2, 4):
        g = grids.pipe_bend(cells_around=8, cells_radial=2, cells_bend=8, cells_leg=2, resolution=res)
        diffs.append(max(np.abs(b.conservative_metrics - b.jacobian[..., None, None] * b.basis_matrix).max()
                         / np.abs(b.conservative_metrics).max() for b in g.blocks))
    assert diffs[0] / diffs[1] >= 3.5 and diffs[1] / diffs[2] >= 3.5, diffs


def test_metrics_are_read_only(curved):
    b = curved["drum"].blocks[0]
    for arr in (b.nodes, b.dx_dxi, b.basis_matrix, b.jacobian):
        with pytest.raises(ValueError):
            arr[0, 0, 0] = 1.0
    with pytest.raises(AttributeError):
        b.name = "other"


def test_folded_cell_is_an_error_naming_block_and_cell():
    nodes = grids.box(shape=(4, 4, 4)).blocks[0].nodes.copy()
    nodes[2, 1, 3] += np.array([0.6, 0.0, 0.0])  # pushes node (2,1,3) beyond its neighbour along i
    with pytest.raises(GridError, match=r"block 'bad'.*cell \(\d, \d, \d\)"):
        Block("bad", nodes, {f: Face("wall") for f in grids.FACE_NAMES})
    flat = nodes.copy()
    flat[..., 2] = 0.0  # zero thickness: every cell degenerate
    with pytest.raises(GridError, match="cell"):
        Block("flat", flat, {f: Face("wall") for f in grids.FACE_NAMES})


def test_face_kind_validation():
    with pytest.raises(ValueError, match="wall, connection, inlet, outlet"):
        Face("window")
    with pytest.raises(ValueError, match="only walls move"):
        Face("inlet", velocity=(1, 0, 0))
    f = Face("wall", velocity=(0.1, 0, 0), angular_velocity=(0, 0, 2.0), origin=(1, 0, 0))
    assert np.allclose(f.wall_velocity(np.array([[1.0, 1.0, 0.0]])), [[0.1 - 2.0, 0.0, 0.0]])


def test_drum_connectivity_and_walls(curved):
    g = grids.drum()
    assert len(g.blocks) == 20 and set(g.groups) == {"s0", "s1", "s2", "s3"}
    omega = 0.93 * 2 * np.pi
    for _, _, face in g.faces_of_kind("wall"):
        assert np.allclose(face.angular_velocity, [omega, 0, 0])
    # every connection is reciprocal and its index map sends shared nodes onto shared nodes
    for (bn, fn), c in g.connections.items():
        back = g.connections[(c.neighbour, c.neighbour_face)]
        assert (back.neighbour, back.neighbour_face) == (bn, fn)
        a, nb = g.block(bn), g.block(c.neighbour)
        axis, side = grids.block.FACE_AXIS[fn]
        idx = np.argwhere(np.ones(a.shape, bool))
        idx = idx[idx[:, axis] == (a.shape[axis] - 1 if side else 0)]
        mapped = idx @ c.permutation.T + c.offset
        assert np.abs(nb.nodes[tuple(mapped.T)] - a.nodes[tuple(idx.T)]).max() < 1e-12
    assert abs(g.bounds[0, 0] + 0.045) < 1e-15 and abs(g.bounds[1, 0] - 0.045) < 1e-15


def test_builder_volumes_match_the_polygonal_sections(curved):
    n = 16  # cells around
    r = 0.025
    polygon = 0.5 * n * r**2 * np.sin(2 * np.pi / n)
    assert curved["drum"].volume == pytest.approx(polygon * 0.09, rel=1e-7)
    # T-junction: three mitred pipes of radius ρ enclose V(ρ) = πρ²(2 L + L_b) − 8ρ³/3; the
    # polygonal section lies between the discs of radius R cos(π/n) and R
    rt, lm, lb = 0.01, 0.04, 0.04

    def vol(rho):
        return np.pi * rho**2 * (2 * lm + lb) - 8 / 3 * rho**3

    tj = curved["tjunction"]
    assert vol(rt * np.cos(np.pi / n)) < tj.volume < vol(rt)
    assert len(tj.blocks) == 24


def test_near_miss_faces_raise_a_clear_error():
    a = grids.box((0, 0, 0), (1, 1, 1), (3, 3, 3)).blocks[0]
    b = grids.box((1, 0, 0), (2, 1, 1), (3, 3, 3)).blocks[0]
    a = Block("a", a.nodes, {**a.faces, "imax": Face("connection")})
    nodes = b.nodes.copy()
    nodes[0, 1, 1, 0] += 1e-4  # one node of b's imin face is off by 1e-4
    b = Block("b", nodes, {**b.faces, "imin": Face("connection")})
    with pytest.raises(GridError, match=r"face 'imax' of block 'a' almost matches face 'imin' of block 'b'.*1\.0+e-04"):
        MultiBlockGrid([a, b])
    c = grids.box((1.5, 0, 0), (2, 1, 1), (3, 3, 3)).blocks[0]
    c = Block("c", c.nodes, {**c.faces, "imin": Face("connection")})
    with pytest.raises(GridError, match="no other connection face coincides"):
        MultiBlockGrid([a, c])


def test_matching_finds_rotated_and_flipped_neighbours():
    """Two boxes joined with the second's index axes permuted and reversed."""
    a = grids.box((0, 0, 0), (1, 1, 1), (3, 4, 5)).blocks[0]
    b = grids.box((1, 0, 0), (2, 1, 1), (3, 4, 5)).blocks[0]
    # reorder b: new (i, j, k) = (k reversed, i, j) keeps it right-handed? check by construction
    nodes = np.transpose(b.nodes, (2, 0, 1, 3))[::-1, :, :]  # axes (k, i, j), first reversed
    nodes = nodes[:, ::-1, :]  # reverse the second too so the block stays right-handed
    bb = Block("b", nodes, {f: Face("wall") for f in grids.FACE_NAMES})
    # its face with nodes at x = 1 is the one at i-index... find it
    face = [f for f in grids.FACE_NAMES if np.allclose(bb.face_nodes(f)[..., 0], 1.0)][0]
    bb = bb.with_faces(**{face: Face("connection")})
    aa = a.with_faces(imax=Face("connection"))
    aa = Block("a", aa.nodes, aa.faces)
    g = MultiBlockGrid([aa, bb])
    c = g.connections[("a", "imax")]
    assert c.neighbour == "b" and c.neighbour_face == face
    for idx in [(3, 0, 0), (3, 4, 5), (3, 1, 3)]:  # nodes of the shared face i = 3
        assert np.allclose(bb.nodes[tuple(c.map_node(idx))], aa.nodes[idx])
