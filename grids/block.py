"""Structured curvilinear blocks and their metrics.

A :class:`Block` is one boundary-fitted hexahedral grid: node coordinates
x[i, j, k, :] whose mapped (computational) coordinates are ξ = (i, j, k). Its metrics
are computed once, by second-order differences in ξ (central inside, second-order
one-sided at the faces, ``numpy.gradient(..., edge_order=2)``), and are read-only:

- ``dx_dxi``       ∂x_a/∂ξ_b, shape (ni, nj, nk, 3, 3)
- ``basis_matrix`` C = ∂ξ/∂x = (∂x/∂ξ)⁻¹, C[..., i, j] = ∂ξ_i/∂x_j (the paper's eq. 4)
- ``jacobian``     J = det(∂x/∂ξ), shape (ni, nj, nk)
- ``conservative_metrics`` J·C in the Thomas–Lombard (conservative) form, which
  satisfies the discrete geometric conservation law Σ_i δ_i(J ∂ξ_i/∂x_j) = 0 exactly.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType

import numpy as np

FACE_NAMES: tuple[str, ...] = ("imin", "imax", "jmin", "jmax", "kmin", "kmax")
FACE_KINDS: tuple[str, ...] = ("wall", "connection", "inlet", "outlet")

#: face name -> (index axis, 0 for the min side / 1 for the max side)
FACE_AXIS: dict[str, tuple[int, int]] = {
    name: (n // 2, n % 2) for n, name in enumerate(FACE_NAMES)
}


def _vector3(value, what: str) -> np.ndarray:
    arr = np.array(value, dtype=np.float64).reshape(-1)
    if arr.shape != (3,):
        raise ValueError(f"{what} must have 3 components; got {value!r}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Face:
    """Boundary condition of one block face.

    kind: one of ``FACE_KINDS``. A wall moves rigidly: its velocity at a point x is
    ``velocity + angular_velocity × (x − origin)``. A connection joins the face to
    ``neighbour = (block_name, face_name)``; :class:`~grids.MultiBlockGrid` fills it
    in by matching coincident faces.
    """

    kind: str
    velocity: np.ndarray = field(default=(0.0, 0.0, 0.0))
    angular_velocity: np.ndarray = field(default=(0.0, 0.0, 0.0))
    origin: np.ndarray = field(default=(0.0, 0.0, 0.0))
    neighbour: tuple[str, str] | None = None

    def __post_init__(self):
        if self.kind not in FACE_KINDS:
            raise ValueError(
                f"unknown face kind {self.kind!r}; valid kinds are {', '.join(FACE_KINDS)}"
            )
        for name in ("velocity", "angular_velocity", "origin"):
            object.__setattr__(self, name, _vector3(getattr(self, name), f"Face.{name}"))
        if self.kind != "wall" and (np.any(self.velocity) or np.any(self.angular_velocity)):
            raise ValueError(f"only walls move; a {self.kind!r} face was given a velocity")
        if self.neighbour is not None:
            if self.kind != "connection":
                raise ValueError(f"a {self.kind!r} face cannot have a neighbour")
            block_name, face_name = self.neighbour
            if face_name not in FACE_NAMES:
                raise ValueError(f"unknown face name {face_name!r}; valid: {', '.join(FACE_NAMES)}")
            object.__setattr__(self, "neighbour", (str(block_name), str(face_name)))

    def wall_velocity(self, points: np.ndarray) -> np.ndarray:
        """Rigid wall velocity at points (N, 3): v + Ω × (x − x₀)."""
        points = np.asarray(points, dtype=np.float64)
        return self.velocity + np.cross(self.angular_velocity, points - self.origin)

    def __eq__(self, other):
        if not isinstance(other, Face):
            return NotImplemented
        return (
            self.kind == other.kind
            and self.neighbour == other.neighbour
            and np.array_equal(self.velocity, other.velocity)
            and np.array_equal(self.angular_velocity, other.angular_velocity)
            and np.array_equal(self.origin, other.origin)
        )

    __hash__ = None


class GridError(ValueError):
    """A block or a multi-block grid is geometrically invalid."""


def _difference(values: np.ndarray, axis: int) -> np.ndarray:
    """Second-order difference δ_axis in mapped space (unit spacing in ξ)."""
    return np.gradient(values, axis=axis, edge_order=2)


@dataclass(frozen=True, eq=False)
class Block:
    """A structured curvilinear hexahedral block.

    name:   unique within a grid.
    nodes:  float64 (ni, nj, nk, 3), x[i, j, k, :]; mapped coordinates ξ = (i, j, k).
            Copied and made read-only.
    faces:  face name ("imin" … "kmax") -> :class:`Face`; every face must be given.
    group:  the sub-block this block belongs to (a unit of the DEM's domain
            decomposition; e.g. one axial slice of the drum is five blocks). Defaults
            to the block's own name.

    Raises :class:`GridError` naming the block and cell for a folded or degenerate
    cell (a trilinear corner Jacobian ≤ 0) or a left-handed block.
    """

    name: str
    nodes: np.ndarray
    faces: Mapping[str, Face]
    group: str = ""

    def __post_init__(self):
        nodes = np.array(self.nodes, dtype=np.float64, order="C", copy=True)
        if nodes.ndim != 4 or nodes.shape[3] != 3:
            raise GridError(f"block {self.name!r}: nodes must be (ni, nj, nk, 3); got {nodes.shape}")
        if min(nodes.shape[:3]) < 3:
            raise GridError(
                f"block {self.name!r}: at least 3 nodes per direction are needed for "
                f"second-order metrics; got {nodes.shape[:3]}"
            )
        if not np.all(np.isfinite(nodes)):
            raise GridError(f"block {self.name!r}: node coordinates are not all finite")
        nodes.setflags(write=False)
        object.__setattr__(self, "nodes", nodes)
        faces = dict(self.faces)
        missing = [f for f in FACE_NAMES if f not in faces]
        unknown = [f for f in faces if f not in FACE_NAMES]
        if missing or unknown:
            raise GridError(
                f"block {self.name!r}: faces missing {missing} / unknown {unknown}; "
                f"valid face names are {', '.join(FACE_NAMES)}"
            )
        for fname, face in faces.items():
            if not isinstance(face, Face):
                raise GridError(f"block {self.name!r}: face {fname!r} is not a Face")
        object.__setattr__(self, "faces", MappingProxyType({f: faces[f] for f in FACE_NAMES}))
        object.__setattr__(self, "group", self.group or self.name)
        self._check_cells()

    # ------------------------------------------------------------------ geometry
    @property
    def shape(self) -> tuple[int, int, int]:
        """Node counts (ni, nj, nk)."""
        return self.nodes.shape[:3]

    @property
    def cell_shape(self) -> tuple[int, int, int]:
        ni, nj, nk = self.shape
        return (ni - 1, nj - 1, nk - 1)

    @property
    def n_cells(self) -> int:
        return int(np.prod(self.cell_shape))

    def _check_cells(self):
        """Every cell's trilinear map must have a positive Jacobian at its 8 corners."""
        x = self.nodes
        scale = np.max(np.ptp(x.reshape(-1, 3), axis=0))
        worst = np.full(self.cell_shape, np.inf)
        for ci in (0, 1):
            for cj in (0, 1):
                for ck in (0, 1):
                    # ∂x/∂(s,t,r) of the cell's trilinear map at corner (ci, cj, ck)
                    si = slice(1, None) if ci else slice(None, -1)
                    sj = slice(1, None) if cj else slice(None, -1)
                    sk = slice(1, None) if ck else slice(None, -1)
                    ei = x[1:, sj, sk] - x[:-1, sj, sk]
                    ej = x[si, 1:, sk] - x[si, :-1, sk]
                    ek = x[si, sj, 1:] - x[si, sj, :-1]
                    det = np.einsum("...a,...a->...", ei, np.cross(ej, ek))
                    worst = np.minimum(worst, det)
        tol = 1e-12 * scale**3
        bad = np.argwhere(worst <= tol)
        if len(bad):
            cell = tuple(int(v) for v in bad[0])
            hand = " (the block may be left-handed: reverse one index direction)" if np.all(worst < 0) else ""
            raise GridError(
                f"block {self.name!r}: cell {cell} is folded or degenerate "
                f"(trilinear Jacobian {worst[cell]:.3e} at a corner; {len(bad)} bad cells){hand}"
            )

    # ------------------------------------------------------------------ metrics
    @cached_property
    def dx_dxi(self) -> np.ndarray:
        """∂x/∂ξ, (ni, nj, nk, 3, 3) with [..., a, b] = ∂x_a/∂ξ_b."""
        d = np.stack([_difference(self.nodes, axis) for axis in range(3)], axis=-1)
        d.setflags(write=False)
        return d

    @cached_property
    def jacobian(self) -> np.ndarray:
        """J = det(∂x/∂ξ), (ni, nj, nk); positive for a valid block."""
        j = np.linalg.det(self.dx_dxi)
        if np.any(j <= 0):
            idx = tuple(int(v) for v in np.argwhere(j <= 0)[0])
            raise GridError(f"block {self.name!r}: node {idx} has a non-positive metric Jacobian {j[idx]:.3e}")
        j.setflags(write=False)
        return j

    @cached_property
    def basis_matrix(self) -> np.ndarray:
        """C = ∂ξ/∂x = (∂x/∂ξ)⁻¹, (ni, nj, nk, 3, 3) with C[..., i, j] = ∂ξ_i/∂x_j."""
        _ = self.jacobian  # validates: raises on a folded cell
        c = np.linalg.inv(self.dx_dxi)
        c.setflags(write=False)
        return c

    @cached_property
    def conservative_metrics(self) -> np.ndarray:
        """J·C in conservative form, (ni, nj, nk, 3, 3): [..., i, :] = J ∇ξ_i.

        Thomas–Lombard form J∇ξ_i = ½[δ_q(x × δ_r x) − δ_r(x × δ_q x)] for (i, q, r)
        cyclic. Because the difference operators along different axes commute, the
        discrete geometric conservation law Σ_i δ_i(J ∇ξ_i) = 0 holds to round-off.
        It agrees with J·``basis_matrix`` to second order in the spacing.
        """
        x = self.nodes - self.nodes.reshape(-1, 3).mean(axis=0)  # any origin works; this one limits round-off
        dx = [_difference(x, axis) for axis in range(3)]
        rows = []
        for i in range(3):
            q, r = (i + 1) % 3, (i + 2) % 3
            rows.append(0.5 * (_difference(np.cross(x, dx[r]), q) - _difference(np.cross(x, dx[q]), r)))
        m = np.stack(rows, axis=-2)
        m.setflags(write=False)
        return m

    def gcl_residual(self, metrics: np.ndarray | None = None) -> np.ndarray:
        """Discrete GCL residual Σ_i δ_i(M[..., i, :]) for M = J·C (default: conservative form)."""
        m = self.conservative_metrics if metrics is None else metrics
        return sum(_difference(m[..., i, :], i) for i in range(3))

    @cached_property
    def cell_volumes(self) -> np.ndarray:
        """Volume of every cell's trilinear hexahedron (2×2×2 Gauss quadrature of its Jacobian)."""
        x = self.nodes
        ni, nj, nk = self.cell_shape
        corner = {(a, b, d): x[a:ni + a, b:nj + b, d:nk + d]
                  for a in (0, 1) for b in (0, 1) for d in (0, 1)}

        def shape(c, u):  # 1-D linear shape function and its derivative
            return (u if c else 1.0 - u), (1.0 if c else -1.0)

        g = (0.5 - 0.5 / np.sqrt(3.0), 0.5 + 0.5 / np.sqrt(3.0))
        vol = np.zeros(self.cell_shape)
        for s in g:
            for t in g:
                for r in g:
                    ds = dt = dr = 0.0
                    for (a, b, d), xc in corner.items():
                        (ws, gs), (wt, gt), (wr, gr) = shape(a, s), shape(b, t), shape(d, r)
                        ds = ds + gs * wt * wr * xc
                        dt = dt + ws * gt * wr * xc
                        dr = dr + ws * wt * gr * xc
                    vol += 0.125 * np.einsum("...a,...a->...", ds, np.cross(dt, dr))
        vol.setflags(write=False)
        return vol

    # ------------------------------------------------------------------ faces
    def face_nodes(self, face_name: str) -> np.ndarray:
        """Nodes of one face, (n_a, n_b, 3), in-face axes in increasing index order."""
        axis, side = FACE_AXIS[face_name]
        index = -1 if side else 0
        return np.take(self.nodes, index, axis=axis)

    def with_faces(self, **faces: Face) -> Block:
        """A new block with some faces replaced."""
        new = dict(self.faces)
        new.update(faces)
        return Block(self.name, self.nodes, new, self.group)

    def __repr__(self):
        kinds = ", ".join(f"{f}={self.faces[f].kind}" for f in FACE_NAMES)
        return f"Block({self.name!r}, shape={self.shape}, {kinds})"
