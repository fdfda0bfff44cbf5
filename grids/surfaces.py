"""Triangle surfaces for mesh walls: read from a file (``grids.io.read_triangles``: STL,
OBJ, anything meshio reads), scaled, offset, welded, checked and, if asked, flipped.

A :class:`Surface` is immutable: points (V, 3) and triangles (T, 3) of point indices.
STL stores each triangle's own three vertices, so coincident vertices are first merged
(:meth:`Surface.welded`, within :data:`WELD_FRACTION` of the mesh's size); the checks
then work on the shared edges:

* a *degenerate* triangle: two of its vertices welded into one, or its smallest height
  (twice its area over its longest edge) within the weld tolerance;
* *inconsistent normals*: two triangles that traverse their shared edge in the same
  direction (the normal (v1 − v0) × (v2 − v0) of one of them points the other way);
* a *hole*: an edge of only one triangle.  A closed mesh (a drum, a body) has none; an
  open one (a plate, a chute) says so (``check(open=True)``);
* an edge of more than two triangles (surfaces meeting at a seam): give them as
  separate walls.

Each fault is a :class:`SurfaceError` with one line naming the first triangle at fault
(its index in the file) and its vertices.

A closed mesh wound inconsistently (as exporters often write one) can be re-wound:
:meth:`Surface.oriented` turns every triangle to agree with its neighbours across their
shared edges, then points each closed piece's normals into the volume it encloses
(``"inward"``: a drum, a container) or out of it (``"outward"``: a body, a paddle).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: the sides a closed mesh's normals may be oriented to
ORIENTATIONS = ("inward", "outward")
#: vertices closer than this fraction of the mesh's bounding-box diagonal are one vertex;
#: a triangle thinner than that is degenerate
WELD_FRACTION = 1e-6


class SurfaceError(ValueError):
    """A triangle surface that cannot be a wall, with a one-line message."""


def _point(p) -> str:
    return "[" + ", ".join(f"{c:.6g}" for c in p) + "]"


@dataclass(frozen=True)
class Surface:
    """Points (V, 3) and triangles (T, 3) of point indices; normals (v1 − v0) × (v2 − v0)."""

    points: np.ndarray
    triangles: np.ndarray

    @property
    def vertices(self) -> np.ndarray:
        """(T, 3, 3): each triangle's three vertices."""
        return np.ascontiguousarray(self.points[self.triangles], dtype=np.float64)

    @property
    def size(self) -> float:
        """The diagonal of the bounding box of the triangles' vertices [m]."""
        used = self.points[np.unique(self.triangles)] if len(self.triangles) else np.zeros((1, 3))
        return float(np.linalg.norm(used.max(axis=0) - used.min(axis=0)))

    @property
    def weld_tolerance(self) -> float:
        return WELD_FRACTION * self.size

    def write(self, path, binary: bool = True):
        """Write the surface to ``path`` (.stl binary unless ``binary`` is false, .obj, ...)."""
        from .io import write_triangles
        return write_triangles(path, self.points, self.triangles, binary=binary)

    def transformed(self, scale: float = 1.0, offset=(0.0, 0.0, 0.0)) -> Surface:
        """x → scale x + offset."""
        return Surface(scale * self.points + np.asarray(offset, float), self.triangles)

    def flipped(self) -> Surface:
        """Every triangle traversed the other way: every normal reversed."""
        return Surface(self.points, np.ascontiguousarray(self.triangles[:, ::-1]))

    def _edges(self):
        """Every triangle's edges grouped by the edge: (lo, hi, owner, forward, first,
        count), sorted by (lo, hi, owner); the group of an edge starts at ``first`` and
        holds ``count`` triangles, ``forward`` where one traverses it from lo to hi."""
        tri = self.triangles
        start, end = tri.reshape(-1), tri[:, [1, 2, 0]].reshape(-1)
        owner = np.repeat(np.arange(len(tri)), 3)
        lo, hi = np.minimum(start, end), np.maximum(start, end)
        order = np.lexsort((owner, hi, lo))
        lo, hi, owner, forward = lo[order], hi[order], owner[order], (start < end)[order]
        new = np.concatenate([[True], (lo[1:] != lo[:-1]) | (hi[1:] != hi[:-1])])
        first = np.flatnonzero(new)
        count = np.diff(np.concatenate([first, [len(lo)]]))
        return lo, hi, owner, forward, first, count

    def _edge_neighbours(self):
        """(t, u, same): triangles t and u share an edge, traversed the same way by both
        when ``same``; and the number of edges of one triangle only."""
        _, _, owner, forward, first, count = self._edges()
        pairs = first[count == 2]
        return owner[pairs], owner[pairs + 1], forward[pairs] == forward[pairs + 1], int(np.sum(count == 1))

    def oriented(self, side: str) -> Surface:
        """The triangles re-wound to agree across every shared edge, each closed piece's
        normals pointing ``side`` ("inward" or "outward" of the volume it encloses).  A
        mesh with a hole, or one that cannot be wound consistently (a Möbius strip), is a
        :class:`SurfaceError`."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import breadth_first_order, connected_components
        if side not in ORIENTATIONS:
            raise SurfaceError(f"orient = {side!r} is unknown; allowed: {', '.join(ORIENTATIONS)}")
        t, u, same, holes = self._edge_neighbours()
        if holes:
            raise SurfaceError(f"cannot be oriented {side}: it has {holes} open edges; allowed: a closed mesh")
        T = len(self.triangles)
        # 2 where the neighbours traverse their edge the same way (one must be turned), 1 else
        agree = coo_matrix((np.where(same, 2, 1), (t, u)), shape=(T, T)).tocsr()
        agree = (agree + agree.T).tocsr()
        turned = np.zeros(T, bool)
        n_pieces, piece = connected_components(agree, directed=False)
        _, seeds = np.unique(piece, return_index=True)
        for seed in seeds:
            order, parent = breadth_first_order(agree, int(seed), directed=False)
            children = order[1:]
            # each child turns as its parent does, and once more where they traverse
            # their edge alike (the tree edges' flags looked up at once)
            flips = np.asarray(agree[parent[children], children]).ravel() == 2
            for child, flip in zip(children.tolist(), flips.tolist(), strict=True):
                turned[child] = turned[parent[child]] ^ flip
        clash = np.flatnonzero(same ^ turned[t] ^ turned[u])
        if len(clash):
            raise SurfaceError(f"cannot be oriented {side}: triangles {int(t[clash[0]])} and {int(u[clash[0]])} "
                               "cannot be wound alike (the surface is one-sided); allowed: an orientable closed mesh")
        v = self.points[self.triangles]
        volume = np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])) * np.where(turned, -1.0, 1.0)
        enclosed = np.bincount(piece, weights=volume, minlength=n_pieces)    # > 0: normals outward
        turned ^= (enclosed[piece] > 0) == (side == "inward")
        tri = np.where(turned[:, None], self.triangles[:, ::-1], self.triangles)
        return Surface(self.points, np.ascontiguousarray(tri))

    def welded(self) -> Surface:
        """Points within the weld tolerance of each other merged into the lowest-numbered
        one (transitively); the triangles renumbered, their order kept."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components
        from scipy.spatial import cKDTree
        n = len(self.points)
        pairs = cKDTree(self.points).query_pairs(self.weld_tolerance, output_type="ndarray")
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        _, label = connected_components(graph, directed=False)
        first = np.full(label.max() + 1 if n else 0, n, np.int64)
        np.minimum.at(first, label, np.arange(n))
        keep, index = np.unique(first[label], return_inverse=True)
        return Surface(self.points[keep], index.reshape(-1)[self.triangles])

    def check(self, open: bool = False) -> None:
        """Raise a :class:`SurfaceError` for the first degenerate triangle, then for the
        first edge whose triangles disagree (see the module docstring)."""
        self._check_degenerate()
        self._check_edges(open)

    def _check_degenerate(self):
        v = self.points[self.triangles]
        edges = np.linalg.norm(v[:, [1, 2, 0]] - v, axis=2)
        area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
        longest = edges.max(axis=1)
        height = np.where(longest > 0, 2.0 * area / np.where(longest > 0, longest, 1.0), 0.0)
        repeated = ((self.triangles[:, 0] == self.triangles[:, 1]) | (self.triangles[:, 1] == self.triangles[:, 2])
                    | (self.triangles[:, 2] == self.triangles[:, 0]))
        bad = np.flatnonzero(repeated | (height <= self.weld_tolerance))
        if len(bad):
            t = int(bad[0])
            raise SurfaceError(
                f"triangle {t} is degenerate (vertices {', '.join(_point(p) for p in v[t])}: area {area[t]:.3g} m^2, "
                f"height {height[t]:.3g} m; {len(bad)} such triangles); allowed: triangles higher than "
                f"{WELD_FRACTION:g} of the mesh's size ({self.weld_tolerance:.3g} m)")

    def _check_edges(self, open: bool):
        lo, hi, owner, forward, first, count = self._edges()
        p = self.points

        def edge(k):            # as the triangle owner[k] traverses it
            a, b = (lo[k], hi[k]) if forward[k] else (hi[k], lo[k])
            return f"{_point(p[a])} -> {_point(p[b])}"

        crowded = first[count > 2]
        if len(crowded):
            k = int(crowded[0])
            raise SurfaceError(f"triangles {', '.join(str(int(t)) for t in owner[k:k + count[first == k][0]])} "
                               f"share the edge {edge(k)}; allowed: at most two triangles on an edge (give surfaces "
                               f"that meet at a seam as separate walls)")
        pairs = first[count == 2]
        same = pairs[forward[pairs] == forward[pairs + 1]]
        if len(same):
            k = int(same[0])
            raise SurfaceError(f"triangles {int(owner[k])} and {int(owner[k + 1])} traverse their shared edge "
                               f"{edge(k)} in the same direction: their normals are inconsistent ({len(same)} such "
                               f"edges); allowed: each edge traversed once each way, all normals to the particles' "
                               f"side")
        single = first[count == 1]
        if len(single) and not open:
            k = int(single[0])
            raise SurfaceError(f"triangle {int(owner[k])}'s edge {edge(k)} belongs to no other triangle: the mesh has "
                               f"a hole ({len(single)} open edges); allowed: a closed mesh, or open = true for a "
                               f"plate or chute")


def load_surface(path, scale: float = 1.0, offset=(0.0, 0.0, 0.0), flip: bool = False,
                 open: bool = False, orient: str | None = None) -> Surface:
    """The triangles of a mesh file, scaled and offset, welded, re-wound to ``orient``
    ("inward" or "outward", :meth:`Surface.oriented`) if asked, checked and flipped if
    asked.  A missing or unreadable file, one without triangles, or a mesh that fails
    :meth:`Surface.check` is a :class:`SurfaceError`; triangle indices in messages are
    those of the file."""
    import os

    from .io import read_triangles
    if not os.path.isfile(path) or not os.access(path, os.R_OK):
        raise SurfaceError("is not a readable file; allowed: a triangle mesh that meshio reads (.stl, .obj, .ply, "
                           ".vtk, .vtu, ...)")
    try:
        points, triangles, others = read_triangles(path)
    except Exception as exc:          # noqa: BLE001 (third-party readers raise anything)
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise SurfaceError(f"cannot be read ({text}); allowed: a triangle mesh that meshio reads") from None
    if not len(triangles):
        held = f" (it holds {', '.join(others)} cells)" if others else ""
        raise SurfaceError(f"holds no triangles{held}; allowed: a surface mesh of triangles")
    surface = Surface(np.asarray(points, np.float64), np.asarray(triangles, np.int64))
    surface = surface.transformed(scale, offset).welded()
    try:
        if orient is not None:
            surface = surface.oriented(orient)
        surface.check(open=open)
    except SurfaceError as exc:
        raise SurfaceError(f"is not a valid wall: {exc}") from None
    return surface.flipped() if flip else surface


def cylinder_surface(diameter: float, length: float, around: int, along: int, centre=(0.0, 0.0, 0.0)) -> Surface:
    """The inside of a closed cylinder along x (a drum) as a closed triangle surface with
    its normals into the cylinder: ``around`` × ``along`` quads on the side wall, each
    split in two, and each end disk a fan of ``around`` triangles about its centre.  The
    rim's vertices start at angle −π, so that a fold lies at −π/2 when ``around`` is a
    multiple of 4 (as the drum grid's walls)."""
    r = 0.5 * diameter
    theta = -np.pi + 2.0 * np.pi * np.arange(around) / around
    x = np.linspace(-0.5 * length, 0.5 * length, along + 1)
    ring = np.stack([np.cos(theta), np.sin(theta)], axis=1) * r
    side = np.array([(xi, y, z) for xi in x for y, z in ring])
    ends = np.array([(x[0], 0.0, 0.0), (x[-1], 0.0, 0.0)])
    points = np.concatenate([side, ends]) + np.asarray(centre, float)
    j = np.arange(around)
    j2 = (j + 1) % around
    tris = []
    for i in range(along):
        a, b = i * around + j, i * around + j2
        c, d = (i + 1) * around + j2, (i + 1) * around + j
        tris += [np.stack([a, c, b], axis=1), np.stack([a, d, c], axis=1)]
    first, last = len(side), len(side) + 1
    tris.append(np.stack([np.full(around, first), j, j2], axis=1))                  # x = −L/2, normal +x
    tris.append(np.stack([np.full(around, last), along * around + j2, along * around + j], axis=1))
    return Surface(points, np.concatenate(tris).astype(np.int64))


def box_surface(lower, upper) -> Surface:
    """The outside of the box [lower, upper] (a paddle, an obstacle) as a closed triangle
    surface with its normals out of the box: two triangles a face."""
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    corners = np.array([[(lo, hi)[(k >> d) & 1][d] for d in range(3)] for k in range(8)])
    # each face as its four corners, counter-clockwise seen from outside
    faces = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    tris = [(a, b, c) for a, b, c, d in faces] + [(a, c, d) for a, b, c, d in faces]
    return Surface(corners, np.array(tris, np.int64))
