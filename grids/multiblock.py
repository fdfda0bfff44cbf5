"""Multi-block grids: blocks joined face to face.

Connections are found by matching coincident faces node by node, in any of the eight
relative orientations of two structured faces. Each connection carries the affine map
of integer node indices from one block to the other, idx_B = P·idx_A + o (P a signed
permutation), which the point-location walk uses to step from a cell of one block
into the adjacent cell of the next.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .block import FACE_AXIS, FACE_KINDS, FACE_NAMES, Block, Face, GridError

#: relative tolerance (to the smallest node spacing on the face) for coincident nodes
MATCH_TOLERANCE = 1e-7


@dataclass(frozen=True)
class Connection:
    """Block ``block`` face ``face`` is joined to ``neighbour`` face ``neighbour_face``.

    ``index_map`` (P, o): node index in the neighbour = P @ (i, j, k) + o, valid for the
    nodes of the shared face and continued across it (one layer out of this block is
    one layer into the neighbour).
    """

    block: str
    face: str
    neighbour: str
    neighbour_face: str
    permutation: np.ndarray  # (3, 3) int64, signed permutation
    offset: np.ndarray  # (3,) int64

    def map_node(self, index) -> np.ndarray:
        return self.permutation @ np.asarray(index, dtype=np.int64) + self.offset

    def map_cell(self, cell) -> np.ndarray:
        """Lower-corner index of the image of cell ``cell`` (of this block's index space)."""
        flip = (self.permutation.sum(axis=1) < 0).astype(np.int64)
        return self.permutation @ np.asarray(cell, dtype=np.int64) + self.offset - flip


def _in_face_axes(face_name: str) -> tuple[int, int, int]:
    axis, _ = FACE_AXIS[face_name]
    a, b = (ax for ax in range(3) if ax != axis)
    return axis, a, b


def _face_spacing(face_nodes: np.ndarray) -> float:
    da = np.linalg.norm(np.diff(face_nodes, axis=0), axis=-1)
    db = np.linalg.norm(np.diff(face_nodes, axis=1), axis=-1)
    return float(min(da.min(), db.min()))


def _orientations(fa_shape, fb_shape):
    """Yield (swap, flip_a, flip_b) such that B's face transformed is indexed like A's."""
    for swap in (False, True):
        shape = fb_shape[::-1] if swap else fb_shape
        if tuple(shape) != tuple(fa_shape):
            continue
        for flip_a in (False, True):
            for flip_b in (False, True):
                yield swap, flip_a, flip_b


def _transform(face_b: np.ndarray, swap: bool, flip_a: bool, flip_b: bool) -> np.ndarray:
    f = np.swapaxes(face_b, 0, 1) if swap else face_b
    if flip_a:
        f = f[::-1]
    if flip_b:
        f = f[:, ::-1]
    return f


def _connection(block_a: Block, face_a: str, block_b: Block, face_b: str,
                swap: bool, flip_a: bool, flip_b: bool) -> Connection:
    """Index map from block A to block B for faces matched with the given orientation."""
    na, a1, a2 = _in_face_axes(face_a)
    nb, b1, b2 = _in_face_axes(face_b)
    shape_a, shape_b = block_a.shape, block_b.shape
    p = np.zeros((3, 3), dtype=np.int64)
    o = np.zeros(3, dtype=np.int64)
    # A's in-face axis a1 (a2) runs along B's axis b1 (b2), or the other way if swapped
    targets = (b2, b1) if swap else (b1, b2)
    for src, dst, flip in ((a1, targets[0], flip_a), (a2, targets[1], flip_b)):
        if flip:
            p[dst, src] = -1
            o[dst] = shape_b[dst] - 1
        else:
            p[dst, src] = 1
    side_a = FACE_AXIS[face_a][1]
    side_b = FACE_AXIS[face_b][1]
    face_index_a = shape_a[na] - 1 if side_a else 0
    face_index_b = shape_b[nb] - 1 if side_b else 0
    out_a = 1 if side_a else -1  # direction out of A across its face
    in_b = -1 if side_b else 1  # direction into B from its face
    p[nb, na] = in_b * out_a
    o[nb] = face_index_b - in_b * out_a * face_index_a
    p.setflags(write=False)
    o.setflags(write=False)
    return Connection(block_a.name, face_a, block_b.name, face_b, p, o)


class MultiBlockGrid:
    """Blocks and their face connectivity.

    Every face of kind ``"connection"`` must coincide node by node with a connection
    face of another block (or another face of the same block); the match is found
    here, and the faces' ``neighbour`` fields are filled in. Faces that nearly but not
    exactly coincide raise :class:`GridError` naming both faces and the distance.
    """

    def __init__(self, blocks, name: str = "grid"):
        blocks = tuple(blocks)
        if not blocks:
            raise GridError("a grid needs at least one block")
        names = [b.name for b in blocks]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise GridError(f"block names must be unique; repeated: {dup}")
        self.name = name
        self._index = {n: i for i, n in enumerate(names)}
        connections = self._match(blocks)
        new_blocks = []
        for b in blocks:
            faces = dict(b.faces)
            for f in FACE_NAMES:
                c = connections.get((b.name, f))
                if c is not None:
                    faces[f] = Face("connection", neighbour=(c.neighbour, c.neighbour_face))
            new_blocks.append(b if faces == dict(b.faces) else b.with_faces(**faces))
        self.blocks: tuple[Block, ...] = tuple(new_blocks)
        self.connections: dict[tuple[str, str], Connection] = connections

    # ------------------------------------------------------------ matching
    @staticmethod
    def _match(blocks) -> dict[tuple[str, str], Connection]:
        open_faces = [(b, f) for b in blocks for f in FACE_NAMES if b.faces[f].kind == "connection"]
        found: dict[tuple[str, str], Connection] = {}
        for block_a, face_a in open_faces:
            if (block_a.name, face_a) in found:
                continue
            nodes_a = block_a.face_nodes(face_a)
            tol = MATCH_TOLERANCE * _face_spacing(nodes_a)
            near_miss = None
            match = None
            for block_b, face_b in open_faces:
                if block_b is block_a and face_b == face_a:
                    continue
                if (block_b.name, face_b) in found:
                    continue
                nodes_b = block_b.face_nodes(face_b)
                for orient in _orientations(nodes_a.shape[:2], nodes_b.shape[:2]):
                    tb = _transform(nodes_b, *orient)
                    corners = np.max(np.linalg.norm(
                        tb[[0, 0, -1, -1], [0, -1, 0, -1]] - nodes_a[[0, 0, -1, -1], [0, -1, 0, -1]], axis=-1))
                    if corners > 0.5 * _face_spacing(nodes_a):
                        continue
                    dist = float(np.max(np.linalg.norm(tb - nodes_a, axis=-1)))
                    if dist <= tol:
                        match = (block_b, face_b, orient)
                        break
                    if near_miss is None or dist < near_miss[2]:
                        near_miss = (block_b.name, face_b, dist)
                if match:
                    break
            if match is None:
                if near_miss is not None:
                    raise GridError(
                        f"face {face_a!r} of block {block_a.name!r} almost matches face "
                        f"{near_miss[1]!r} of block {near_miss[0]!r} but its nodes are up to "
                        f"{near_miss[2]:.3e} apart (tolerance {tol:.3e}); connected faces must "
                        f"share their nodes"
                    )
                raise GridError(
                    f"face {face_a!r} of block {block_a.name!r} is a connection but no other "
                    f"connection face coincides with it"
                )
            block_b, face_b, orient = match
            c_ab = _connection(block_a, face_a, block_b, face_b, *orient)
            # the inverse map, built the same way from B's side
            nodes_b = block_b.face_nodes(face_b)
            back = None
            for orient_b in _orientations(nodes_b.shape[:2], nodes_a.shape[:2]):
                if np.max(np.linalg.norm(_transform(nodes_a, *orient_b) - nodes_b, axis=-1)) <= tol:
                    back = orient_b
                    break
            c_ba = _connection(block_b, face_b, block_a, face_a, *back)
            found[(block_a.name, face_a)] = c_ab
            found[(block_b.name, face_b)] = c_ba
        return found

    # ------------------------------------------------------------ access
    def block(self, name: str) -> Block:
        try:
            return self.blocks[self._index[name]]
        except KeyError:
            raise KeyError(f"no block {name!r}; blocks are {', '.join(self._index)}") from None

    def block_index(self, name: str) -> int:
        return self._index[name]

    @property
    def block_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.blocks)

    @cached_property
    def groups(self) -> dict[str, tuple[str, ...]]:
        """Sub-block (decomposition unit) -> names of its blocks, in block order."""
        out: dict[str, list[str]] = {}
        for b in self.blocks:
            out.setdefault(b.group, []).append(b.name)
        return {g: tuple(v) for g, v in out.items()}

    def faces_of_kind(self, kind: str) -> list[tuple[Block, str, Face]]:
        if kind not in FACE_KINDS:
            raise ValueError(f"unknown face kind {kind!r}; valid kinds are {', '.join(FACE_KINDS)}")
        return [(b, f, b.faces[f]) for b in self.blocks for f in FACE_NAMES if b.faces[f].kind == kind]

    @property
    def n_nodes(self) -> int:
        return sum(int(np.prod(b.shape)) for b in self.blocks)

    @property
    def n_cells(self) -> int:
        return sum(b.n_cells for b in self.blocks)

    @property
    def volume(self) -> float:
        return float(sum(b.cell_volumes.sum() for b in self.blocks))

    @cached_property
    def bounds(self) -> np.ndarray:
        pts = np.concatenate([b.nodes.reshape(-1, 3) for b in self.blocks])
        return np.array([pts.min(axis=0), pts.max(axis=0)])

    def __repr__(self):
        return (f"MultiBlockGrid({self.name!r}, {len(self.blocks)} blocks, "
                f"{self.n_cells} cells, {len(self.connections) // 2} connections)")
