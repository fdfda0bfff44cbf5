"""Reading and writing grids and node fields (all meshio contact is here).

Format: one VTU file (binary, opens in ParaView) holding all blocks as one
unstructured hexahedral mesh — every block's nodes in turn (nodes shared by two
blocks appear once per block, so each block is reproduced exactly), point data
``block`` and ``ijk``, cell data ``block``, and the node fields
``fluid_velocity``, ``vorticity``, ``contravariant_velocity``, ``mapped_vorticity``,
``basis_matrix`` (9 components, row-major) and ``jacobian``. meshio's VTU writer
drops string metadata, so block names, groups and face kinds/motions go in a small
JSON file beside it, ``<name>.grid.json``.
"""
from __future__ import annotations

import json
from pathlib import Path

import meshio
import numpy as np

from .block import FACE_NAMES, Block, Face
from .fields import NodeFields
from .multiblock import MultiBlockGrid

# VTK hexahedron corner order as (di, dj, dk)
_HEX_CORNERS = ((0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1))
FORMAT_VERSION = 1


def metadata_path(path) -> Path:
    path = Path(path)
    return path.with_name(path.stem + ".grid.json")


def _face_record(face: Face) -> dict:
    rec = {"kind": face.kind}
    if face.kind == "wall":
        rec.update(velocity=face.velocity.tolist(), angular_velocity=face.angular_velocity.tolist(),
                   origin=face.origin.tolist())
    return rec


def write(path, grid: MultiBlockGrid, fields: NodeFields | None = None) -> Path:
    """Write ``grid`` (and ``fields``) to ``path`` (.vtu) and its ``.grid.json``."""
    path = Path(path)
    if path.suffix != ".vtu":
        raise ValueError(f"grids.io writes VTU; give a path ending in .vtu, not {path.name!r}")
    points, block_id, ijk, hexes, cell_block = [], [], [], [], []
    offset = 0
    for b_index, b in enumerate(grid.blocks):
        ni, nj, nk = b.shape
        points.append(b.nodes.reshape(-1, 3))
        idx = np.stack(np.meshgrid(np.arange(ni), np.arange(nj), np.arange(nk), indexing="ij"), axis=-1)
        ijk.append(idx.reshape(-1, 3))
        block_id.append(np.full(ni * nj * nk, b_index))
        node = np.arange(ni * nj * nk).reshape(ni, nj, nk) + offset
        ci, cj, ck = b.cell_shape
        hexes.append(np.stack([node[di:di + ci, dj:dj + cj, dk:dk + ck].reshape(-1)
                               for di, dj, dk in _HEX_CORNERS], axis=1))
        cell_block.append(np.full(b.n_cells, b_index))
        offset += ni * nj * nk
    point_data = {
        "block": np.concatenate(block_id).astype(np.int32),
        "ijk": np.concatenate(ijk).astype(np.int32),
        "basis_matrix": np.concatenate([b.basis_matrix.reshape(-1, 9) for b in grid.blocks]),
        "jacobian": np.concatenate([b.jacobian.reshape(-1) for b in grid.blocks]),
    }
    if fields is not None:
        if fields.grid is not grid:
            raise ValueError("the fields belong to a different grid")
        for name, arrays in (("fluid_velocity", fields.velocity), ("vorticity", fields.vorticity),
                             ("contravariant_velocity", fields.contravariant_velocity),
                             ("mapped_vorticity", fields.mapped_vorticity)):
            point_data[name] = np.concatenate([a.reshape(-1, 3) for a in arrays])
    mesh = meshio.Mesh(np.concatenate(points), [("hexahedron", np.concatenate(hexes))],
                       point_data=point_data, cell_data={"block": [np.concatenate(cell_block).astype(np.int32)]})
    mesh.write(path, file_format="vtu", binary=True)
    meta = {
        "format": "bfcdem.grids", "version": FORMAT_VERSION, "name": grid.name,
        "fields": fields is not None,
        "blocks": [{"name": b.name, "group": b.group, "shape": list(b.shape),
                    "faces": {f: _face_record(b.faces[f]) for f in FACE_NAMES}} for b in grid.blocks],
    }
    metadata_path(path).write_text(json.dumps(meta, indent=1))
    return path


def read(path) -> tuple[MultiBlockGrid, NodeFields | None]:
    """Read a grid written by :func:`write`; returns (grid, fields or None)."""
    path = Path(path)
    meta = json.loads(metadata_path(path).read_text())
    if meta.get("format") != "bfcdem.grids":
        raise ValueError(f"{metadata_path(path)} is not a bfcdem grid description")
    mesh = meshio.read(path)
    block_id = mesh.point_data["block"]
    ijk = mesh.point_data["ijk"]
    blocks, rows = [], []
    for b_index, rec in enumerate(meta["blocks"]):
        shape = tuple(rec["shape"])
        sel = np.flatnonzero(block_id == b_index)
        if len(sel) != int(np.prod(shape)):
            raise ValueError(f"{path}: block {rec['name']!r} has {len(sel)} points; expected {np.prod(shape)}")
        order = np.ravel_multi_index(tuple(ijk[sel].T), shape)
        row = np.empty(len(sel), dtype=np.int64)
        row[order] = sel
        rows.append(row)
        nodes = mesh.points[row].reshape(*shape, 3)
        faces = {}
        for f in FACE_NAMES:
            fr = dict(rec["faces"][f])
            kind = fr.pop("kind")
            faces[f] = Face(kind, **{k: np.array(v) for k, v in fr.items()})
        blocks.append(Block(rec["name"], nodes, faces, rec["group"]))
    grid = MultiBlockGrid(blocks, name=meta["name"])
    fields = None
    if meta["fields"]:
        pairs = list(zip(rows, grid.blocks, strict=True))
        vel = [mesh.point_data["fluid_velocity"][r].reshape(*b.shape, 3) for r, b in pairs]
        vor = [mesh.point_data["vorticity"][r].reshape(*b.shape, 3) for r, b in pairs]
        fields = NodeFields(grid, tuple(vel), tuple(vor))
    return grid, fields


def read_triangles(path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The points and triangles of any mesh file meshio reads (the triangle cells of
    every cell block, in file order), and the names of the other cell types it holds."""
    import warnings
    with warnings.catch_warnings():       # (meshio's STL reader warns while it guesses ascii or binary)
        warnings.simplefilter("ignore", RuntimeWarning)
        mesh = meshio.read(path)
    triangles = [c.data for c in mesh.cells if c.type == "triangle"]
    others = sorted({c.type for c in mesh.cells if c.type != "triangle"})
    tri = np.concatenate(triangles).astype(np.int64) if triangles else np.zeros((0, 3), np.int64)
    return np.asarray(mesh.points, np.float64).reshape(-1, 3), tri, others


def write_triangles(path, points: np.ndarray, triangles: np.ndarray, binary: bool = True) -> Path:
    """A triangle surface to ``path`` in the format its suffix names (.stl: binary unless
    ``binary`` is false)."""
    path = Path(path)
    kwargs = {"binary": binary} if path.suffix.lower() == ".stl" else {}
    meshio.write_points_cells(path, np.asarray(points, np.float64), [("triangle", np.asarray(triangles))], **kwargs)
    return path
