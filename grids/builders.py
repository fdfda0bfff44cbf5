"""Ready-made multi-block grids: box, drum, straight pipe, pipe bend, T-junction.

Every builder returns a :class:`~grids.MultiBlockGrid`. Cell counts are given per
direction and all multiplied by ``resolution`` (an integer), so ``resolution=2``
halves the spacing everywhere without changing the geometry (the spline control
points do not depend on the resolution): this is what the convergence tests use.
"""
from __future__ import annotations

import numpy as np

from .block import FACE_NAMES, Block, Face
from .generation import ogrid_section, sweep
from .multiblock import MultiBlockGrid

#: the paper's drum: D = 50 mm, L = 90 mm, 0.93 revolutions per second about +x
DRUM_DIAMETER = 0.05
DRUM_LENGTH = 0.09
DRUM_ANGULAR_VELOCITY = 0.93 * 2.0 * np.pi


def _counts(resolution, *counts):
    r = int(resolution)
    if r < 1 or r != resolution:
        raise ValueError(f"resolution must be a positive integer; got {resolution!r}")
    return [int(c) * r for c in counts]


def _faces(default: Face, **given) -> dict[str, Face]:
    return {f: given.get(f, default) for f in FACE_NAMES}


def box(lower=(0.0, 0.0, 0.0), upper=(1.0, 1.0, 1.0), shape=(8, 8, 8), *,
        faces: dict[str, Face] | None = None, resolution: int = 1, name: str = "box") -> MultiBlockGrid:
    """A single Cartesian block; ``shape`` is the number of cells per axis.
    All faces are fixed walls unless ``faces`` says otherwise."""
    nx, ny, nz = _counts(resolution, *shape)
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    axes = [np.linspace(lo[a], hi[a], n + 1) for a, n in enumerate((nx, ny, nz))]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    block = Block(name, nodes, _faces(Face("wall"), **(faces or {})))
    return MultiBlockGrid([block], name=name)


def _section_faces(section_block, wall: Face, end_min: Face, end_max: Face) -> dict[str, Face]:
    faces = {f: Face("connection") for f in FACE_NAMES}
    if section_block.wall_face is not None:
        faces[section_block.wall_face] = wall
    faces["kmin"], faces["kmax"] = end_min, end_max
    return faces


def _along_x(x0: float, x1: float):
    """The sweep position (p, q, t) -> x of a section carried along +x from x0 to x1."""
    def position(p, q, t):
        return x0 + (x1 - x0) * t, p, q
    return position


def drum(diameter: float = DRUM_DIAMETER, length: float = DRUM_LENGTH, axial_blocks: int = 4,
         cells_around: int = 48, cells_radial: int = 6, cells_axial: int = 72,
         angular_velocity: float = DRUM_ANGULAR_VELOCITY, *, core_fraction: float = 0.4,
         resolution: int = 1) -> MultiBlockGrid:
    """Closed horizontal cylinder, axis along x, centred at the origin, rotating about +x.

    Cross-section: an O-grid (square core + four ring blocks, no axis singularity) with
    ``cells_around`` cells around the circumference (a multiple of 4) and
    ``cells_radial`` cells from the core to the wall. Axially it is split into
    ``axial_blocks`` equal sub-blocks (``cells_axial`` must divide evenly); block
    ``s{n}.core``/``s{n}.ring{r}`` belongs to group ``s{n}``. Side and end walls turn
    with the drum: angular velocity (Ω, 0, 0) about the origin.
    """
    around, radial, axial = _counts(resolution, cells_around, cells_radial, cells_axial)
    if around % 4:
        raise ValueError(f"cells_around must be a multiple of 4; got {around}")
    if axial_blocks < 1 or axial % axial_blocks:
        raise ValueError(f"cells_axial ({axial}) must split evenly into {axial_blocks} axial blocks")
    section = ogrid_section(0.5 * diameter, around // 4, radial, core_fraction)
    wall = Face("wall", angular_velocity=(angular_velocity, 0.0, 0.0))
    per_block = axial // axial_blocks
    blocks = []
    for s in range(axial_blocks):
        x0 = -0.5 * length + length * s / axial_blocks
        x1 = -0.5 * length + length * (s + 1) / axial_blocks
        end_min = wall if s == 0 else Face("connection")
        end_max = wall if s == axial_blocks - 1 else Face("connection")
        for sb in section:
            nodes = sweep(sb.nodes, per_block, _along_x(x0, x1))
            blocks.append(Block(f"s{s}.{sb.name}", nodes, _section_faces(sb, wall, end_min, end_max),
                                group=f"s{s}"))
    return MultiBlockGrid(blocks, name="drum")


def pipe(radius: float = 0.01, length: float = 0.1, cells_around: int = 32, cells_radial: int = 4,
         cells_axial: int = 40, *, axial_blocks: int = 1, core_fraction: float = 0.4,
         resolution: int = 1) -> MultiBlockGrid:
    """Straight pipe along +x from x = 0 to ``length``: O-grid section, inlet at x = 0,
    outlet at x = length, fixed wall (for Poiseuille flow)."""
    around, radial, axial = _counts(resolution, cells_around, cells_radial, cells_axial)
    if around % 4 or axial % axial_blocks:
        raise ValueError("cells_around must be a multiple of 4 and cells_axial divide into axial_blocks")
    section = ogrid_section(radius, around // 4, radial, core_fraction)
    per_block = axial // axial_blocks
    blocks = []
    for s in range(axial_blocks):
        x0, x1 = length * s / axial_blocks, length * (s + 1) / axial_blocks
        end_min = Face("inlet") if s == 0 else Face("connection")
        end_max = Face("outlet") if s == axial_blocks - 1 else Face("connection")
        for sb in section:
            nodes = sweep(sb.nodes, per_block, _along_x(x0, x1))
            blocks.append(Block(f"s{s}.{sb.name}", nodes, _section_faces(sb, Face("wall"), end_min, end_max),
                                group=f"s{s}"))
    return MultiBlockGrid(blocks, name="pipe")


def pipe_bend(radius: float = 0.01, bend_radius: float = 0.03, angle: float = 0.5 * np.pi,
              inlet_length: float = 0.02, outlet_length: float = 0.02, cells_around: int = 24,
              cells_radial: int = 4, cells_bend: int = 24, cells_leg: int = 8, *,
              core_fraction: float = 0.4, resolution: int = 1) -> MultiBlockGrid:
    """A pipe bend in the x–y plane: an O-grid section swept around the z axis.

    The centreline is the circle of radius ``bend_radius`` about the z axis from
    (bend_radius, 0, 0) through ``angle``; straight legs of ``inlet_length`` (along +y,
    ending at the bend start) and ``outlet_length`` (tangent at the bend end) are added
    when non-zero. Inlet at the inlet leg's start, outlet at the outlet leg's end.
    """
    around, radial, n_bend, n_leg = _counts(resolution, cells_around, cells_radial, cells_bend, cells_leg)
    if around % 4:
        raise ValueError(f"cells_around must be a multiple of 4; got {around}")
    if radius >= bend_radius:
        raise ValueError("the pipe radius must be smaller than the bend radius")
    section = ogrid_section(radius, around // 4, radial, core_fraction)
    rb = bend_radius
    er = np.array([np.cos(angle), np.sin(angle)])
    ephi = np.array([-np.sin(angle), np.cos(angle)])
    # section coordinates (p, q) -> p along +z, q along the outward radial direction
    segments = []
    if inlet_length > 0:
        segments.append(("inlet", n_leg, lambda p, q, t: (rb + q + 0 * t, -inlet_length * (1 - t) + 0 * p, p + 0 * t)))
    segments.append(("bend", n_bend, lambda p, q, t: ((rb + q) * np.cos(angle * t), (rb + q) * np.sin(angle * t),
                                                      p + 0 * t)))
    if outlet_length > 0:
        segments.append(("outlet", n_leg, lambda p, q, t: (
            (rb + q) * er[0] + outlet_length * t * ephi[0],
            (rb + q) * er[1] + outlet_length * t * ephi[1], p + 0 * t)))
    blocks = []
    for n, (seg, cells, position) in enumerate(segments):
        end_min = Face("inlet") if n == 0 else Face("connection")
        end_max = Face("outlet") if n == len(segments) - 1 else Face("connection")
        for sb in section:
            blocks.append(Block(f"{seg}.{sb.name}", sweep(sb.nodes, cells, position),
                                _section_faces(sb, Face("wall"), end_min, end_max), group=seg))
    return MultiBlockGrid(blocks, name="pipe_bend")


def t_junction(radius: float = 0.01, main_length: float = 0.04, branch_length: float = 0.04,
               cells_around: int = 24, cells_radial: int = 3, cells_arm: int = 16, *,
               core_fraction: float = 0.4, resolution: int = 1) -> MultiBlockGrid:
    """Equal-radius T-junction: main pipe along x from −main_length to +main_length,
    branch along +z from the main axis to z = branch_length, all of ``radius``.

    The two cylinders of equal radius meet on the planes z = ±x, so the domain is cut
    into three mitred pipes: the left arm (x ≤ −max(z, 0)), the right arm
    (x ≥ max(z, 0)) and the branch (z ≥ |x|). Each is an O-grid swept from its open end
    to its mitre, split along the mitre's fold line (8 blocks each, 24 in all); the
    O-grid's symmetry makes the mitre faces of different arms share their nodes.
    Inlet at x = −main_length; outlets at x = +main_length and z = branch_length.
    """
    around, radial, arm = _counts(resolution, cells_around, cells_radial, cells_arm)
    if around % 8:
        raise ValueError(f"cells_around must be a multiple of 8; got {around}")
    if min(main_length, branch_length) < 2 * radius:
        raise ValueError("the arms must be at least two radii long")
    n = around // 4
    main_section = ogrid_section(radius, n, radial, core_fraction, split="q")
    branch_section = ogrid_section(radius, n, radial, core_fraction, split="p")
    wall = Face("wall")
    blocks = []

    def add(prefix, section, position, end_min, end_max, cut_sign_of):
        for sb in section:
            sign = cut_sign_of(sb)
            nodes = sweep(sb.nodes, arm, lambda p, q, t, sign=sign: position(p, q, t, sign))
            blocks.append(Block(f"{prefix}.{sb.name}", nodes, _section_faces(sb, wall, end_min, end_max), group=prefix))

    def upper_q(sb):  # block above q = 0
        return 1.0 if sb.nodes[..., 1].mean() > 0 else 0.0

    def side_p(sb):  # block right of p = 0
        return 1.0 if sb.nodes[..., 0].mean() > 0 else -1.0

    lm, lb = main_length, branch_length
    # main arms: section (p, q) -> (y, z); sweep +x
    add("left", main_section,
        lambda p, q, t, up: (-lm + t * (lm - up * q), p + 0 * t, q + 0 * t),
        Face("inlet"), Face("connection"), upper_q)
    add("right", main_section,
        lambda p, q, t, up: (up * q + t * (lm - up * q), p + 0 * t, q + 0 * t),
        Face("connection"), Face("outlet"), upper_q)
    # branch: section (p, q) -> (x, y); sweep +z from the mitre z = |x|
    add("branch", branch_section,
        lambda p, q, t, side: (p + 0 * t, q + 0 * t, side * p + t * (lb - side * p)),
        Face("connection"), Face("outlet"), side_p)
    return MultiBlockGrid(blocks, name="t_junction")
