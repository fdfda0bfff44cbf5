"""Mesh walls from files: a triangle mesh (STL, OBJ, anything meshio reads) read and
checked by ``grids.load_surface``, given a rigid motion, as a ``particles.walls.Triangles``
wall.  The script API (:meth:`coupling.Simulation.add_mesh_wall`) and case files'
``[[walls]] type = "mesh"`` both come here."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from grids.surfaces import ORIENTATIONS, Surface, SurfaceError, load_surface
from particles.walls import Triangles

#: how a mesh follows its motion: its triangles move, or only its surface velocity does
#: (exact for a surface of revolution turning about its own axis)
MOVES = ("triangles", "surface")


def moving_wall(surface: Surface, velocity=(0.0, 0.0, 0.0), angular_velocity=(0.0, 0.0, 0.0),
                origin=(0.0, 0.0, 0.0), moves: str = "triangles", name: str = "mesh") -> Triangles:
    """The surface as a wall in rigid motion: velocity v, angular velocity Ω [rad/s] about
    ``origin``; with ``moves = "triangles"`` the triangles follow it, with ``"surface"``
    they stay and only the wall velocity v + Ω × (x − origin) does."""
    if moves not in MOVES:
        raise ValueError(f"moves = {moves!r} is unknown; valid: {', '.join(MOVES)}")
    motion = {}
    for key, value in (("velocity", velocity), ("angular_velocity", angular_velocity), ("origin", origin)):
        a = np.asarray(value, dtype=np.float64).reshape(-1)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise ValueError(f"{key} = {value!r} is invalid; allowed: 3 finite numbers")
        motion[key] = a
    return Triangles(surface.vertices, name=name, moves=moves == "triangles", **motion)


def check_orient(orient, flip, where: str):
    """A ValueError unless ``orient`` is None or one of the orientations, and not given with ``flip``."""
    if orient is not None and orient not in ORIENTATIONS:
        raise ValueError(f"{where}: orient = {orient!r} is unknown; valid: {', '.join(ORIENTATIONS)}")
    if orient is not None and flip:
        raise ValueError(f"{where}: give flip or orient, not both (orient already points the normals)")


def mesh_wall(file, scale: float = 1.0, offset=(0.0, 0.0, 0.0), flip: bool = False, open: bool = False,
              velocity=(0.0, 0.0, 0.0), angular_velocity=(0.0, 0.0, 0.0), origin=(0.0, 0.0, 0.0),
              moves: str = "triangles", name: str | None = None, orient: str | None = None) -> Triangles:
    """The triangle mesh in ``file`` as a wall (see :func:`grids.load_surface` for the
    checks; ``open`` allows edges of one triangle, ``flip`` reverses every normal,
    ``orient`` re-winds a closed mesh "inward" or "outward") in the rigid motion of
    :func:`moving_wall`; ``name`` defaults to the file's stem.  A bad argument or mesh is
    a ValueError naming it."""
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"mesh_wall: scale = {scale!r} is invalid; allowed: a finite number > 0")
    off = np.asarray(offset, dtype=np.float64).reshape(-1)
    if off.shape != (3,) or not np.all(np.isfinite(off)):
        raise ValueError(f"mesh_wall: offset = {offset!r} is invalid; allowed: 3 finite numbers")
    for key, value in (("flip", flip), ("open", open)):
        if not isinstance(value, bool):
            raise ValueError(f"mesh_wall: {key} = {value!r} is invalid; allowed: True or False")
    check_orient(orient, flip, "mesh_wall")
    try:
        surface = load_surface(file, float(scale), off, flip, open, orient)
    except SurfaceError as exc:
        raise SurfaceError(f"mesh_wall: file = {str(file)!r} {exc}") from None
    try:
        return moving_wall(surface, velocity, angular_velocity, origin, moves, name or Path(file).stem)
    except ValueError as exc:
        raise ValueError(f"mesh_wall: {exc}") from None
