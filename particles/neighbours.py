"""Neighbour search for polydisperse beds: per-size-level cell grids + Verlet lists.

A single cell grid sized by the largest diameter (the paper's method, SPEC §4) makes
every small particle scan cells crowded with small particles far beyond its reach:
with a diameter ratio of 4 a small particle scans about 64 times the volume it needs.
Instead the particles are split into size *levels* (radii within a factor
:data:`LEVEL_RATIO` share a level), each level is binned in its own grid with cells
of edge 2 r_max(level) + skin, and a particle searches only its own level and the
levels of *larger* particles, each over the box its own reach needs
(r_i + r_max(level) + skin).  A pair of different levels is thus found once, from its
smaller member, and a pair within a level once, from its lower local index.  The
scheme is the multilevel grid of Ogarko & Luding (2012).

The Verlet half list (CSR: ``row_start``, ``neighbour``) keeps every pair closer
than r_i + r_j + skin and is rebuilt only when some particle has moved more than half
the skin since the last build, so no contact can be missed in between.  Each entry
carries the pair's tangential history; a rebuild carries the history of every pair in
contact over to the new list as records keyed by the pair's global ids (the same
records a migrating particle takes to another rank and a checkpoint stores).  At each
rebuild the particles are renumbered
in cell order so that neighbours sit close in memory.
"""
from __future__ import annotations

import numpy as np
from numba import njit

#: radii within this factor share a level
LEVEL_RATIO = 1.5


def size_levels(radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(level of each particle, largest radius of each level), levels by increasing size."""
    if len(radius) == 0:
        return np.zeros(0, np.int64), np.ones(1)
    unique = np.unique(radius)
    starts = [unique[0]]
    for r in unique[1:]:
        if r > LEVEL_RATIO * starts[-1]:
            starts.append(r)
    starts = np.array(starts)
    level = np.searchsorted(starts, radius, side="right") - 1
    level_rmax = np.array([radius[level == L].max() for L in range(len(starts))])
    return level.astype(np.int64), level_rmax


@njit(cache=True)
def _bin_levels(position, level, n_levels, origin, cell_size, dims, level_cell_offset):
    """Counting sort of particles into the cells of their level's grid.

    Returns (cell of each particle (global cell number), cell_start, cell_particles)."""
    n = position.shape[0]
    n_cells = level_cell_offset[n_levels]
    cell_of = np.empty(n, np.int64)
    count = np.zeros(n_cells + 1, np.int64)
    for p in range(n):
        L = level[p]
        h = cell_size[L]
        ix = int((position[p, 0] - origin[0]) / h)
        iy = int((position[p, 1] - origin[1]) / h)
        iz = int((position[p, 2] - origin[2]) / h)
        ix = min(max(ix, 0), dims[L, 0] - 1)
        iy = min(max(iy, 0), dims[L, 1] - 1)
        iz = min(max(iz, 0), dims[L, 2] - 1)
        c = level_cell_offset[L] + (ix * dims[L, 1] + iy) * dims[L, 2] + iz
        cell_of[p] = c
        count[c + 1] += 1
    for c in range(n_cells):
        count[c + 1] += count[c]
    cell_start = count.copy()
    fill = count[:n_cells].copy()
    cell_particles = np.empty(n, np.int64)
    for p in range(n):
        c = cell_of[p]
        cell_particles[fill[c]] = p
        fill[c] += 1
    return cell_of, cell_start, cell_particles


@njit(cache=True)
def _search(position, radius, level, n_levels, level_rmax, origin, cell_size, dims,
            level_cell_offset, cell_start, cell_particles, skin, capacity, n_owned):
    """Half Verlet list in CSR form, with an overflow flag.  Particles from ``n_owned``
    on are ghosts (copies of another rank's particles): ghost–ghost pairs are skipped."""
    n = position.shape[0]
    row_start = np.empty(n + 1, np.int64)
    neighbour = np.empty(capacity, np.int32)
    pos = 0
    overflow = False
    for i in range(n):
        row_start[i] = pos
        if overflow:
            continue
        xi = position[i, 0]
        yi = position[i, 1]
        zi = position[i, 2]
        ri = radius[i]
        Li = level[i]
        for L in range(Li, n_levels):
            h = cell_size[L]
            reach = ri + level_rmax[L] + skin
            x0 = max(int((xi - reach - origin[0]) / h), 0)
            x1 = min(int((xi + reach - origin[0]) / h), dims[L, 0] - 1)
            y0 = max(int((yi - reach - origin[1]) / h), 0)
            y1 = min(int((yi + reach - origin[1]) / h), dims[L, 1] - 1)
            z0 = max(int((zi - reach - origin[2]) / h), 0)
            z1 = min(int((zi + reach - origin[2]) / h), dims[L, 2] - 1)
            base = level_cell_offset[L]
            # within its own level a particle scans only the cells at or after its own
            # in linear order (a pair of cells is then scanned once, from its first cell)
            same = L == Li
            ixo = min(max(int((xi - origin[0]) / h), 0), dims[L, 0] - 1)
            iyo = min(max(int((yi - origin[1]) / h), 0), dims[L, 1] - 1)
            izo = min(max(int((zi - origin[2]) / h), 0), dims[L, 2] - 1)
            own = base + (ixo * dims[L, 1] + iyo) * dims[L, 2] + izo
            xa = max(x0, ixo) if same else x0
            for ix in range(xa, x1 + 1):
                ya = max(y0, iyo) if (same and ix == ixo) else y0
                for iy in range(ya, y1 + 1):
                    za = max(z0, izo) if (same and ix == ixo and iy == iyo) else z0
                    c0 = base + (ix * dims[L, 1] + iy) * dims[L, 2]
                    for c in range(c0 + za, c0 + z1 + 1):
                        for s in range(cell_start[c], cell_start[c + 1]):
                            j = cell_particles[s]
                            if same and c == own and j <= i:
                                continue
                            if i >= n_owned and j >= n_owned:
                                continue
                            dx = position[j, 0] - xi
                            dy = position[j, 1] - yi
                            dz = position[j, 2] - zi
                            cut = ri + radius[j] + skin
                            if dx * dx + dy * dy + dz * dz < cut * cut:
                                if pos >= capacity:
                                    overflow = True
                                    break
                                neighbour[pos] = j
                                pos += 1
    row_start[n] = pos
    return row_start, neighbour, overflow


@njit(cache=True)
def rows_by_lower_id(row_start, neighbour, ids):
    """The same half list with every pair in the row of its lower-id particle: the pair
    kernel evaluates a pair with A the lower id, and finds it as the entry's row
    without looking the ids up (a random load per contact, 11 % of the pair kernel at
    100,000 particles).  Each row keeps the order in which the search found its pairs."""
    n = row_start.shape[0] - 1
    start = np.zeros(n + 1, np.int64)
    for i in range(n):
        for k in range(row_start[i], row_start[i + 1]):
            j = neighbour[k]
            start[(i if ids[i] < ids[j] else j) + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:n].copy()
    out = np.empty_like(neighbour)
    for i in range(n):
        for k in range(row_start[i], row_start[i + 1]):
            j = neighbour[k]
            if ids[i] < ids[j]:
                out[fill[i]] = j
                fill[i] += 1
            else:
                out[fill[j]] = i
                fill[j] += 1
    return start, out


@njit(cache=True)
def count_touching(row_start, neighbour, touching, ids, n_owned):
    """The pairs of the list in contact, each once over all ranks: a pair of an owned
    particle and a ghost counts on the rank that owns its lower-id member."""
    count = 0
    for i in range(row_start.shape[0] - 1):
        for k in range(row_start[i], row_start[i + 1]):
            if touching[k]:
                j = neighbour[k]
                lower = i if ids[i] < ids[j] else j
                if lower < n_owned:
                    count += 1
    return count


@njit(cache=True)
def touching_entries(row_start, touching):
    """(row, entry) of every entry of a CSR list that is in contact, in list order."""
    n = row_start.shape[0] - 1
    count = 0
    for k in range(row_start[n]):
        if touching[k]:
            count += 1
    rows = np.empty(count, np.int64)
    entries = np.empty(count, np.int64)
    t = 0
    for i in range(n):
        for k in range(row_start[i], row_start[i + 1]):
            if touching[k]:
                rows[t] = i
                entries[t] = k
                t += 1
    return rows, entries


def touching_records(pairs, ids):
    """The pairs in contact as records keyed by global ids: (pairs (T, 2) with the lower
    id first, history (T, 3) in the lower id's frame).  Records survive renumbering,
    migration between ranks and checkpoints."""
    rows, entries = touching_entries(pairs.row_start, pairs.touching)
    a = ids[rows]
    b = ids[pairs.neighbour[entries]]
    keys = np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1).astype(np.int64).reshape(-1, 2)
    return keys, pairs.history[entries].reshape(-1, 3)


@njit(cache=True)
def restore_records(pairs, hist, index_of_id, row_start, neighbour, history, touching):
    """Put contact records back into a list.  ``index_of_id[gid]`` is the particle's
    local index (−1 if it is not here); records whose pair is not in the list are
    dropped (the pair has parted by more than the skin).  Returns how many were kept."""
    kept = 0
    n_map = index_of_id.shape[0]
    for t in range(pairs.shape[0]):
        if pairs[t, 0] >= n_map or pairs[t, 1] >= n_map:
            continue
        a = index_of_id[pairs[t, 0]]
        b = index_of_id[pairs[t, 1]]
        if a < 0 or b < 0:
            continue
        found = -1
        for k in range(row_start[a], row_start[a + 1]):
            if neighbour[k] == b:
                found = k
                break
        if found < 0:
            for k in range(row_start[b], row_start[b + 1]):
                if neighbour[k] == a:
                    found = k
                    break
        if found >= 0:
            touching[found] = 1
            history[found, 0] = hist[t, 0]
            history[found, 1] = hist[t, 1]
            history[found, 2] = hist[t, 2]
            kept += 1
    return kept


def index_of_ids(ids: np.ndarray, size: int | None = None) -> np.ndarray:
    """Dense map global id → local index (−1 where absent)."""
    size = int(ids.max()) + 1 if size is None and len(ids) else (size or 0)
    out = np.full(size, -1, np.int64)
    out[ids] = np.arange(len(ids))
    return out


@njit(cache=True)
def _spread_bits(v):
    """The low 21 bits of v spread to every third bit (for a 3-D Morton key)."""
    v &= 0x1FFFFF
    v = (v | (v << 32)) & 0x1F00000000FFFF
    v = (v | (v << 16)) & 0x1F0000FF0000FF
    v = (v | (v << 8)) & 0x100F00F00F00F00F
    v = (v | (v << 4)) & 0x10C30C30C30C30C3
    v = (v | (v << 2)) & 0x1249249249249249
    return v


@njit(cache=True)
def morton_order_keys(position, origin, cell_size):
    """Z-order (Morton) keys of the cells of edge ``cell_size`` holding the particles:
    sorting by them keeps particles that are near in space near in memory along all
    three axes (a linear cell order does so along one only)."""
    n = position.shape[0]
    keys = np.empty(n, np.int64)
    for p in range(n):
        ix = np.int64(max((position[p, 0] - origin[0]) / cell_size, 0.0))
        iy = np.int64(max((position[p, 1] - origin[1]) / cell_size, 0.0))
        iz = np.int64(max((position[p, 2] - origin[2]) / cell_size, 0.0))
        keys[p] = _spread_bits(ix) | (_spread_bits(iy) << 1) | (_spread_bits(iz) << 2)
    return keys


def spatial_order(position: np.ndarray, cell_size: float) -> np.ndarray:
    """A permutation putting particles in Morton order of cells of ``cell_size``."""
    if len(position) == 0:
        return np.zeros(0, np.int64)
    keys = morton_order_keys(position, position.min(axis=0), cell_size)
    return np.argsort(keys, kind="stable")


def renumbering_order(position: np.ndarray, max_radius: float) -> np.ndarray:
    """The order a rebuild renumbers particles in: Morton order of cells one largest
    diameter wide.  Cells that small order the particles within a neighbour cell too,
    so a particle's contacts lie a few rows away: with cells two diameters wide (about
    90 particles of a dense bed in arbitrary order) the pair kernel of a 100,000-particle
    bed, whose data outgrow the core's cache, took about 8 % longer."""
    return spatial_order(position, 2.0 * max_radius if max_radius > 0.0 else 1.0)


#: a level's cell grid has at most max(MIN_CELL_CAP, CELLS_PER_PARTICLE · N) cells: a
#: sparse bed (or one blown apart) gets larger cells instead of a grid that does not fit
#: in memory (any cell at least 2 r_max + skin wide finds every pair)
MIN_CELL_CAP = 1 << 21
CELLS_PER_PARTICLE = 8


def _capped_dims(extent, cell_size, cap):
    """Cells per axis of each level's grid over ``extent``; ``cell_size`` (per level) is
    enlarged in place where the grid would hold more than ``cap`` cells."""
    for L in range(len(cell_size)):
        while np.prod(np.floor(extent / cell_size[L]) + 1.0) > cap:
            cell_size[L] *= 1.25
    return np.maximum((extent[None, :] / cell_size[:, None]).astype(np.int64) + 1, 1)


class CellGrids:
    """The per-level cell grids of one build (kept for the cell-order renumbering)."""

    def __init__(self, position: np.ndarray, radius: np.ndarray, skin: float):
        self.level, self.level_rmax = size_levels(radius)
        self.n_levels = len(self.level_rmax)
        self.cell_size = 2.0 * self.level_rmax + skin
        if len(position):
            lo = position.min(axis=0) - 1e-12
            hi = position.max(axis=0)
        else:
            lo = np.zeros(3)
            hi = np.zeros(3)
        self.origin = lo
        extent = np.maximum(hi - lo, 0.0)
        self.dims = _capped_dims(extent, self.cell_size, max(MIN_CELL_CAP, CELLS_PER_PARTICLE * len(position)))
        counts = self.dims.prod(axis=1)
        self.level_cell_offset = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.cell_of, self.cell_start, self.cell_particles = _bin_levels(
            position, self.level, self.n_levels, self.origin, self.cell_size, self.dims,
            self.level_cell_offset)


def build_half_list(position: np.ndarray, radius: np.ndarray, skin: float,
                    capacity_hint: int = 0, grids: CellGrids | None = None, n_owned: int | None = None):
    """(row_start, neighbour, grids): every pair closer than r_i + r_j + skin, once
    (rows from ``n_owned`` on are ghosts; pairs of two ghosts are left out)."""
    if grids is None:
        grids = CellGrids(position, radius, skin)
    capacity = max(capacity_hint, 8 * len(position), 64)
    while True:
        row_start, neighbour, overflow = _search(
            position, radius, grids.level, grids.n_levels, grids.level_rmax, grids.origin,
            grids.cell_size, grids.dims, grids.level_cell_offset, grids.cell_start,
            grids.cell_particles, skin, capacity, len(position) if n_owned is None else n_owned)
        if not overflow:
            return row_start, neighbour[: row_start[-1]].copy(), grids
        capacity *= 2


def brute_force_pairs(position: np.ndarray, radius: np.ndarray, cutoff_extra: float = 0.0):
    """All pairs (i < j) with |x_i − x_j| < r_i + r_j + cutoff_extra, by O(N²) search."""
    from scipy.spatial.distance import pdist, squareform
    d = squareform(pdist(position))
    cut = radius[:, None] + radius[None, :] + cutoff_extra
    i, j = np.nonzero(np.triu(d < cut, k=1))
    return np.stack([i, j], axis=1)


def list_pairs(row_start: np.ndarray, neighbour: np.ndarray) -> np.ndarray:
    """The half list as (i, j) pairs with i < j."""
    rows = np.repeat(np.arange(len(row_start) - 1), np.diff(row_start))
    pairs = np.stack([rows, neighbour.astype(np.int64)], axis=1)
    return np.sort(pairs, axis=1)

