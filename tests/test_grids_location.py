"""Point location: every interior point is found, outside points are reported."""
import numpy as np
import pytest

import grids
from grids import Block, Face, LocationCache, MultiBlockGrid, NodeFields, ParticleSampler


def grids_under_test():
    return {
        "drum": grids.drum(cells_around=16, cells_radial=2, cells_axial=8, axial_blocks=2),
        "bend": grids.pipe_bend(cells_around=8, cells_radial=2, cells_bend=8, cells_leg=2),
        "tjunction": grids.t_junction(cells_around=16, cells_radial=2, cells_arm=6),
    }


@pytest.fixture(scope="module", params=["drum", "bend", "tjunction"])
def grid(request):
    return grids_under_test()[request.param]


def trilinear(block, cell, local):
    i, j, k = cell
    w = np.einsum("a,b,c->abc", [1 - local[0], local[0]], [1 - local[1], local[1]], [1 - local[2], local[2]])
    return np.einsum("abc,abcd->d", w, block.nodes[i:i + 2, j:j + 2, k:k + 2])


def points_in_cells(grid, n, rng, on_faces=False):
    """Points made from random (block, cell, local); with on_faces a local coordinate
    is set to exactly 0 or 1 (cell and block faces)."""
    pts, src = [], []
    for _ in range(n):
        b = rng.integers(len(grid.blocks))
        block = grid.blocks[b]
        cell = [rng.integers(m) for m in block.cell_shape]
        local = rng.random(3)
        if on_faces:
            local[rng.integers(3)] = float(rng.integers(2))
            if rng.random() < 0.3:  # an edge
                local[rng.integers(3)] = float(rng.integers(2))
        pts.append(trilinear(block, cell, local))
        src.append(b)
    return np.array(pts), np.array(src)


def test_every_interior_point_finds_its_block_and_cell(grid):
    rng = np.random.default_rng(11)
    pts, src = points_in_cells(grid, 3000, rng)
    s = ParticleSampler(grid)
    loc = s.locate(pts)
    assert not loc.outside.any()
    assert (loc.block == src).mean() > 0.99  # the rest lie on shared faces of two blocks
    x = np.array([trilinear(grid.blocks[b], c, s) for b, c, s in zip(loc.block, loc.cell, loc.local, strict=True)])
    assert np.abs(x - pts).max() < 1e-14


def test_points_within_round_off_of_block_faces_are_inside(grid):
    rng = np.random.default_rng(12)
    pts, _ = points_in_cells(grid, 3000, rng, on_faces=True)
    scale = np.abs(grid.bounds).max()
    jitter = rng.choice([-1.0, 0.0, 1.0], size=pts.shape) * 4e-16 * scale
    pts = pts + jitter
    s = ParticleSampler(grid)
    loc = s.locate(pts)
    # points on wall/inlet/outlet faces nudged outward by round-off still count as inside
    assert not loc.outside.any()
    x = np.array([trilinear(grid.blocks[b], c, s) for b, c, s in zip(loc.block, loc.cell, loc.local, strict=True)])
    assert np.abs(x - pts).max() < 1e-14 * scale


def test_outside_points_are_reported_not_clamped():
    g = grids.drum(cells_around=16, cells_radial=2, cells_axial=8, axial_blocks=2)
    r, half = 0.025, 0.045
    rng = np.random.default_rng(13)
    n = 2000
    th = 2 * np.pi * rng.random(n)
    x = rng.uniform(-half, half, n)
    beyond_side = np.stack([x, 1.0001 * r * np.cos(th), 1.0001 * r * np.sin(th)], 1)
    beyond_end = np.stack([np.sign(x) * (half + 1e-6 + rng.random(n) * 1e-3),
                           0.9 * r * np.cos(th), 0.9 * r * np.sin(th)], 1)
    far = rng.normal(size=(n, 3))
    far = far / np.linalg.norm(far, axis=1, keepdims=True) * 0.2
    # between a wall chord and the circle (inside the cylinder, outside the polygonal grid)
    k = rng.integers(16, size=n)
    mid = (k + 0.5) * 2 * np.pi / 16
    chord_gap = np.stack([x, 0.9995 * r * np.cos(mid), 0.9995 * r * np.sin(mid)], 1)
    s = ParticleSampler(g, NodeFields.from_function(g, lambda p: np.cross([1.0, 0, 0], p)))
    for pts in (beyond_side, beyond_end, far, chord_gap):
        loc = s.locate(pts)
        assert loc.outside.all()
        u, w, inside = s.sample(pts, cache=LocationCache.cold(n))
        assert not inside.any() and np.isnan(u).all() and np.isnan(w).all()


def test_tjunction_outside_points_near_the_junction():
    g = grids.t_junction(cells_around=16, cells_radial=2, cells_arm=6)
    rng = np.random.default_rng(14)
    p = rng.uniform(-0.03, 0.03, size=(20000, 3))
    r_main = np.hypot(p[:, 1], p[:, 2])
    r_branch = np.hypot(p[:, 0], p[:, 1])
    clearly_in = (r_main < 0.0098 * np.cos(np.pi / 16)) | ((r_branch < 0.0098 * np.cos(np.pi / 16)) & (p[:, 2] > 0))
    clearly_out = (r_main > 0.0101) & ((r_branch > 0.0101) | (p[:, 2] < 0))
    loc = ParticleSampler(g).locate(p)
    assert not loc.outside[clearly_in].any()
    assert loc.outside[clearly_out].all()


def test_warm_start_walks_across_blocks_and_matches_cold_start():
    g = grids.drum(cells_around=16, cells_radial=2, cells_axial=8, axial_blocks=2)
    s = ParticleSampler(g, NodeFields.from_function(g, lambda p: np.cross([2.0, 0, 0], p)))
    rng = np.random.default_rng(15)
    n = 5000
    r = 0.024 * np.sqrt(rng.random(n))
    th = 2 * np.pi * rng.random(n)
    pts = np.stack([rng.uniform(-0.044, 0.044, n), r * np.cos(th), r * np.sin(th)], 1)
    cache = LocationCache.cold(n)
    s.sample(pts, cache)
    start_blocks = cache.block.copy()
    for _ in range(30):  # turn with the drum: particles cross cells and blocks
        ang = 0.05
        rot = np.array([[1, 0, 0], [0, np.cos(ang), -np.sin(ang)], [0, np.sin(ang), np.cos(ang)]])
        pts = pts @ rot.T + rng.normal(scale=2e-4, size=pts.shape) * [1, 0, 0]
        pts[:, 0] = np.clip(pts[:, 0], -0.0449, 0.0449)
        u_warm, w_warm, inside = s.sample(pts, cache)
        assert inside.all()
        u_cold, w_cold, _ = s.sample(pts, LocationCache.cold(n))
        assert np.abs(u_warm - u_cold).max() < 1e-13
    assert (cache.block != start_blocks).mean() > 0.5


def test_walk_across_a_permuted_connection():
    """Block b's index axes are permuted and reversed relative to a's: the walk maps cells."""
    a = grids.box((0, 0, 0), (1, 1, 1), (3, 4, 5)).blocks[0]
    b = grids.box((1, 0, 0), (2, 1, 1), (3, 4, 5)).blocks[0]
    nodes = np.transpose(b.nodes, (2, 0, 1, 3))[::-1, ::-1, :]
    bb = Block("b", nodes, {f: Face("wall") for f in grids.FACE_NAMES})
    face = [f for f in grids.FACE_NAMES if np.allclose(bb.face_nodes(f)[..., 0], 1.0)][0]
    g = MultiBlockGrid([Block("a", a.nodes, {**a.faces, "imax": Face("connection")}),
                        bb.with_faces(**{face: Face("connection")})])
    s = ParticleSampler(g, NodeFields.from_function(g, lambda x: x))
    rng = np.random.default_rng(16)
    pts = rng.uniform([1.01, 0, 0], [1.99, 1, 1], size=(500, 3))
    cache = LocationCache(np.zeros(500, np.int64), np.tile([2, 1, 1], (500, 1)), np.full((500, 3), 0.5))
    u, _, inside = s.sample(pts, cache)  # start every walk in block a
    assert inside.all() and (cache.block == 1).all()
    assert np.abs(u - pts).max() < 1e-14


def test_cache_take_reorders_with_the_particles():
    g = grids.box(shape=(4, 4, 4))
    s = ParticleSampler(g, NodeFields.from_function(g, lambda x: 2 * x))
    pts = np.random.default_rng(17).random((100, 3))
    cache = LocationCache.cold(100)
    s.sample(pts, cache)
    order = np.random.default_rng(18).permutation(100)
    sub = cache.take(order)
    u, _, inside = s.sample(pts[order], sub)
    assert inside.all() and np.abs(u - 2 * pts[order]).max() < 1e-14
    with pytest.raises(ValueError, match="cache holds"):
        s.sample(pts[:10], cache)


def test_the_answer_does_not_depend_on_the_cached_guess(grid):
    """The same points located from a cold start, and from caches left by two different
    earlier positions, give bitwise the same cells, mapped coordinates and fluid: the
    histories of particles differ between runs on different numbers of MPI ranks, and
    their answers must not."""
    rng = np.random.default_rng(11)
    pts, _ = points_in_cells(grid, 400, rng)
    # and points exactly on faces between two cells of a block (a point within 1e-10 of a
    # face between two blocks may still take either block, as its history has it)
    on_faces = []
    for _ in range(200):
        block = grid.blocks[rng.integers(len(grid.blocks))]
        d = rng.integers(3)
        if block.cell_shape[d] < 2:
            continue
        cell = [rng.integers(m) for m in block.cell_shape]
        cell[d] = rng.integers(1, block.cell_shape[d])
        local = rng.random(3)
        local[d] = 0.0
        on_faces.append(trilinear(block, cell, local))
    pts = np.concatenate([pts, np.array(on_faces)])
    sampler = ParticleSampler(grid, NodeFields.from_function(grid, lambda p: np.cross([1.0, 0.5, 0], p) + p ** 2))
    answers = []
    for shift in (None, 1e-4, -3e-4):
        cache = LocationCache.cold(len(pts))
        if shift is not None:             # a history: located first somewhere near
            sampler.sample(pts + shift * rng.standard_normal(pts.shape), cache)
        u, w, inside = sampler.sample(pts, cache)
        answers.append((cache.block.copy(), cache.cell.copy(), cache.local.copy(), u, w, inside))
    for other in answers[1:]:
        for a, b in zip(answers[0], other, strict=True):
            assert np.array_equal(a, b, equal_nan=True)
