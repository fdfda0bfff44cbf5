"""Walls: analytic primitives (plane, the inside of a finite cylinder with its end
disks) and triangles, each with a rigid wall velocity v₀ + Ω × (x − origin).

Every wall is a set of *elements* in one table (type code and parameters), so the
contact kernels run one loop over a sparse particle–element candidate list, built
with the neighbour list: only particles within r + skin of an element are looked at
in the steps between rebuilds.  Each candidate keeps its own tangential history, so
wall friction carries a bed (a rotating drum) as it should.

The geometry is static; a moving wall is a surface velocity.  That is exact for the
surfaces of revolution turning about their axis that bfcdem needs (the drum), and for
planes sliding in their own plane.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .contact import _to_fixed, linear_contact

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
    the domain; rigid motion per triangle (``velocity``, ``angular_velocity``,
    ``origin``, each (T, 3), default at rest)."""

    vertices: np.ndarray
    velocity: np.ndarray | None = None
    angular_velocity: np.ndarray | None = None
    origin: np.ndarray | None = None
    name: str = "triangles"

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


@dataclass
class WallSet:
    """All walls of a simulation as one element table."""

    walls: list = field(default_factory=list)

    def __post_init__(self):
        types, rows, owner = [], [], []
        for w_index, wall in enumerate(self.walls):
            t, r = wall.elements()
            types += t
            rows += r
            owner += [w_index] * len(t)
        self.element_type = np.array(types, dtype=np.int64)
        self.element_params = np.ascontiguousarray(np.array(rows, dtype=np.float64).reshape(-1, N_PARAMS))
        self.element_wall = np.array(owner, dtype=np.int64)

    @property
    def n_elements(self) -> int:
        return len(self.element_type)


@njit(cache=True)
def _closest_on_triangle(px, py, pz, P, e):
    """Closest point of triangle P[e, 9:18] to (px, py, pz) (Ericson's region tests)."""
    ax, ay, az = P[e, 9], P[e, 10], P[e, 11]
    bx, by, bz = P[e, 12], P[e, 13], P[e, 14]
    cx, cy, cz = P[e, 15], P[e, 16], P[e, 17]
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w


@njit(cache=True)
def element_gap(etype, P, e, x, y, z):
    """(signed gap between the element and a point, unit normal from the point to the
    element, contact point).  The sphere touches when gap < radius."""
    if etype == PLANE:
        nx, ny, nz = P[e, 12], P[e, 13], P[e, 14]
        dist = (x - P[e, 9]) * nx + (y - P[e, 10]) * ny + (z - P[e, 11]) * nz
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
        dist = (x - P[e, 9]) * nx + (y - P[e, 10]) * ny + (z - P[e, 11]) * nz
        cx, cy, cz = x - dist * nx, y - dist * ny, z - dist * nz
        ex, ey, ez = cx - P[e, 9], cy - P[e, 10], cz - P[e, 11]
        if ex * ex + ey * ey + ez * ez > P[e, 15] * P[e, 15]:
            return 1e300, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        return dist, -nx, -ny, -nz, cx, cy, cz
    # TRIANGLE: one-sided, the sphere must be on the normal's side
    cx, cy, cz = _closest_on_triangle(x, y, z, P, e)
    dx, dy, dz = cx - x, cy - y, cz - z
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    e1x, e1y, e1z = P[e, 12] - P[e, 9], P[e, 13] - P[e, 10], P[e, 14] - P[e, 11]
    e2x, e2y, e2z = P[e, 15] - P[e, 9], P[e, 16] - P[e, 10], P[e, 17] - P[e, 11]
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    if (x - P[e, 9]) * nx + (y - P[e, 10]) * ny + (z - P[e, 11]) * nz < 0.0 or dist == 0.0:
        return 1e300, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    return dist, dx / dist, dy / dist, dz / dist, cx, cy, cz


@njit(cache=True)
def build_wall_list(position, radius, element_type, element_params, skin, capacity):
    """Candidate (particle, element) pairs within r + skin, in particle-major CSR."""
    n = position.shape[0]
    n_el = element_type.shape[0]
    row_start = np.empty(n + 1, np.int64)
    element = np.empty(capacity, np.int64)
    pos = 0
    overflow = False
    for i in range(n):
        row_start[i] = pos
        for e in range(n_el):
            gap = element_gap(element_type[e], element_params, e,
                              position[i, 0], position[i, 1], position[i, 2])[0]
            if gap < radius[i] + skin:
                if pos >= capacity:
                    overflow = True
                    break
                element[pos] = e
                pos += 1
    row_start[n] = pos
    return row_start, element, overflow


@njit(cache=True)
def wall_forces(position, velocity, angular_velocity, radius, species, wall_row_start,
                wall_element, wall_history, wall_touching, element_type, element_params,
                kn, kt, cn, ct, mu, dt, force_acc, torque_acc,
                inv_force_quantum, inv_torque_quantum, force_limit,
                report, report_force, report_overlap):
    """Add every particle–wall contact to the fixed-point sums.

    Returns (number of contacts, number beyond ``force_limit``)."""
    n_contacts = 0
    n_bad = 0
    n = wall_row_start.shape[0] - 1
    for i in range(n):
        for k in range(wall_row_start[i], wall_row_start[i + 1]):
            e = wall_element[k]
            gap, nx, ny, nz, cx, cy, cz = element_gap(element_type[e], element_params, e,
                                                      position[i, 0], position[i, 1], position[i, 2])
            r = radius[i]
            overlap = r - gap
            if overlap <= 0.0:
                if not report:
                    wall_touching[k] = 0
                else:
                    report_overlap[k] = 0.0
                    report_force[k, 0] = 0.0
                    report_force[k, 1] = 0.0
                    report_force[k, 2] = 0.0
                continue
            if not wall_touching[k]:
                wall_history[k, 0] = 0.0
                wall_history[k, 1] = 0.0
                wall_history[k, 2] = 0.0
                if not report:
                    wall_touching[k] = 1
            lever = r - overlap
            # wall velocity at the contact point: v₀ + Ω × (x_c − origin)
            P = element_params
            ox, oy, oz = cx - P[e, 6], cy - P[e, 7], cz - P[e, 8]
            wvx = P[e, 0] + P[e, 4] * oz - P[e, 5] * oy
            wvy = P[e, 1] + P[e, 5] * ox - P[e, 3] * oz
            wvz = P[e, 2] + P[e, 3] * oy - P[e, 4] * ox
            wx = lever * angular_velocity[i, 0]
            wy = lever * angular_velocity[i, 1]
            wz = lever * angular_velocity[i, 2]
            vx = velocity[i, 0] + (wy * nz - wz * ny) - wvx
            vy = velocity[i, 1] + (wz * nx - wx * nz) - wvy
            vz = velocity[i, 2] + (wx * ny - wy * nx) - wvz
            s = species[i]
            fx, fy, fz, ftx, fty, ftz, fn = linear_contact(
                nx, ny, nz, overlap, vx, vy, vz, wall_history, k,
                kn[s], kt[s], cn[s], ct[s], mu[s], dt, not report)
            n_contacts += 1
            if report:
                report_overlap[k] = overlap
                report_force[k, 0] = fx
                report_force[k, 1] = fy
                report_force[k, 2] = fz
                continue
            if fn > force_limit:
                n_bad += 1
                continue
            force_acc[i, 0] += _to_fixed(fx, inv_force_quantum)
            force_acc[i, 1] += _to_fixed(fy, inv_force_quantum)
            force_acc[i, 2] += _to_fixed(fz, inv_force_quantum)
            torque_acc[i, 0] += _to_fixed(lever * (ny * ftz - nz * fty), inv_torque_quantum)
            torque_acc[i, 1] += _to_fixed(lever * (nz * ftx - nx * ftz), inv_torque_quantum)
            torque_acc[i, 2] += _to_fixed(lever * (nx * fty - ny * ftx), inv_torque_quantum)
    return n_contacts, n_bad


@njit(cache=True)
def wall_touching_records(row_start, element, history, touching, ids):
    """Particle–wall contacts as records: (particle id, element) (T, 2) and history (T, 3)."""
    n = row_start.shape[0] - 1
    count = 0
    for k in range(row_start[n]):
        if touching[k]:
            count += 1
    keys = np.empty((count, 2), np.int64)
    hist = np.empty((count, 3))
    t = 0
    for i in range(n):
        for k in range(row_start[i], row_start[i + 1]):
            if touching[k]:
                keys[t, 0] = ids[i]
                keys[t, 1] = element[k]
                hist[t, 0] = history[k, 0]
                hist[t, 1] = history[k, 1]
                hist[t, 2] = history[k, 2]
                t += 1
    return keys, hist


@njit(cache=True)
def restore_wall_records(keys, hist, index_of_id, row_start, element, history, touching):
    kept = 0
    n_map = index_of_id.shape[0]
    for t in range(keys.shape[0]):
        if keys[t, 0] >= n_map:
            continue
        i = index_of_id[keys[t, 0]]
        if i < 0:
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
