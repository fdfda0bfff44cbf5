"""The grid's boundary faces as triangles with their wall motion, for the DEM.

Each boundary cell face (a bilinear quad) is split into two triangles along one
diagonal. Orientation: the normal (v1 − v0) × (v2 − v0) points into the fluid
(particle) domain. The DEM treats the triangles as static and applies the wall
velocity v + Ω × (x − x₀) at the contact point — exact for surfaces of revolution
turning about their own axis, such as the drum.

The triangles are the chords of the curved wall: for the drum their distance from
the analytic cylinder is at most the sagitta R(1 − cos(π/n_around)) (53 µm for the
default drum of 48 cells around, 13 µm for 96), always on the inside.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .block import FACE_AXIS, FACE_KINDS, FACE_NAMES
from .multiblock import MultiBlockGrid


@dataclass(frozen=True)
class WallTriangles:
    """T triangles: ``vertices`` (T, 3, 3) float64, rigid motion per triangle
    (``velocity``, ``angular_velocity``, ``origin``, each (T, 3)), and labels
    ``block`` / ``face`` (T,) int64 indexing ``block_names`` / ``FACE_NAMES``."""

    vertices: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    origin: np.ndarray
    block: np.ndarray
    face: np.ndarray
    block_names: tuple[str, ...]
    kind: str = "wall"

    def __len__(self):
        return len(self.vertices)

    @property
    def normals(self) -> np.ndarray:
        """Unit normals (T, 3), pointing into the domain."""
        v = self.vertices
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    @property
    def areas(self) -> np.ndarray:
        v = self.vertices
        return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)

    def wall_velocity(self, points: np.ndarray, triangle: np.ndarray) -> np.ndarray:
        """Wall velocity at ``points`` (N, 3) on triangles ``triangle`` (N,)."""
        t = np.asarray(triangle)
        return self.velocity[t] + np.cross(self.angular_velocity[t], np.asarray(points) - self.origin[t])


# in-face axes (a, b) per face chosen so that x_a × x_b points into the block
_INWARD_AXES = {"imin": (1, 2), "imax": (2, 1), "jmin": (2, 0), "jmax": (0, 2), "kmin": (0, 1), "kmax": (1, 0)}


def _face_quads(block, face_name: str) -> np.ndarray:
    """Quads (Q, 4, 3) of one block face, ordered p00, p10, p11, p01 in (a, b)."""
    axis, side = FACE_AXIS[face_name]
    a, b = _INWARD_AXES[face_name]
    idx = block.shape[axis] - 1 if side else 0
    face = np.take(block.nodes, idx, axis=axis)  # (n_lo, n_hi, 3) over the remaining axes in order
    remaining = [ax for ax in range(3) if ax != axis]
    if remaining.index(a) == 1:  # put axis a first
        face = np.swapaxes(face, 0, 1)
    p00, p10 = face[:-1, :-1], face[1:, :-1]
    p11, p01 = face[1:, 1:], face[:-1, 1:]
    return np.stack([p00, p10, p11, p01], axis=2).reshape(-1, 4, 3)


def boundary_triangles(grid: MultiBlockGrid, kinds=("wall",)) -> WallTriangles:
    """Triangles of every block face whose kind is in ``kinds``."""
    kinds = tuple(kinds)
    for k in kinds:
        if k not in FACE_KINDS or k == "connection":
            raise ValueError(f"boundary kind {k!r} is not one of wall, inlet, outlet")
    verts, vel, omega, origin, blk, fc = [], [], [], [], [], []
    for bi, block in enumerate(grid.blocks):
        for fi, fname in enumerate(FACE_NAMES):
            face = block.faces[fname]
            if face.kind not in kinds:
                continue
            q = _face_quads(block, fname)
            tris = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]], axis=0)
            t = len(tris)
            verts.append(tris)
            vel.append(np.broadcast_to(face.velocity, (t, 3)))
            omega.append(np.broadcast_to(face.angular_velocity, (t, 3)))
            origin.append(np.broadcast_to(face.origin, (t, 3)))
            blk.append(np.full(t, bi, dtype=np.int64))
            fc.append(np.full(t, fi, dtype=np.int64))
    if not verts:
        z = np.zeros((0, 3))
        return WallTriangles(np.zeros((0, 3, 3)), z, z, z, np.zeros(0, np.int64), np.zeros(0, np.int64),
                             grid.block_names, "+".join(kinds))

    def cat(xs):
        return np.ascontiguousarray(np.concatenate(xs), dtype=xs[0].dtype)

    return WallTriangles(cat(verts), cat(vel), cat(omega), cat(origin), cat(blk), cat(fc),
                         grid.block_names, "+".join(kinds))


def wall_triangles(grid: MultiBlockGrid) -> WallTriangles:
    """The grid's wall faces as triangles with their wall velocity (normals into the domain)."""
    return boundary_triangles(grid, ("wall",))
