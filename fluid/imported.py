"""Velocity fields from other solvers' files, interpolated onto grid nodes.

Any file meshio reads (VTU, legacy VTK, XDMF, Gmsh, ...) with a 3-component velocity
in its *point* data.  The data's volume cells are split into tetrahedra (a hexahedron
into six around its 0–6 diagonal, a wedge into three, a pyramid into two; quadratic
cells use their corner nodes), and the velocity is interpolated linearly
(barycentrically) in the tetrahedron that contains each query point — exact for
linear fields.  A file with points but no volume cells (a point cloud) is
tetrahedralised by Delaunay triangulation, so its region is the points' convex hull.

A query point outside every tetrahedron by more than ``outside_tolerance`` [m] (plus
1e-10 of the data's extent, for round-off on shared faces) raises
:class:`OutsideDataError` naming how many points, the worst one, and how far out it is.
Points outside by less (a curved wall discretised differently by the two grids) take
the value at the nearest point of the closest tetrahedron.  Distances are exact
(point–triangle distances to the faces of the candidate tetrahedra); a tetrahedron is a
candidate if its bounding box, grown by the acceptance distance, meets the point's bin,
so a point farther out than that is reported as "not near any data cell".

Location uses a uniform bin grid over the data's bounding box and a numba kernel;
cost is about linear in the number of tetrahedra plus queries.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["ImportedField", "OutsideDataError", "read_velocity_field", "import_velocity"]

#: distances below this fraction of the data's extent count as inside (round-off)
ROUND_OFF = 1e-10
#: point-data names tried, in order, when no field name is given
VELOCITY_NAMES = ("velocity", "Velocity", "VELOCITY", "U", "u", "vel", "Vel", "v")

# corner-index tetrahedra of each meshio (VTK-ordered) cell type
_TETRAHEDRA = {
    "tetra": ((0, 1, 2, 3),),
    "hexahedron": ((0, 1, 2, 6), (0, 2, 3, 6), (0, 3, 7, 6), (0, 7, 4, 6), (0, 4, 5, 6), (0, 5, 1, 6)),
    "wedge": ((0, 1, 2, 3), (1, 2, 3, 4), (2, 3, 4, 5)),
    "pyramid": ((0, 1, 2, 4), (0, 2, 3, 4)),
}
_QUADRATIC = {"tetra10": "tetra", "hexahedron20": "hexahedron", "hexahedron24": "hexahedron",
              "hexahedron27": "hexahedron", "wedge15": "wedge", "wedge18": "wedge",
              "pyramid13": "pyramid", "pyramid14": "pyramid"}


class OutsideDataError(ValueError):
    """Query points lie outside the region covered by the imported data."""


# ----------------------------------------------------------------- numba kernels

@njit(cache=True)
def _tetrahedron_geometry(points, tets, degenerate_volume):
    """Inverse edge matrices (T, 3, 3), vertex heights (T, 4), and a usable flag (T,)."""
    n = tets.shape[0]
    inverse = np.zeros((n, 3, 3))
    heights = np.zeros((n, 4))
    usable = np.zeros(n, dtype=np.bool_)
    edges = np.empty((3, 3))
    for t in range(n):
        p0 = points[tets[t, 0]]
        for a in range(3):
            for c in range(3):
                edges[c, a] = points[tets[t, a + 1], c] - p0[c]    # columns p_a − p_0
        det = np.linalg.det(edges)
        if abs(det) <= degenerate_volume:
            continue
        inv = np.linalg.inv(edges)
        inverse[t] = inv
        # λ = M (x − p0); ∇λ_a = row a of M, ∇λ_0 = −Σ rows; height_i = 1/|∇λ_i|
        g0 = -(inv[0] + inv[1] + inv[2])
        heights[t, 0] = 1.0 / math.sqrt(g0[0] ** 2 + g0[1] ** 2 + g0[2] ** 2)
        for a in range(3):
            heights[t, a + 1] = 1.0 / math.sqrt(inv[a, 0] ** 2 + inv[a, 1] ** 2 + inv[a, 2] ** 2)
        usable[t] = True
    return inverse, heights, usable


@njit(cache=True)
def _bin_tetrahedra(points, tets, usable, lower, bin_size, n_bins, inflate):
    """CSR (start, items) of the tetrahedra whose inflated bounding box meets each bin."""
    n_total = n_bins[0] * n_bins[1] * n_bins[2]
    counts = np.zeros(n_total + 1, dtype=np.int64)
    low = np.empty(3, dtype=np.int64)
    high = np.empty(3, dtype=np.int64)
    for sweep in range(2):
        if sweep == 1:
            for b in range(n_total):
                counts[b + 1] += counts[b]
            items = np.empty(counts[n_total], dtype=np.int64)
            fill = counts[:-1].copy()
        for t in range(tets.shape[0]):
            if not usable[t]:
                continue
            for c in range(3):
                lo = points[tets[t, 0], c]
                hi = lo
                for v in range(1, 4):
                    x = points[tets[t, v], c]
                    lo = min(lo, x)
                    hi = max(hi, x)
                low[c] = max(0, min(n_bins[c] - 1, int((lo - inflate - lower[c]) / bin_size[c])))
                high[c] = max(0, min(n_bins[c] - 1, int((hi + inflate - lower[c]) / bin_size[c])))
            for i in range(low[0], high[0] + 1):
                for j in range(low[1], high[1] + 1):
                    for k in range(low[2], high[2] + 1):
                        b = (i * n_bins[1] + j) * n_bins[2] + k
                        if sweep == 0:
                            counts[b + 1] += 1
                        else:
                            items[fill[b]] = t
                            fill[b] += 1
    return counts, items


@njit(cache=True)
def _closest_point_on_triangle(p, a, b, c, out):
    """The point of triangle abc nearest to p, by the Voronoi regions of its features
    (Ericson, Real-Time Collision Detection, 5.1.5), tested in his order: vertex a,
    vertex b, edge ab, vertex c, edge ac, edge bc, the face."""
    ab = b - a
    ac = c - a
    ap = p - a
    bp = p - b
    cp = p - c
    d1, d2 = ab @ ap, ac @ ap
    d3, d4 = ab @ bp, ac @ bp
    d5, d6 = ab @ cp, ac @ cp
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    if d1 <= 0.0 and d2 <= 0.0:
        out[:] = a
    elif d3 >= 0.0 and d4 <= d3:
        out[:] = b
    elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        out[:] = a + d1 / (d1 - d3) * ab
    elif d6 >= 0.0 and d5 <= d6:
        out[:] = c
    elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        out[:] = a + d2 / (d2 - d6) * ac
    elif va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        out[:] = b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b)
    else:
        scale = 1.0 / (va + vb + vc)
        out[:] = a + ab * (vb * scale) + ac * (vc * scale)


@njit(cache=True)
def _barycentric(x, points, tets, inverse, t, lam):
    p0 = points[tets[t, 0]]
    total = 0.0
    for a in range(3):
        lam[a + 1] = (inverse[t, a, 0] * (x[0] - p0[0]) + inverse[t, a, 1] * (x[1] - p0[1])
                      + inverse[t, a, 2] * (x[2] - p0[2]))
        total += lam[a + 1]
    lam[0] = 1.0 - total


_FACES = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]], dtype=np.int64)


@njit(cache=True)
def _interpolate(queries, points, values, tets, inverse, heights, start, items,
                 lower, bin_size, n_bins, accept, out, distance):
    """Barycentric interpolation at each query; ``distance`` gets how far outside it is.

    Inside a tetrahedron (barycentric weights ≥ −1e-12): distance 0.  Otherwise the
    exact distance to the nearest candidate tetrahedron, and, within ``accept``, the
    value at the nearest point of that tetrahedron.
    """
    lam = np.empty(4)
    best_lam = np.empty(4)
    b3 = np.empty(3, dtype=np.int64)
    near = np.empty(3)
    best_point = np.empty(3)
    faces = _FACES
    for q in range(queries.shape[0]):
        x = queries[q]
        for c in range(3):
            s = (x[c] - lower[c]) / bin_size[c]
            b3[c] = max(0, min(n_bins[c] - 1, int(math.floor(s))))
        best = np.inf
        best_tet = -1
        b = (b3[0] * n_bins[1] + b3[1]) * n_bins[2] + b3[2]
        for m in range(start[b], start[b + 1]):
            t = items[m]
            _barycentric(x, points, tets, inverse, t, lam)
            bound = 0.0                   # distance to the farthest violated face plane
            for v in range(4):
                if lam[v] < 0.0:
                    bound = max(bound, -lam[v] * heights[t, v])
            if lam.min() >= -1e-12:
                best = 0.0
                best_tet = t
                best_point[:] = x
                break
            if bound >= best:
                continue
            for f in range(4):
                _closest_point_on_triangle(x, points[tets[t, faces[f, 0]]], points[tets[t, faces[f, 1]]],
                                           points[tets[t, faces[f, 2]]], near)
                d = math.sqrt((x[0] - near[0]) ** 2 + (x[1] - near[1]) ** 2 + (x[2] - near[2]) ** 2)
                if d < best:
                    best = d
                    best_tet = t
                    best_point[:] = near
        distance[q] = best
        if best_tet >= 0 and best <= accept:
            _barycentric(best_point, points, tets, inverse, best_tet, best_lam)
            total = 0.0
            for v in range(4):
                best_lam[v] = max(best_lam[v], 0.0)
                total += best_lam[v]
            for c in range(values.shape[1]):
                acc = 0.0
                for v in range(4):
                    acc += best_lam[v] * values[tets[best_tet, v], c]
                out[q, c] = acc / total
        else:
            for c in range(values.shape[1]):
                out[q, c] = np.nan


# ------------------------------------------------------------------------ Python

def _tetrahedra_of(mesh) -> np.ndarray:
    tets = []
    for block in mesh.cells:
        kind = _QUADRATIC.get(block.type, block.type)
        if kind in _TETRAHEDRA:
            corners = np.asarray(block.data, dtype=np.int64)
            for tet in _TETRAHEDRA[kind]:
                tets.append(corners[:, tet])
    return np.concatenate(tets) if tets else np.zeros((0, 4), dtype=np.int64)


def _velocity_array(mesh, field: str | None, source: str) -> np.ndarray:
    vectors = {name: np.asarray(a) for name, a in mesh.point_data.items()
               if np.asarray(a).ndim == 2 and np.asarray(a).shape[1] == 3}
    if field is not None:
        if field in mesh.point_data and field in vectors:
            return vectors[field]
        if field in mesh.point_data:
            raise ValueError(f"{source}: point data {field!r} has shape {np.shape(mesh.point_data[field])}; "
                             f"a velocity needs 3 components per point")
        in_cells = field in getattr(mesh, "cell_data", {})
        hint = " (it is cell data: convert it to point data first, e.g. ParaView's Cell Data to " \
               "Point Data)" if in_cells else ""
        raise ValueError(f"{source}: no point data {field!r}{hint}; 3-component point data: "
                         f"{sorted(vectors) or 'none'}")
    for name in VELOCITY_NAMES:
        if name in vectors:
            return vectors[name]
    if len(vectors) == 1:
        return next(iter(vectors.values()))
    raise ValueError(f"{source}: cannot tell which point data is the velocity; give field=, one of "
                     f"{sorted(vectors) or 'none (no 3-component point data)'}")


@dataclass(frozen=True, eq=False)
class ImportedField:
    """A velocity known at data points, interpolated linearly in tetrahedra.

    points (M, 3), values (M, 3), tetrahedra (T, 4) indices into points.
    ``velocity(x)`` follows the flow-object interface of :mod:`fluid.analytic`.
    """

    points: np.ndarray
    values: np.ndarray
    tetrahedra: np.ndarray
    source: str = "imported data"
    outside_tolerance: float = 0.0

    def __post_init__(self):
        points = np.ascontiguousarray(self.points, dtype=np.float64)
        values = np.ascontiguousarray(self.values, dtype=np.float64)
        tets = np.ascontiguousarray(self.tetrahedra, dtype=np.int64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"{self.source}: points must be (M, 3); got {points.shape}")
        if values.shape != points.shape:
            raise ValueError(f"{self.source}: velocity must be (M, 3) like the points; got {values.shape}")
        if not np.all(np.isfinite(values)):
            raise ValueError(f"{self.source}: the velocity has non-finite values")
        if tets.ndim != 2 or tets.shape[1] != 4 or len(tets) == 0:
            raise ValueError(f"{self.source}: no volume cells to interpolate in")
        if not (self.outside_tolerance >= 0 and math.isfinite(self.outside_tolerance)):
            raise ValueError(f"outside_tolerance = {self.outside_tolerance!r} is invalid; "
                             f"allowed: a finite number >= 0 (metres)")
        for name, value in (("points", points), ("values", values), ("tetrahedra", tets)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        lower, upper = points.min(axis=0), points.max(axis=0)
        extent = float(np.max(upper - lower))
        inverse, heights, usable = _tetrahedron_geometry(points, tets, 1e-13 * extent**3)
        if not usable.any():
            raise ValueError(f"{self.source}: every cell is degenerate (zero volume)")
        n_bins = np.maximum(1, np.round((upper - lower) / extent
                                        * max(1.0, usable.sum() ** (1 / 3) / 2)).astype(np.int64))
        bin_size = np.where(upper > lower, (upper - lower) / n_bins, 1.0)
        accept = float(self.outside_tolerance) + ROUND_OFF * extent
        start, items = _bin_tetrahedra(points, tets, usable, lower, bin_size, n_bins, accept)
        object.__setattr__(self, "_accept", accept)
        object.__setattr__(self, "_index", (inverse, heights, start, items, lower, bin_size, n_bins))

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.points.min(axis=0), self.points.max(axis=0)

    def interpolate(self, x) -> tuple[np.ndarray, np.ndarray]:
        """(velocity, distance outside) at points x (..., 3); NaN velocity where outside."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape[-1:] != (3,):
            raise ValueError(f"points must have shape (..., 3); got {x.shape}")
        flat = np.ascontiguousarray(x.reshape(-1, 3))
        out = np.empty_like(flat)
        distance = np.empty(len(flat))
        inverse, heights, start, items, lower, bin_size, n_bins = self._index
        _interpolate(flat, self.points, self.values, self.tetrahedra, inverse, heights, start, items,
                     lower, bin_size, n_bins, self._accept, out, distance)
        return out.reshape(x.shape), distance.reshape(x.shape[:-1])

    def velocity(self, x) -> np.ndarray:
        """u_f at points x (..., 3); OutsideDataError if any is outside the data."""
        values, distance = self.interpolate(x)
        _raise_if_outside(distance, np.asarray(x, dtype=float), self, where="points")
        return values


def _raise_if_outside(distance, x, field: ImportedField, where: str, block: str | None = None):
    outside = distance > field._accept
    if not outside.any():
        return
    flat = distance.reshape(-1)
    worst = int(np.argmax(np.where(np.isfinite(flat), flat, np.inf)))
    index = np.unravel_index(worst, distance.shape)
    point = x.reshape(-1, 3)[worst]
    how_far = "not near any data cell" if not np.isfinite(flat[worst]) else f"{flat[worst]:.3e} m outside"
    lo, hi = field.bounds
    at = f"block {block!r} node {tuple(int(i) for i in index)}" if block else f"point {tuple(int(i) for i in index)}"
    raise OutsideDataError(
        f"{int(outside.sum())} of {outside.size} {where} lie outside the data of {field.source} "
        f"(outside_tolerance {field.outside_tolerance:g} m); the worst, {at} at "
        f"({point[0]:.6g}, {point[1]:.6g}, {point[2]:.6g}), is {how_far}; data bounds "
        f"[{lo[0]:.6g}, {hi[0]:.6g}] x [{lo[1]:.6g}, {hi[1]:.6g}] x [{lo[2]:.6g}, {hi[2]:.6g}]")


def read_velocity_field(path, field: str | None = None, *, outside_tolerance: float = 0.0) -> ImportedField:
    """Read a velocity field with meshio.

    ``field`` names the point-data array (default: the first of :data:`VELOCITY_NAMES`
    present, or the only 3-component point array).
    """
    import meshio  # I/O at the edge: only this function touches files

    source = repr(str(path))
    mesh = meshio.read(path)
    values = _velocity_array(mesh, field, source)
    tets = _tetrahedra_of(mesh)
    if len(tets) == 0:
        from scipy.spatial import Delaunay
        tets = Delaunay(mesh.points).simplices.astype(np.int64)
        source += " (point cloud, Delaunay)"
    return ImportedField(mesh.points[:, :3], values, tets, source=source,
                         outside_tolerance=float(outside_tolerance))


def import_velocity(path_or_field, grid, field: str | None = None, *,
                    outside_tolerance: float = 0.0) -> dict[str, np.ndarray]:
    """An imported velocity at every block's nodes: block name -> (ni, nj, nk, 3).

    ``path_or_field`` is a file path or an :class:`ImportedField` (which carries its own
    ``outside_tolerance``; the argument applies when reading a path).  Raises
    :class:`OutsideDataError` naming the block and node if the grid reaches outside.
    """
    if isinstance(path_or_field, ImportedField):
        data = path_or_field
    else:
        data = read_velocity_field(path_or_field, field, outside_tolerance=outside_tolerance)
    result = {}
    for block in grid.blocks:
        nodes = np.asarray(block.nodes, dtype=np.float64)
        values, distance = data.interpolate(nodes)
        _raise_if_outside(distance, nodes, data, where="grid nodes", block=block.name)
        result[block.name] = np.ascontiguousarray(values)
    return result
