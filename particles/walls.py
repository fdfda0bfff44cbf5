"""Walls: analytic primitives (plane, the inside of a finite cylinder with its end
disks) and triangles, each with a rigid wall velocity v₀ + Ω × (x − origin).

Every wall is a set of *elements* in one table (type code and parameters), so the
contact kernels run one loop over a sparse particle–element candidate list, built
with the neighbour list: only particles within r + skin of an element are looked at
in the steps between rebuilds.  Each candidate keeps its own tangential history, so
wall friction carries a bed (a rotating drum) as it should.

A moving wall is, by default, a surface velocity on a geometry that stays put: exact for
a surface of revolution turning about its own axis (the drum) and for a plane sliding in
its own plane.  Triangles may instead move themselves (``Triangles(moves=True)``: a
mixer blade, a translating plate, any rigid motion of a mesh): their rows of the
element table are placed at every step from their reference rows and the time,
x(t) = o + v t + R(Ω t)(x₀ − o) (:func:`place_moving_triangles`), never accumulated, so a
restart lands on the same bits.  The candidate lists then stay valid while a particle's
displacement since the last build plus the walls' (bounded by ``WallSet.moving_speed``
times the time since) stays within the skin (``particles.step.rebuild_limit2``).

Triangle meshes
---------------
*Candidate search.*  At each rebuild the triangles are binned into a uniform cell
grid (cell ≈ 2 r_max + skin) spanning their bounding boxes grown by r_max + skin: a
triangle goes into every cell its grown box overlaps and that is near enough its
plane.  A particle then tests only the triangles of its own cell (a particle outside
the grid is out of reach of every triangle); the analytic elements, few, are tested
for every particle.  The candidate set is exactly the brute-force one
(``build_wall_list_brute_force``), each particle's elements in increasing index.

*Edges and vertices.*  A triangle's contact is classed by where its closest point
lies: the interior (a *face* contact), an edge or a vertex.  On a mesh, a sphere in
contact with one triangle is usually also within reach of its neighbours: triangles
sharing the edge or vertex beneath it report the same point, the neighbours of the
triangle in face contact report points on their edges a little further away (within
the contact patch), and in the shallow valley between two facets of a curved wall (a
drum) the sphere overlaps both facets.  Of one particle's triangle contacts
(overlap > 0):

1. an edge or vertex contact is dropped when its contact point lies on (within
   ``SAME_POINT_FRACTION`` × r of) a triangle with which the particle is in face
   contact: the edge or vertex belongs to, or lies on, that face;
2. then a contact is dropped when the particle has a deeper contact (smaller gap;
   the lower element index among equal gaps) whose normal is within
   ``FOLD_ANGLE_DEGREES`` of its own: both are the same flat or gently folded
   surface, which touches a sphere once, at its deepest point.  The same point
   reached through several triangles (a shared edge or vertex) has the same normal,
   so it counts once too.

So a sphere on a flat mesh gets exactly one contact, the same as on the plane,
whatever the triangle, edge or vertex beneath it; a contact across a convex edge
(the closest feature of the whole mesh) is counted once; and across a shallow
concave fold the force stays continuous in magnitude (its direction turns by the
fold angle where the deeper facet changes).  Contacts from clearly different
directions are kept: the faces of a corner (folded by more than
``FOLD_ANGLE_DEGREES``, such as the drum's end corner), a step edge beside a face.
The rules are geometric, not topological (no adjacency is needed).  A dropped entry
counts as not touching: its tangential history is cleared, and a contact that moves
from one triangle to its neighbour starts a new spring (a loss of at most one spring
length, μ f_n / k_t).  Both rules compare every pair of the particle's own
candidates with a strict order, so the outcome does not depend on the particle
memory order or on the order of the candidates.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .bundles import FORCE, TORQUE, WallList
from .contact import (
    BLOCK,
    add_fixed,
    contact_law,
    quantised,
    record_contact,
    relax_spring,
    rolling_torque,
    tangential_torque,
)
from .neighbours import touching_entries

PLANE, CYLINDER, DISK, TRIANGLE = 0, 1, 2, 3
ELEMENT_NAMES = {PLANE: "plane", CYLINDER: "cylinder", DISK: "disk", TRIANGLE: "triangle"}
#: parameters per element: [0:3] v₀, [3:6] Ω, [6:9] origin of the rotation, [9:] geometry
N_PARAMS = 18


def _vec(x, name):
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers; got {x!r}")
    return a


def _unit(x, name):
    a = _vec(x, name)
    norm = np.linalg.norm(a)
    if norm == 0.0:
        raise ValueError(f"{name} must be a non-zero vector; got {x!r}")
    return a / norm


@dataclass(frozen=True)
class Plane:
    """Infinite plane through ``point`` with unit ``normal`` pointing into the domain."""

    point: tuple
    normal: tuple
    velocity: tuple = (0.0, 0.0, 0.0)
    name: str = "plane"

    def elements(self):
        row = np.zeros(N_PARAMS)
        row[0:3] = _vec(self.velocity, "plane velocity")
        row[9:12] = _vec(self.point, "plane point")
        row[12:15] = _unit(self.normal, "plane normal")
        return [PLANE], [row]

    def fastest_speed(self) -> float:
        """The speed of the plane's surface [m/s] (it slides in its own plane)."""
        return float(np.linalg.norm(_vec(self.velocity, "plane velocity")))


@dataclass(frozen=True)
class Drum:
    """The inside of a closed finite cylinder: side wall and two end disks.

    Axis through ``centre`` along ``axis``; ``diameter`` D, ``length`` L; the whole
    drum turns at ``angular_velocity`` [rad/s] about its axis (right-handed).
    """

    diameter: float
    length: float
    centre: tuple = (0.0, 0.0, 0.0)
    axis: tuple = (1.0, 0.0, 0.0)
    angular_velocity: float = 0.0
    name: str = "drum"

    def __post_init__(self):
        for key in ("diameter", "length"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"drum {key} = {v!r} is invalid; allowed: a finite number > 0 (metres)")
        if not (isinstance(self.angular_velocity, (int, float)) and math.isfinite(self.angular_velocity)):
            raise ValueError(f"drum angular_velocity = {self.angular_velocity!r} is invalid; "
                             "allowed: a finite number (rad/s)")

    def elements(self):
        c = _vec(self.centre, "drum centre")
        a = _unit(self.axis, "drum axis")
        motion = np.zeros(9)
        motion[3:6] = self.angular_velocity * a
        motion[6:9] = c
        side = np.zeros(N_PARAMS)
        side[:9] = motion
        side[9:12] = c
        side[12:15] = a
        side[15] = 0.5 * self.diameter
        side[16] = 0.5 * self.length
        rows = [side]
        for sign in (-1.0, 1.0):
            disk = np.zeros(N_PARAMS)
            disk[:9] = motion
            disk[9:12] = c + sign * 0.5 * self.length * a
            disk[12:15] = -sign * a          # into the drum
            disk[15] = 0.5 * self.diameter
            rows.append(disk)
        return [CYLINDER, DISK, DISK], rows

    def fastest_speed(self) -> float:
        """The speed of the drum's rim [m/s]."""
        return abs(self.angular_velocity) * 0.5 * self.diameter

    def contains(self, position: np.ndarray, radius: np.ndarray) -> np.ndarray:
        """True where a sphere lies wholly inside the drum."""
        c = _vec(self.centre, "drum centre")
        a = _unit(self.axis, "drum axis")
        rel = np.asarray(position) - c
        s = rel @ a
        rho = np.linalg.norm(rel - s[:, None] * a, axis=1)
        return (rho + radius <= 0.5 * self.diameter) & (np.abs(s) + radius <= 0.5 * self.length)


@dataclass(frozen=True)
class Triangles:
    """A triangle mesh wall: ``vertices`` (T, 3, 3); normals (v1−v0)×(v2−v0) point into
    the domain; rigid motion per triangle (``velocity`` v, ``angular_velocity`` Ω,
    ``origin`` o, each (3,) or (T, 3), default at rest).

    With ``moves`` false the triangles stay where they are and only the wall velocity
    at a contact point is v + Ω × (x − o) (a surface of revolution turning about its
    own axis, a belt); with ``moves`` true the triangles themselves move rigidly,
    x(t) = o + v t + R(Ω t)(x₀ − o) (a mixer blade, a translating plate)."""

    vertices: np.ndarray
    velocity: np.ndarray | None = None
    angular_velocity: np.ndarray | None = None
    origin: np.ndarray | None = None
    name: str = "triangles"
    moves: bool = False

    def elements(self):
        v = np.asarray(self.vertices, dtype=np.float64)
        if v.ndim != 3 or v.shape[1:] != (3, 3):
            raise ValueError(f"triangle vertices must have shape (T, 3, 3); got {v.shape}")
        T = len(v)
        rows = np.zeros((T, N_PARAMS))
        for k, arr in enumerate((self.velocity, self.angular_velocity, self.origin)):
            if arr is not None:
                rows[:, 3 * k:3 * k + 3] = np.broadcast_to(np.asarray(arr, float), (T, 3))
        rows[:, 9:18] = v.reshape(T, 9)
        return [TRIANGLE] * T, list(rows)

    def fastest_speed(self) -> float:
        """The largest speed of any point of the mesh [m/s], at any time: |v| + |Ω × (x − o)|
        at its vertices (a rotation keeps each point's distance from its axis)."""
        _, rows = self.elements()
        return _speed_bound(np.array(rows).reshape(-1, N_PARAMS))


def _speed_bound(rows: np.ndarray) -> float:
    """The largest |v| + |Ω × (x − o)| over the vertices of triangle rows (T, N_PARAMS)."""
    if not len(rows):
        return 0.0
    arm = rows[:, 9:18].reshape(-1, 3, 3) - rows[:, None, 6:9]
    spin = np.linalg.norm(np.cross(rows[:, None, 3:6], arm), axis=2).max(axis=1)
    return float((np.linalg.norm(rows[:, 0:3], axis=1) + spin).max())


@dataclass
class WallSet:
    """All walls of a simulation as one element table."""

    walls: list = field(default_factory=list)

    def __post_init__(self):
        types, rows, owner, moving = [], [], [], []
        for w_index, wall in enumerate(self.walls):
            t, r = wall.elements()
            if getattr(wall, "moves", False):
                moving += range(len(types), len(types) + len(t))
            types += t
            rows += r
            owner += [w_index] * len(t)
        self.element_type = np.array(types, dtype=np.int64)
        self.element_params = np.ascontiguousarray(np.array(rows, dtype=np.float64).reshape(-1, N_PARAMS))
        self.element_wall = np.array(owner, dtype=np.int64)
        #: the elements that move (``Triangles(moves=True)``), their rows at t = 0, and
        #: the largest speed of any of their points [m/s] (0 without)
        self.moving = np.array(moving, dtype=np.int64)
        self.reference = np.ascontiguousarray(self.element_params[self.moving])
        self.moving_speed = _speed_bound(self.reference)

    def place(self, time: float) -> None:
        """The moving elements' rows of ``element_params`` at ``time`` (in place)."""
        if len(self.moving):
            place_moving_triangles(self.element_params, self.moving, self.reference, time)

    @property
    def n_elements(self) -> int:
        return len(self.element_type)

    def _reach(self) -> tuple[np.ndarray, np.ndarray]:
        """(a point of each element, how far the element reaches from it)."""
        p = self.element_params
        points = p[:, 9:12].copy()
        reach = np.zeros(len(p))
        cylinder = self.element_type == CYLINDER
        reach[cylinder] = np.hypot(p[cylinder, 15], p[cylinder, 16])
        reach[self.element_type == DISK] = p[self.element_type == DISK, 15]
        triangle = self.element_type == TRIANGLE
        corners = p[triangle, 9:18].reshape(-1, 3, 3)
        points[triangle] = corners.mean(axis=1)
        reach[triangle] = np.linalg.norm(corners - points[triangle, None], axis=2).max(axis=1, initial=0.0)
        return points, reach

    @property
    def lower(self) -> np.ndarray:
        """Lower corner of the finite elements' bounding box (+inf without any)."""
        points, reach = self._reach()
        finite = self.element_type != PLANE
        return (points[finite] - reach[finite, None]).min(axis=0, initial=np.inf)

    @property
    def upper(self) -> np.ndarray:
        points, reach = self._reach()
        finite = self.element_type != PLANE
        return (points[finite] + reach[finite, None]).max(axis=0, initial=-np.inf)

    def fastest_speed(self) -> float:
        """The fastest point of any of the walls [m/s]."""
        return max((wall.fastest_speed() for wall in self.walls), default=0.0)


@njit(cache=True)
def place_moving_triangles(P, moving, reference, t):
    """Rows ``moving`` of the element table P at time t from their ``reference`` rows
    (v, Ω, o, x₀): origin o + v t, vertices o + v t + R(Ω t)(x₀ − o) (Rodrigues), v and Ω
    as they are.  A function of t alone, so that any step lands on the same bits."""
    wx_last, wy_last, wz_last = np.nan, np.nan, np.nan
    kx = ky = kz = c = s = 0.0
    for m in range(moving.shape[0]):
        e = moving[m]
        wx, wy, wz = reference[m, 3], reference[m, 4], reference[m, 5]
        if wx != wx_last or wy != wy_last or wz != wz_last:     # (one rotation for a whole mesh)
            wx_last, wy_last, wz_last = wx, wy, wz
            w = math.sqrt(wx * wx + wy * wy + wz * wz)
            kx = ky = kz = 0.0
            c, s = 1.0, 0.0
            if w > 0.0:
                kx, ky, kz = wx / w, wy / w, wz / w
                c, s = math.cos(w * t), math.sin(w * t)
        for q in range(N_PARAMS):
            P[e, q] = reference[m, q]
        ox = reference[m, 6] + reference[m, 0] * t
        oy = reference[m, 7] + reference[m, 1] * t
        oz = reference[m, 8] + reference[m, 2] * t
        P[e, 6], P[e, 7], P[e, 8] = ox, oy, oz
        for j in range(9, 18, 3):
            ux = reference[m, j] - reference[m, 6]
            uy = reference[m, j + 1] - reference[m, 7]
            uz = reference[m, j + 2] - reference[m, 8]
            along = (kx * ux + ky * uy + kz * uz) * (1.0 - c)
            P[e, j] = ox + ux * c + (ky * uz - kz * uy) * s + kx * along
            P[e, j + 1] = oy + uy * c + (kz * ux - kx * uz) * s + ky * along
            P[e, j + 2] = oz + uz * c + (kx * uy - ky * ux) * s + kz * along


#: where the closest point of a triangle lies: its interior, an edge, a vertex
FACE_REGION, EDGE_REGION, VERTEX_REGION = 0, 1, 2
#: a contact point lies on a triangle when it is closer to it than this fraction of
#: the particle radius
SAME_POINT_FRACTION = 1e-6
#: triangle bounding boxes are grown by (r_max + skin)(1 + BIN_MARGIN): rounding in the
#: box and cell arithmetic can then only add candidates to test, never lose one
BIN_MARGIN = 1e-6
#: mesh contacts of one particle whose normals differ by less than this are one
#: surface (a drum of 24 facets around or more folds by 15° or less); contacts
#: further apart in direction (the drum's 90° end corner) are separate contacts
FOLD_ANGLE_DEGREES = 20.0


# the geometry is inlined in numba's IR where it is used: as calls, returning their
# tuples through memory, they cost the wall kernel a quarter of its time
@njit(cache=True, inline="always")
def _closest_on_triangle(px, py, pz, P, e):
    """Closest point of triangle P[e, 9:18] to (px, py, pz) and where it lies
    (``FACE_REGION``, ``EDGE_REGION``, ``VERTEX_REGION``), by Ericson's region tests."""
    ax, ay, az = P[e, 9], P[e, 10], P[e, 11]
    bx, by, bz = P[e, 12], P[e, 13], P[e, 14]
    cx, cy, cz = P[e, 15], P[e, 16], P[e, 17]
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az, VERTEX_REGION
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz, VERTEX_REGION
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz, EDGE_REGION
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz, VERTEX_REGION
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz, EDGE_REGION
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz), EDGE_REGION
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w, FACE_REGION


@njit(cache=True, inline="always")
def _triangle_gap(P, e, x, y, z):
    """``element_gap`` of a triangle, plus the region of its closest point.  One-sided:
    a point behind the triangle (against its normal) is out of reach."""
    cx, cy, cz, region = _closest_on_triangle(x, y, z, P, e)
    dx, dy, dz = cx - x, cy - y, cz - z
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    e1x, e1y, e1z = P[e, 12] - P[e, 9], P[e, 13] - P[e, 10], P[e, 14] - P[e, 11]
    e2x, e2y, e2z = P[e, 15] - P[e, 9], P[e, 16] - P[e, 10], P[e, 17] - P[e, 11]
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    if (x - P[e, 9]) * nx + (y - P[e, 10]) * ny + (z - P[e, 11]) * nz < 0.0 or dist == 0.0:
        return 1e300, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, FACE_REGION
    return dist, dx / dist, dy / dist, dz / dist, cx, cy, cz, region


@njit(cache=True, inline="always")
def _plane_distance(P, e, x, y, z):
    """The signed distance of a point from the plane of a plane or disk element (along
    its normal, into the wall's free side)."""
    return (x - P[e, 9]) * P[e, 12] + (y - P[e, 10]) * P[e, 13] + (z - P[e, 11]) * P[e, 14]


@njit(cache=True, inline="always")
def element_gap(etype, P, e, x, y, z):
    """(signed gap between the element and a point, unit normal from the point to the
    element, contact point).  The sphere touches when gap < radius."""
    if etype == PLANE:
        nx, ny, nz = P[e, 12], P[e, 13], P[e, 14]
        dist = _plane_distance(P, e, x, y, z)
        return dist, -nx, -ny, -nz, x - dist * nx, y - dist * ny, z - dist * nz
    if etype == CYLINDER:
        ax, ay, az = P[e, 12], P[e, 13], P[e, 14]
        rx, ry, rz = x - P[e, 9], y - P[e, 10], z - P[e, 11]
        s = rx * ax + ry * ay + rz * az
        if abs(s) > P[e, 16]:
            return 1e300, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        qx, qy, qz = rx - s * ax, ry - s * ay, rz - s * az
        rho = math.sqrt(qx * qx + qy * qy + qz * qz)
        if rho == 0.0:
            return 1e300, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        ux, uy, uz = qx / rho, qy / rho, qz / rho
        R = P[e, 15]
        return (R - rho, ux, uy, uz,
                P[e, 9] + s * ax + R * ux, P[e, 10] + s * ay + R * uy, P[e, 11] + s * az + R * uz)
    if etype == DISK:
        nx, ny, nz = P[e, 12], P[e, 13], P[e, 14]
        dist = _plane_distance(P, e, x, y, z)
        cx, cy, cz = x - dist * nx, y - dist * ny, z - dist * nz
        ex, ey, ez = cx - P[e, 9], cy - P[e, 10], cz - P[e, 11]
        if ex * ex + ey * ey + ez * ez > P[e, 15] * P[e, 15]:
            return 1e300, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        return dist, -nx, -ny, -nz, cx, cy, cz
    gap, nx, ny, nz, cx, cy, cz, _ = _triangle_gap(P, e, x, y, z)
    return gap, nx, ny, nz, cx, cy, cz


#: relative margin of :func:`clearly_apart`: far above the rounding of its tests, so it
#: never turns away a candidate the exact geometry would find touching
APART_MARGIN = 1e-9


@njit(cache=True, inline="always")
def clearly_apart(etype, P, e, x, y, z, r):
    """True when a sphere of radius r at (x, y, z) cannot touch the element, by a test
    cheaper than ``element_gap`` (no square root, no division): most wall candidates
    are within the skin, not in contact, and their geometry is never used.  Planes and
    disks are left to the exact test (it is as cheap)."""
    if etype == CYLINDER:
        # R − ρ ≥ r, with ρ² from the axis; the axial test is element_gap's own
        rx, ry, rz = x - P[e, 9], y - P[e, 10], z - P[e, 11]
        ax, ay, az = P[e, 12], P[e, 13], P[e, 14]
        s = rx * ax + ry * ay + rz * az
        if abs(s) > P[e, 16]:
            return True
        qx, qy, qz = rx - s * ax, ry - s * ay, rz - s * az
        inner = P[e, 15] - r
        return inner > 0.0 and qx * qx + qy * qy + qz * qz < inner * inner * (1.0 - APART_MARGIN)
    if etype == TRIANGLE:
        # behind the triangle (element_gap's own one-sided test), or farther from its
        # plane than r
        e1x, e1y, e1z = P[e, 12] - P[e, 9], P[e, 13] - P[e, 10], P[e, 14] - P[e, 11]
        e2x, e2y, e2z = P[e, 15] - P[e, 9], P[e, 16] - P[e, 10], P[e, 17] - P[e, 11]
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        side = (x - P[e, 9]) * nx + (y - P[e, 10]) * ny + (z - P[e, 11]) * nz
        return side < 0.0 or side * side > r * r * (nx * nx + ny * ny + nz * nz) * (1.0 + APART_MARGIN)
    return False


# -- candidate lists -------------------------------------------------------------------

@njit(cache=True)
def candidate_gap(etype, P, e, x, y, z):
    """The gap the candidate lists test: ``element_gap``'s, except that a triangle counts
    from both sides (the distance to it).  A point behind a triangle's plane touches
    nothing, but a move or a turn of the wall by less than the skin can bring it in
    front, within reach; the distance changes by at most the displacement, so a list
    of all within r + skin stays complete while the rebuild rule holds."""
    if etype == TRIANGLE:
        cx, cy, cz, _ = _closest_on_triangle(x, y, z, P, e)
        return math.sqrt((cx - x) ** 2 + (cy - y) ** 2 + (cz - z) ** 2)
    return element_gap(etype, P, e, x, y, z)[0]


@njit(cache=True)
def build_wall_list_brute_force(position, radius, element_type, element_params, skin, capacity):
    """``build_wall_list`` by testing every element for every particle (O(N·E)): the
    reference the binned search is checked against."""
    n = position.shape[0]
    n_el = element_type.shape[0]
    row_start = np.empty(n + 1, np.int64)
    element = np.empty(capacity, np.int64)
    pos = 0
    for i in range(n):
        row_start[i] = pos
        for e in range(n_el):
            if candidate_gap(element_type[e], element_params, e, position[i, 0], position[i, 1], position[i, 2]) \
                    < radius[i] + skin:
                if pos < capacity:
                    element[pos] = e
                pos += 1     # counted beyond the capacity too: the lists are then incomplete
    row_start[n] = pos
    return row_start, element, pos > capacity


@njit(cache=True)
def _cell_range(lo, hi, origin, h, dims):
    """Cells [first, last] (clamped to the grid) overlapped by the interval [lo, hi]."""
    first = int(math.floor((lo - origin) / h))
    last = int(math.floor((hi - origin) / h))
    return max(first, 0), min(last, dims - 1)


@njit(cache=True)
def bin_triangles(element_params, triangles, reach, cell_size, max_cells):
    """Uniform cell grid over the triangles ``triangles`` (element indices, increasing).

    Each triangle goes into every cell that its bounding box grown by ``reach`` overlaps
    and that lies within ``reach`` (plus the cell's half-diagonal) of its plane, so a
    point within ``reach`` of a triangle finds that triangle in its own cell.  The grid
    spans the grown boxes; ``cell_size`` is enlarged if it would need more than
    ``max_cells`` cells.  Returns (lower corner (3,), cell size, dims (3,), CSR
    cell_start (C+1,), cell_members: positions in ``triangles``, increasing in each
    cell, and the grown boxes (T, 6): lower then upper corner).
    """
    P = element_params
    T = triangles.shape[0]
    box = np.empty((T, 6))
    lower = np.full(3, np.inf)
    upper = np.full(3, -np.inf)
    for t in range(T):
        e = triangles[t]
        for d in range(3):
            a, b, c = P[e, 9 + d], P[e, 12 + d], P[e, 15 + d]
            box[t, d] = min(a, b, c) - reach
            box[t, 3 + d] = max(a, b, c) + reach
            lower[d] = min(lower[d], box[t, d])
            upper[d] = max(upper[d], box[t, 3 + d])
    dims = np.ones(3, np.int64)
    h = cell_size
    while True:
        total = 1
        for d in range(3):
            dims[d] = int((upper[d] - lower[d]) / h) + 1 if T else 1
            total *= dims[d]
        if total <= max_cells:
            break
        h *= 1.25
    slab = (reach + 0.5 * math.sqrt(3.0) * h) * (1.0 + BIN_MARGIN)
    count = np.zeros(total + 1, np.int64)
    cell_start = np.zeros(total + 1, np.int64)
    for sweep in range(2):            # 0: count per cell, 1: fill
        if sweep == 1:
            for c in range(total):
                cell_start[c + 1] = cell_start[c] + count[c]
            cell_members = np.empty(cell_start[total], np.int64)
            count[:] = 0
        else:
            cell_members = np.empty(0, np.int64)
        for t in range(T):
            e = triangles[t]
            e1x, e1y, e1z = P[e, 12] - P[e, 9], P[e, 13] - P[e, 10], P[e, 14] - P[e, 11]
            e2x, e2y, e2z = P[e, 15] - P[e, 9], P[e, 16] - P[e, 10], P[e, 17] - P[e, 11]
            nx = e1y * e2z - e1z * e2y
            ny = e1z * e2x - e1x * e2z
            nz = e1x * e2y - e1y * e2x
            norm = math.sqrt(nx * nx + ny * ny + nz * nz)
            if norm > 0.0:
                nx, ny, nz = nx / norm, ny / norm, nz / norm
            i0, i1 = _cell_range(box[t, 0], box[t, 3], lower[0], h, dims[0])
            j0, j1 = _cell_range(box[t, 1], box[t, 4], lower[1], h, dims[1])
            k0, k1 = _cell_range(box[t, 2], box[t, 5], lower[2], h, dims[2])
            for ci in range(i0, i1 + 1):
                for cj in range(j0, j1 + 1):
                    for ck in range(k0, k1 + 1):
                        if norm > 0.0:
                            dx = lower[0] + (ci + 0.5) * h - P[e, 9]
                            dy = lower[1] + (cj + 0.5) * h - P[e, 10]
                            dz = lower[2] + (ck + 0.5) * h - P[e, 11]
                            if abs(nx * dx + ny * dy + nz * dz) > slab:
                                continue
                        c = (ci * dims[1] + cj) * dims[2] + ck
                        if sweep == 1:
                            cell_members[cell_start[c] + count[c]] = t
                        count[c] += 1
    return lower, h, dims, cell_start, cell_members, box


@njit(cache=True)
def build_wall_list(position, radius, element_type, element_params, skin, capacity):
    """Candidate (particle, element) pairs within r + skin, in particle-major CSR, each
    particle's elements in increasing index.  Returns (row_start, element, overflow);
    on overflow the lists are incomplete and the caller retries with more capacity.

    Analytic elements (few) are tested for every particle; triangles are binned into a
    uniform cell grid (:func:`bin_triangles`, cell ≈ 2 r_max + skin) and a particle
    tests only those listed in its own cell.  The set is exactly the brute-force one.
    """
    n = position.shape[0]
    n_el = element_type.shape[0]
    n_tri = 0
    for e in range(n_el):
        if element_type[e] == TRIANGLE:
            n_tri += 1
    analytic = np.empty(n_el - n_tri, np.int64)
    triangles = np.empty(n_tri, np.int64)
    a = 0
    t = 0
    for e in range(n_el):
        if element_type[e] == TRIANGLE:
            triangles[t] = e
            t += 1
        else:
            analytic[a] = e
            a += 1
    r_max = 0.0
    for i in range(n):
        r_max = max(r_max, radius[i])
    reach = (r_max + skin) * (1.0 + BIN_MARGIN)
    lower, h, dims, cell_start, cell_members, box = bin_triangles(
        element_params, triangles, reach, 2.0 * r_max + skin, max(4096, 8 * (n + n_tri)))
    n_an = analytic.shape[0]
    row_start = np.empty(n + 1, np.int64)
    element = np.empty(capacity, np.int64)
    pos = 0
    for i in range(n):
        row_start[i] = pos
        x, y, z = position[i, 0], position[i, 1], position[i, 2]
        first = 0
        last = 0
        if n_tri:
            fx = (x - lower[0]) / h
            fy = (y - lower[1]) / h
            fz = (z - lower[2]) / h
            if 0.0 <= fx < dims[0] and 0.0 <= fy < dims[1] and 0.0 <= fz < dims[2]:
                c = (int(fx) * dims[1] + int(fy)) * dims[2] + int(fz)
                first = cell_start[c]
                last = cell_start[c + 1]
        reach_i = radius[i] + skin
        ia = 0
        while ia < n_an or first < last:   # merge the two increasing index lists
            if first >= last or (ia < n_an and analytic[ia] < triangles[cell_members[first]]):
                e = analytic[ia]
                ia += 1
            else:
                t = cell_members[first]
                first += 1
                e = triangles[t]
                if not (box[t, 0] <= x <= box[t, 3] and box[t, 1] <= y <= box[t, 4]
                        and box[t, 2] <= z <= box[t, 5]):
                    continue             # out of the grown box: out of reach
            if candidate_gap(element_type[e], element_params, e, x, y, z) < reach_i:
                if pos >= capacity:
                    row_start[i + 1:] = pos
                    return row_start, element, True
                element[pos] = e
                pos += 1
    row_start[n] = pos
    return row_start, element, False


def deepest_wall_overlaps(position, radius, element_type, element_params):
    """(overlap, element) per particle: how far it reaches into its most overlapped
    wall element (r − gap; 0 and −1 where it touches none).  For start-up checks."""
    n = len(position)
    capacity = max(64, 4 * n)
    while True:
        row_start, element, overflow = build_wall_list(np.ascontiguousarray(position, dtype=np.float64),
                                                       np.ascontiguousarray(radius, dtype=np.float64),
                                                       element_type, element_params, 0.0, capacity)
        if not overflow:
            break
        capacity *= 2
    return _deepest_overlaps(position, radius, element_type, element_params, row_start, element)


@njit(cache=True)
def _deepest_overlaps(position, radius, element_type, element_params, row_start, element):
    n = position.shape[0]
    overlap = np.zeros(n)
    deepest = np.full(n, -1, np.int64)
    for i in range(n):
        for k in range(row_start[i], row_start[i + 1]):
            e = element[k]
            gap = element_gap(element_type[e], element_params, e, position[i, 0], position[i, 1], position[i, 2])[0]
            if radius[i] - gap > overlap[i]:
                overlap[i] = radius[i] - gap
                deepest[i] = e
    return overlap, deepest


# -- forces ----------------------------------------------------------------------------

@njit(cache=True)
def _drop_duplicate_mesh_contacts(P, element_type, elements, m, geometry, region, accept, drop, tol2,
                                  cos_fold):
    """Clear ``accept`` for the mesh contacts of one particle that repeat another (the
    rules in the module docstring).  ``elements[j]``, ``geometry[j]``: element and gap,
    normal, contact point of candidate j (in increasing element order); ``drop``:
    scratch of at least ``m`` flags.  ``tol2``: squared distance within which a point
    lies on a triangle; ``cos_fold``: cos(FOLD_ANGLE_DEGREES)."""
    # (1) an edge/vertex contact whose point lies on a triangle in face contact
    for j in range(m):
        drop[j] = False
        if not accept[j] or region[j] == FACE_REGION or element_type[elements[j]] != TRIANGLE:
            continue
        px, py, pz = geometry[j, 4], geometry[j, 5], geometry[j, 6]
        for q in range(m):
            if q == j or not accept[q] or region[q] != FACE_REGION:
                continue
            eq = elements[q]
            if element_type[eq] != TRIANGLE:
                continue
            cx, cy, cz, _ = _closest_on_triangle(px, py, pz, P, eq)
            if (cx - px) ** 2 + (cy - py) ** 2 + (cz - pz) ** 2 <= tol2:
                drop[j] = True
                break
    for j in range(m):
        if drop[j]:
            accept[j] = False
            drop[j] = False
    # (2) a contact with a deeper contact nearly along its own normal (all pairs are
    # compared, so the outcome does not depend on the order)
    for j in range(m):
        if not accept[j] or element_type[elements[j]] != TRIANGLE:
            continue
        for q in range(m):
            if q == j or not accept[q] or element_type[elements[q]] != TRIANGLE:
                continue
            cos_nq = (geometry[j, 1] * geometry[q, 1] + geometry[j, 2] * geometry[q, 2]
                      + geometry[j, 3] * geometry[q, 3])
            deeper = geometry[q, 0] < geometry[j, 0] or (geometry[q, 0] == geometry[j, 0] and q < j)
            if cos_nq >= cos_fold and deeper:
                drop[j] = True
                break
    for j in range(m):
        if drop[j]:
            accept[j] = False


def new_wall_list(row_start: np.ndarray, element: np.ndarray, walls: WallSet) -> WallList:
    """The wall candidates (``build_wall_list``'s CSR rows) of ``walls`` as the kernels'
    bundle, no contact touching."""
    w = len(element)
    particle = np.repeat(np.arange(len(row_start) - 1, dtype=np.uint32), np.diff(row_start))
    return WallList(row_start, element, particle, np.empty(w, np.int64), np.zeros((w, 3)), np.zeros(w, np.uint8),
                    walls.element_type, walls.element_params, walls.moving, walls.reference,
                    int(np.diff(row_start).max(initial=0)))


@njit(cache=True)
def _wall_scratch(longest):
    """Room for one particle's candidates (at most ``longest``): entry, element, geometry
    (gap, normal, contact point), region, accepted and dropped flags."""
    return (np.empty(longest, np.int64), np.empty(longest, np.int64), np.empty((longest, 7)),
            np.empty(longest, np.int64), np.empty(longest, np.bool_), np.empty(longest, np.bool_))


@njit(cache=True)
def wall_velocity(P, e, c):
    """The wall's velocity at point c: v₀ + Ω × (c − origin)."""
    ox, oy, oz = c[0] - P[e, 6], c[1] - P[e, 7], c[2] - P[e, 8]
    return (P[e, 0] + P[e, 4] * oz - P[e, 5] * oy, P[e, 1] + P[e, 5] * ox - P[e, 3] * oz,
            P[e, 2] + P[e, 3] * oy - P[e, 4] * ox)


@njit(cache=True, inline="always")
def wall_contact_velocity(n, lever, v, w, wall_v):
    """v + (ℓ ω) × n − v_wall: the velocity of the particle's contact point relative to
    the wall's."""
    nx, ny, nz = n
    wx = lever * w[0]
    wy = lever * w[1]
    wz = lever * w[2]
    return (v[0] + (wy * nz - wz * ny) - wall_v[0], v[1] + (wz * nx - wx * nz) - wall_v[1],
            v[2] + (wx * ny - wy * nx) - wall_v[2])


# a block of wall contacts (``contact.BLOCK`` lanes a field, as the pair kernel's): in,
# the unit normal from the particle to the wall, the overlap, the radius, the
# particle's velocity and spin, the wall's velocity at the contact point, the spring and
# the law's coefficients and code; out, f_n, the force and the quantised force and
# torque.  The spring is updated in place.
(_NX, _NY, _NZ, _OVERLAP, _R, _VX, _VY, _VZ, _WX, _WY, _WZ, _UX, _UY, _UZ, _SX, _SY, _SZ, _KN, _KT, _CN, _CT,
 _MU, _LAW, _FN, _FX, _FY, _FZ, _QFX, _QFY, _QFZ, _QTX, _QTY, _QTZ) = range(0, 33 * BLOCK, BLOCK)
WALL_BLOCK_FIELDS = 33


@njit(cache=True, inline="always")
def _gather_wall_contact(bodies, walls, table, i, k, e, geometry, j, r, block, lanes, c):
    """Candidate j of particle i (list entry k, element e) into lane c."""
    s = bodies.species[i]
    gap = geometry[j, 0]
    lanes[3 * c], lanes[3 * c + 1], lanes[3 * c + 2] = k, i, e
    block[_NX + c], block[_NY + c], block[_NZ + c] = geometry[j, 1], geometry[j, 2], geometry[j, 3]
    block[_OVERLAP + c] = r - gap
    block[_R + c] = r
    for d in range(3):
        block[_VX + d * BLOCK + c] = bodies.velocity[i, d]
        block[_WX + d * BLOCK + c] = bodies.angular_velocity[i, d]
        block[_SX + d * BLOCK + c] = walls.history[k, d]
    point = (geometry[j, 4], geometry[j, 5], geometry[j, 6])
    block[_UX + c], block[_UY + c], block[_UZ + c] = wall_velocity(walls.element_params, e, point)
    block[_KN + c], block[_KT + c], block[_CN + c] = table.kn[s], table.kt[s], table.cn[s]
    block[_CT + c], block[_MU + c], block[_LAW + c] = table.ct[s], table.mu[s], table.law[s]


# error_model="numpy": see contact._block_laws
@njit(cache=True, error_model="numpy")
def _wall_block_laws(block, kind, dt, update, inv_force_quantum, inv_torque_quantum):
    """Relative velocity, law and quantised sums of every lane of a block of wall
    contacts (lanes past the block's contacts compute on stale data, and are not read)."""
    for c in range(BLOCK):
        n = (block[_NX + c], block[_NY + c], block[_NZ + c])
        overlap = block[_OVERLAP + c]
        lever = block[_R + c] - overlap
        v = wall_contact_velocity(n, lever, (block[_VX + c], block[_VY + c], block[_VZ + c]),
                                  (block[_WX + c], block[_WY + c], block[_WZ + c]),
                                  (block[_UX + c], block[_UY + c], block[_UZ + c]))
        coefficients = (block[_KN + c], block[_KT + c], block[_CN + c], block[_CT + c], block[_MU + c])
        f, ft, fn, spring = contact_law(kind, np.int64(block[_LAW + c]), coefficients, n, overlap, v,
                                        (block[_SX + c], block[_SY + c], block[_SZ + c]), dt, update)
        block[_SX + c], block[_SY + c], block[_SZ + c] = spring
        block[_FN + c] = fn
        block[_FX + c], block[_FY + c], block[_FZ + c] = f
        block[_QFX + c] = quantised(f[0], inv_force_quantum)
        block[_QFY + c] = quantised(f[1], inv_force_quantum)
        block[_QFZ + c] = quantised(f[2], inv_force_quantum)
        t = tangential_torque(n, ft, lever)
        block[_QTX + c] = quantised(t[0], inv_torque_quantum)
        block[_QTY + c] = quantised(t[1], inv_torque_quantum)
        block[_QTZ + c] = quantised(t[2], inv_torque_quantum)


@njit(cache=True)
def _wall_block(bodies, sums, walls, table, dt, count, block, lanes, rolling, report):
    """A block's law, then its springs into the list and its forces and torques into the
    sums (with a report, its forces and overlaps into the report); returns how many of
    its forces are beyond ``sums.force_limit`` (not a number counts as beyond), which
    are not added."""
    _wall_block_laws(block, table.kind, dt, report is None, sums.inv_force_quantum, sums.inv_torque_quantum)
    n_bad = 0
    for c in range(count):
        k, i = lanes[3 * c], lanes[3 * c + 1]
        if report is not None:             # (a branch numba removes from the step's version)
            record_contact(report, k, block[_OVERLAP + c], (block[_FX + c], block[_FY + c], block[_FZ + c]))
            continue
        for d in range(3):
            walls.history[k, d] = block[_SX + d * BLOCK + c]
        if not block[_FN + c] <= sums.force_limit:
            n_bad += 1
            continue
        for d in range(3):
            sums.rows[i, FORCE + d] += np.int64(block[_QFX + d * BLOCK + c])
            sums.rows[i, TORQUE + d] += np.int64(block[_QTX + d * BLOCK + c])
    if rolling and report is None:
        _add_wall_rolling(bodies, sums, walls, table, dt, count, block, lanes)
    return n_bad


@njit(cache=True)
def _add_wall_rolling(bodies, sums, walls, table, dt, count, block, lanes):
    """The rolling resistance of a block's wall contacts, relative to each wall's own
    rotation Ω."""
    P, omega = walls.element_params, bodies.angular_velocity
    for c in range(count):
        i, e = lanes[3 * c + 1], lanes[3 * c + 2]
        s = bodies.species[i]
        fn = block[_FN + c]
        if table.mu_roll[s] > 0.0 and fn > 0.0 and fn <= sums.force_limit:
            n = (block[_NX + c], block[_NY + c], block[_NZ + c])
            mr = rolling_torque(n, (omega[i, 0] - P[e, 3], omega[i, 1] - P[e, 4], omega[i, 2] - P[e, 5]), fn,
                                table.mu_roll[s], block[_R + c], bodies.inertia[i], dt)
            add_fixed(sums.rows, i, TORQUE, mr, sums.inv_torque_quantum)


@njit(cache=True, inline="always")
def _may_touch(etype, P, e, x, y, z, r):
    """False only where the sphere cannot touch the element: ``clearly_apart``, and for
    a plane or a disk the exact test's own distance from its plane (the disk's rim is
    left to the exact test)."""
    if etype == PLANE or etype == DISK:
        return r - _plane_distance(P, e, x, y, z) > 0.0
    return not clearly_apart(etype, P, e, x, y, z, r)


@njit(cache=True)
def mark_wall_contacts(bodies, walls, update):
    """The candidates that may touch (:func:`_may_touch`), in list order, into
    ``walls.contacts``; returns how many.  With ``update`` the others stop touching.

    One flat pass over the candidates that only stores, as the pairs' test for contact
    (``contact.mark_contacts``): most candidates are within the skin, not in contact,
    and a loop per particle paid a mispredicted branch at each of them and read every
    particle, with candidates or not."""
    position, radius = bodies.position, bodies.radius
    element, particle, out, touching = walls.element, walls.particle, walls.contacts, walls.touching
    element_type, P = walls.element_type, walls.element_params
    count = 0
    for k in range(element.shape[0]):
        i = particle[k]
        e = element[k]
        mark = np.uint8(_may_touch(element_type[e], P, e, position[i, 0], position[i, 1], position[i, 2],
                                   radius[i]))
        out[count] = k
        count += mark
        if update:
            touching[k] &= mark
    return count


@njit(cache=True)
def wall_forces(bodies, sums, walls, table, dt, report=None):
    """Add every particle–wall contact to the fixed-point sums.

    The candidates that may touch are found first (:func:`mark_wall_contacts`); those
    of each particle are then measured (gap, normal, contact point, region), and when
    it touches more than one triangle, repeated mesh contacts are dropped (module
    docstring) and count as not touching.  The contacts are gathered into blocks of
    ``contact.BLOCK`` and their law computed in one vectorised loop per block (as the
    pair kernel's).  Returns (number of contacts, number beyond ``sums.force_limit``).
    With a ``report`` the springs and sums are left as they are and each candidate's
    force and overlap are written to it (``contact.pair_forces``)."""
    update = report is None
    if report is not None:
        report.overlap[:] = 0.0
        report.force[:] = 0.0
    position, radius = bodies.position, bodies.radius
    history, touching, element_type, P = walls.history, walls.touching, walls.element_type, walls.element_params
    entries, elements, geometry, region, accept, drop = _wall_scratch(walls.longest_row)
    block, lanes = np.zeros(WALL_BLOCK_FIELDS * BLOCK), np.zeros(3 * BLOCK, np.int64)
    cos_fold = math.cos(math.radians(FOLD_ANGLE_DEGREES))
    rolling = table.mu_roll.max() > 0.0
    n_marked = mark_wall_contacts(bodies, walls, update)
    n_contacts = 0
    n_bad = 0
    filled = 0
    first = 0
    while first < n_marked:
        i = np.int64(walls.particle[walls.contacts[first]])
        m = 1
        while first + m < n_marked and walls.particle[walls.contacts[first + m]] == i:
            m += 1
        r = radius[i]
        x, y, z = position[i, 0], position[i, 1], position[i, 2]
        n_mesh = 0
        for j in range(m):                 # the exact geometry of the particle's candidates
            k = walls.contacts[first + j]
            e = walls.element[k]
            entries[j] = k
            elements[j] = e
            if element_type[e] == TRIANGLE:
                gap, nx, ny, nz, cx, cy, cz, reg = _triangle_gap(P, e, x, y, z)
            else:
                gap, nx, ny, nz, cx, cy, cz = element_gap(element_type[e], P, e, x, y, z)
                reg = FACE_REGION
            geometry[j, 0] = gap
            geometry[j, 1] = nx
            geometry[j, 2] = ny
            geometry[j, 3] = nz
            geometry[j, 4] = cx
            geometry[j, 5] = cy
            geometry[j, 6] = cz
            region[j] = reg
            accept[j] = r - gap > 0.0
            if accept[j] and element_type[e] == TRIANGLE:
                n_mesh += 1
        first += m
        if n_mesh > 1:
            _drop_duplicate_mesh_contacts(P, element_type, elements, m, geometry, region, accept, drop,
                                          (SAME_POINT_FRACTION * r) ** 2, cos_fold)
        for j in range(m):
            k = entries[j]
            if not accept[j]:
                if update:
                    touching[k] = 0
                continue
            if not touching[k]:            # a contact just begun: a relaxed spring
                relax_spring(history, k)
                if update:
                    touching[k] = 1
            _gather_wall_contact(bodies, walls, table, i, k, elements[j], geometry, j, r, block, lanes, filled)
            filled += 1
            n_contacts += 1
            if filled == BLOCK:
                n_bad += _wall_block(bodies, sums, walls, table, dt, filled, block, lanes, rolling, report)
                filled = 0
    if filled > 0:
        n_bad += _wall_block(bodies, sums, walls, table, dt, filled, block, lanes, rolling, report)
    return n_contacts, n_bad


def wall_touching_records(walls, ids):
    """Particle–wall contacts as records: (particle id, element) (T, 2) and history (T, 3)."""
    rows, entries = touching_entries(walls.row_start, walls.touching)
    keys = np.stack([ids[rows], walls.element[entries]], axis=1).astype(np.int64).reshape(-1, 2)
    return keys, walls.history[entries].reshape(-1, 3)


@njit(cache=True)
def restore_wall_records(keys, hist, index_of_id, row_start, element, history, touching):
    kept = 0
    n_map = index_of_id.shape[0]
    n_listed = row_start.shape[0] - 1      # the owned particles; ghosts have no wall rows
    for t in range(keys.shape[0]):
        if keys[t, 0] >= n_map:
            continue
        i = index_of_id[keys[t, 0]]
        if i < 0 or i >= n_listed:         # gone, or now a ghost here (its record went with it)
            continue
        for k in range(row_start[i], row_start[i + 1]):
            if element[k] == keys[t, 1]:
                touching[k] = 1
                history[k, 0] = hist[t, 0]
                history[k, 1] = hist[t, 1]
                history[k, 2] = hist[t, 2]
                kept += 1
                break
    return kept
