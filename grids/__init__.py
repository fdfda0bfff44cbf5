"""bfcdem.grids — multi-block boundary-fitted-coordinate (BFC) grids.

Geometry and fluid fields on structured curvilinear blocks, nothing about particles:
blocks and their metrics (C = ∂ξ/∂x), multi-block connectivity and face kinds, grid
generation by cubic splines and transfinite interpolation, node fields (contravariant
velocity U = C·u_f, mapped vorticity Γ = C·ω), point location and batched
interpolation at particles in mapped space, wall triangles for the DEM, triangle
surfaces read from mesh files (STL, OBJ, ...) for mesh walls, meshio I/O.
"""
from . import builders, fields, generation, surfaces, walls
from .block import FACE_KINDS, FACE_NAMES, Block, Face, GridError
from .builders import box, drum, pipe, pipe_bend, t_junction
from .fields import NodeFields
from .multiblock import Connection, MultiBlockGrid
from .sampling import Location, LocationCache, ParticleSampler
from .surfaces import Surface, SurfaceError, box_surface, cylinder_surface, load_surface
from .walls import WallTriangles, boundary_triangles, wall_triangles

__all__ = [
    "FACE_KINDS", "FACE_NAMES", "Block", "Face", "GridError",
    "Connection", "MultiBlockGrid",
    "builders", "box", "drum", "pipe", "pipe_bend", "t_junction",
    "fields", "generation", "walls", "NodeFields",
    "Location", "LocationCache", "ParticleSampler",
    "WallTriangles", "boundary_triangles", "wall_triangles",
    "surfaces", "Surface", "SurfaceError", "box_surface", "cylinder_surface", "load_surface",
]
