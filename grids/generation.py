"""Grid generation: cubic-spline boundary curves and transfinite interpolation.

As in the reference method, boundary curves are cubic splines through control points
(``scipy.interpolate.CubicSpline``) and interiors are filled by transfinite
interpolation (the bilinearly blended Coons patch). 3-D blocks are made by sweeping a
2-D section along an axis (extrusion) or around one (revolution).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline


class SplineCurve:
    """A cubic spline through control points, x(t) for a parameter t.

    control_points: (M, D). parameter: (M,) increasing values of t at the control
    points; default the cumulative chord length. periodic: the curve is closed (the
    last control point must equal the first).
    """

    def __init__(self, control_points, parameter=None, periodic: bool = False):
        pts = np.asarray(control_points, dtype=np.float64)
        if pts.ndim != 2 or len(pts) < 2:
            raise ValueError(f"control points must be (M >= 2, D); got {pts.shape}")
        if parameter is None:
            parameter = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        t = np.asarray(parameter, dtype=np.float64)
        if periodic and not np.allclose(pts[0], pts[-1]):
            raise ValueError("a periodic spline needs its last control point equal to its first")
        if len(pts) == 2:  # a straight segment: the cubic reduces to linear interpolation
            bc = "not-a-knot"
            pts = np.array([pts[0], 0.5 * (pts[0] + pts[1]), pts[1]])
            t = np.array([t[0], 0.5 * (t[0] + t[1]), t[1]])
        else:
            bc = "periodic" if periodic else "not-a-knot"
        if periodic:
            pts = pts.copy()
            pts[-1] = pts[0]
        self.t_start, self.t_end = float(t[0]), float(t[-1])
        self._spline = CubicSpline(t, pts, bc_type=bc, axis=0)

    def __call__(self, t) -> np.ndarray:
        return self._spline(np.asarray(t, dtype=np.float64))

    def sample(self, n_cells: int, start=None, end=None) -> np.ndarray:
        """n_cells + 1 points at uniform parameter between start and end."""
        a = self.t_start if start is None else start
        b = self.t_end if end is None else end
        return self(np.linspace(a, b, n_cells + 1))


def transfinite_patch(side_i0, side_i1, side_j0, side_j1) -> np.ndarray:
    """Coons patch (2-D transfinite interpolation) from four boundary curves.

    side_i0, side_i1: (nj, D) the curves at i = 0 and i = ni−1, ordered along j;
    side_j0, side_j1: (ni, D) the curves at j = 0 and j = nj−1, ordered along i.
    Corners must agree. Returns (ni, nj, D) with linear blending in the normalised
    index parameters u = i/(ni−1), v = j/(nj−1).
    """
    a0, a1 = np.asarray(side_i0, float), np.asarray(side_i1, float)
    b0, b1 = np.asarray(side_j0, float), np.asarray(side_j1, float)
    ni, nj = len(b0), len(a0)
    for p, q, where in ((a0[0], b0[0], "(0, 0)"), (a0[-1], b1[0], "(0, end)"),
                        (a1[0], b0[-1], "(end, 0)"), (a1[-1], b1[-1], "(end, end)")):
        if not np.allclose(p, q, rtol=0, atol=1e-12 * (1 + np.abs(p).max())):
            raise ValueError(f"transfinite patch: boundary curves disagree at corner {where}")
    u = np.linspace(0.0, 1.0, ni)[:, None, None]
    v = np.linspace(0.0, 1.0, nj)[None, :, None]
    x = ((1 - u) * a0[None] + u * a1[None] + (1 - v) * b0[:, None] + v * b1[:, None]
         - (1 - u) * (1 - v) * a0[0] - (1 - u) * v * a0[-1] - u * (1 - v) * a1[0] - u * v * a1[-1])
    # keep the boundary exactly as given
    x[0], x[-1], x[:, 0], x[:, -1] = a0, a1, b0, b1
    return x


@dataclass(frozen=True)
class SectionBlock:
    """One block of a 2-D section: nodes (ni, nj, 2) in section coordinates (p, q),
    positively oriented; ``wall_face`` names the face on the outer boundary, if any."""

    name: str
    nodes: np.ndarray
    wall_face: str | None


def circle_spline(radius: float, control_points: int = 64) -> SplineCurve:
    """Periodic cubic spline through ``control_points`` points on a circle, x(θ)."""
    theta = np.linspace(0.0, 2 * np.pi, control_points + 1)
    pts = radius * np.stack([np.cos(theta), np.sin(theta)], axis=1)
    return SplineCurve(pts, parameter=theta, periodic=True)


def ogrid_section(radius: float, cells_core: int, cells_radial: int,
                  core_fraction: float = 0.4, split: str | None = None,
                  control_points: int = 64) -> list[SectionBlock]:
    """O-grid of a disc: a square core of half-side ``core_fraction·radius`` and four
    ring blocks joining it to the circle; no axis singularity.

    Ring blocks index (i radial outward, j counter-clockwise); the core (i along p,
    j along q). Their boundaries are cubic splines (the circle a periodic spline through
    ``control_points`` points), interiors are Coons patches. The node set is invariant
    under rotations by 90° and reflections in the axes and diagonals, so sections of
    perpendicular pipes can share faces (used by the T-junction).

    split: None, "q" (cut every block crossing the line q = 0 there) or "p" (the line
    p = 0); needs ``cells_core`` even.
    """
    n, m = int(cells_core), int(cells_radial)
    if n < 2 or m < 2:
        raise ValueError("an O-grid needs at least 2 core and 2 radial cells")
    if not 0.1 <= core_fraction <= 0.6:
        raise ValueError(f"core_fraction {core_fraction} is outside [0.1, 0.6]")
    c = core_fraction * radius
    circle = circle_spline(radius, control_points)
    line = np.linspace(-c, c, n + 1)
    # core: i along p, j along q
    core = np.stack(np.meshgrid(line, line, indexing="ij"), axis=-1)
    # ring around +p: i radial (inner square side -> arc), j from θ = -45° to 45°
    inner = np.stack([np.full(n + 1, c), line], axis=1)
    outer = circle.sample(n, -0.25 * np.pi, 0.25 * np.pi)
    low = SplineCurve(np.array([inner[0], outer[0]])).sample(m)
    high = SplineCurve(np.array([inner[-1], outer[-1]])).sample(m)
    ring0 = transfinite_patch(inner, outer, low, high)
    if n % 2 == 0:
        ring0[:, n // 2, 1] = 0.0  # the symmetry line, exactly
    # mirror symmetry q -> -q made exact
    ring0 = 0.5 * (ring0 + ring0[:, ::-1] * np.array([1.0, -1.0]))
    rings = [ring0]
    for _ in range(3):
        r = rings[-1]
        rings.append(np.stack([-r[..., 1], r[..., 0]], axis=-1))  # rotate by +90°
    blocks = [SectionBlock("core", core, None)] + [
        SectionBlock(f"ring{r}", rings[r], "imax") for r in range(4)]
    if split is None:
        return blocks
    if split not in ("p", "q"):
        raise ValueError(f"unknown split {split!r}; valid: None, 'p', 'q'")
    if n % 2:
        raise ValueError("splitting an O-grid section needs an even number of core cells")
    h = n // 2
    out = []
    for b in blocks:
        if b.name == "core":
            axis = 1 if split == "q" else 0
            lo, hi = (b.nodes[:, :h + 1], b.nodes[:, h:]) if axis == 1 else (b.nodes[:h + 1], b.nodes[h:])
            out += [SectionBlock(f"core.{split}-", lo, None), SectionBlock(f"core.{split}+", hi, None)]
        elif (split == "q" and b.name in ("ring0", "ring2")) or (split == "p" and b.name in ("ring1", "ring3")):
            first, second = b.nodes[:, :h + 1], b.nodes[:, h:]
            coord = 1 if split == "q" else 0
            neg_first = first[..., coord].mean() < 0
            lo, hi = (first, second) if neg_first else (second, first)
            out += [SectionBlock(f"{b.name}.{split}-", lo, "imax"), SectionBlock(f"{b.name}.{split}+", hi, "imax")]
        else:
            out.append(b)
    return out


def sweep(section_nodes: np.ndarray, cells: int, position) -> np.ndarray:
    """3-D block nodes (ni, nj, cells + 1, 3) from a 2-D section (ni, nj, 2).

    ``position(p, q, t)`` maps section coordinates p, q (shape (ni, nj, 1)) and the
    sweep parameter t ∈ [0, 1] (shape (1, 1, cells + 1)) to a tuple of the three
    physical coordinates. The block is right-handed when (∂x/∂p × ∂x/∂q)·∂x/∂t > 0.
    """
    p = section_nodes[..., 0][..., None]
    q = section_nodes[..., 1][..., None]
    t = np.linspace(0.0, 1.0, cells + 1)[None, None, :]
    x, y, z = position(p, q, t)
    shape = np.broadcast_shapes(np.shape(x), np.shape(y), np.shape(z))
    return np.ascontiguousarray(np.stack([np.broadcast_to(x, shape), np.broadcast_to(y, shape),
                                          np.broadcast_to(z, shape)], axis=-1))
