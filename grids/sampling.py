"""Point location and interpolation of fluid fields at particles (the hot path).

The paper's procedure (SPEC §3), for a particle at x_p:

1. the grid node x_g nearest to x_p (a KD-tree over all nodes; cold start only);
2. eq. (3): X_p = C_g (x_p − x_g) + X_g, a first guess of the mapped position;
3. refinement: Newton iteration on the trilinear map of the cell containing X_p,
   walking to the neighbouring cell (or, across a connection, block) while the
   solution lies outside the cell, until x(X_p) = x_p to round-off; a walk that leaves
   through a wall, inlet or outlet face reports the point as outside;
4. U = C·u_f, Γ = C·ω and C itself interpolated trilinearly in mapped space at X_p;
   u_f(x_p) = C_p⁻¹ U_p and ω(x_p) = C_p⁻¹ Γ_p.

A plain physical-space interpolation (the same trilinear weights applied to u_f and
ω directly) is kept beside it, ``method="physical"``, for comparison.

In a time loop each particle's block, cell and local coordinates are kept in a
:class:`LocationCache` and reused as the next first guess, so the KD-tree is only
needed for a cold start. Kernels are ``@njit(cache=True)`` loops over contiguous
float64 arrays; Python only orchestrates.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np
from scipy.spatial import cKDTree

from .block import FACE_NAMES
from .fields import NodeFields
from .multiblock import MultiBlockGrid

INSIDE, OUTSIDE, FAILED = 0, 1, 2
#: a point is inside a cell if its local coordinates are within [−EPS, 1 + EPS]
EPS_INSIDE = 1e-10
FACE_BAND = 1e-9          # points this close to a face between two cells take the upper cell
_NEWTON_TOL = 1e-12
_MAX_NEWTON = 25
_MAX_WALK = 200
#: steps a walk may slide along a wall/inlet/outlet face it is pressed against
_MAX_PRESSED = 6
#: nearest nodes tried (in different blocks where they coincide) before a point is declared outside
_CONFIRM_CANDIDATES = 8
_KIND_CODE = {"wall": 0, "connection": 1, "inlet": 2, "outlet": 3}
_CONNECTION = 1
METHODS = ("mapped", "physical")

# per-node record: x (0:3), U (3:6), Γ (6:9), C row-major (9:18)
_REC = 18


class GridArrays(NamedTuple):
    """The arrays of a grid and its fields that the location and interpolation kernels
    read, in one bundle (numba passes a named tuple of arrays as its members)."""

    record: np.ndarray      # (nodes, 18): x, U = C·u_f, Γ = C·ω, C row-major
    physical: np.ndarray    # (nodes, 6): u_f, ω
    dims: np.ndarray        # (blocks, 3) int64: nodes along i, j, k
    offset: np.ndarray      # (blocks,) int64: the block's first node
    kinds: np.ndarray       # (blocks, 6) int64: each face's kind (_KIND_CODE)
    nb_block: np.ndarray    # (blocks, 6) int64: the block across a connection, −1 elsewhere
    nb_perm: np.ndarray     # (blocks, 6, 3, 3) int64: the connection's index permutation
    nb_off: np.ndarray      # (blocks, 6, 3) int64: and offset


# ============================================================================ kernels


@numba.njit(cache=True, inline="always")
def _corner_coefficients(rec, base, si, sj, d):
    """(c0, ..., c7) of x_d(s,t,r) = c0 + c1 s + c2 t + c3 r + c4 st + c5 sr + c6 tr + c7 str
    from the cell's corners (first node ``base``, strides ``si``, ``sj``, 1)."""
    x000 = rec[base, d]
    x100 = rec[base + si, d]
    x010 = rec[base + sj, d]
    x110 = rec[base + si + sj, d]
    x001 = rec[base + 1, d]
    x101 = rec[base + si + 1, d]
    x011 = rec[base + sj + 1, d]
    x111 = rec[base + si + sj + 1, d]
    return (x000, x100 - x000, x010 - x000, x001 - x000, x110 - x100 - x010 + x000, x101 - x100 - x001 + x000,
            x011 - x010 - x001 + x000, x111 - x110 - x101 - x011 + x100 + x010 + x001 - x000)


@numba.njit(cache=True, inline="always")
def trilinear_coefficients(rec, base, si, sj, coef):
    """coef[0..7, d]: the coefficients of x_d (:func:`_corner_coefficients`)."""
    for d in range(3):
        cd = _corner_coefficients(rec, base, si, sj, d)
        for k in range(8):
            coef[k, d] = cd[k]


@numba.njit(cache=True, inline="always")
def _trilinear_map(cd, a, b, c):
    """x_d(a, b, c) from x_d's coefficients ``cd`` (8-tuple)."""
    return (cd[0] + cd[1] * a + cd[2] * b + cd[3] * c + cd[4] * a * b
            + cd[5] * a * c + cd[6] * b * c + cd[7] * a * b * c)


@numba.njit(cache=True, inline="always")
def _jacobian_row(cd, a, b, c):
    """(∂x_d/∂s, ∂x_d/∂t, ∂x_d/∂r) at (a, b, c) from x_d's coefficients ``cd``."""
    return (cd[1] + cd[4] * b + cd[5] * c + cd[7] * b * c, cd[2] + cd[4] * a + cd[6] * c + cd[7] * a * c,
            cd[3] + cd[5] * a + cd[6] * b + cd[7] * a * b)


@numba.njit(cache=True, inline="always")
def _column(coef, d):
    """x_d's coefficients from coef[0..7, d], as an 8-tuple."""
    return (coef[0, d], coef[1, d], coef[2, d], coef[3, d], coef[4, d], coef[5, d], coef[6, d], coef[7, d])


@numba.njit(cache=True, inline="always")
def _map_component(coef, d, a, b, c):
    """x_d(s, t, r) of the cell's trilinear map at (a, b, c)."""
    return _trilinear_map(_column(coef, d), a, b, c)


@numba.njit(cache=True, inline="always")
def _adjugate(a00, a01, a02, a10, a11, a12, a20, a21, a22):
    """adj(A) of a 3×3 matrix, row-major: A⁻¹ = adj(A) / det A."""
    return (a11 * a22 - a12 * a21, a02 * a21 - a01 * a22, a01 * a12 - a02 * a11,
            a12 * a20 - a10 * a22, a00 * a22 - a02 * a20, a02 * a10 - a00 * a12,
            a10 * a21 - a11 * a20, a01 * a20 - a00 * a21, a00 * a11 - a01 * a10)


@numba.njit(cache=True, inline="always")
def _scaled_product(adj, v0, v1, v2, scale):
    """(adj · v) scale, row by row (with scale = 1 / det A: A⁻¹ v)."""
    return ((adj[0] * v0 + adj[1] * v1 + adj[2] * v2) * scale,
            (adj[3] * v0 + adj[4] * v1 + adj[5] * v2) * scale,
            (adj[6] * v0 + adj[7] * v1 + adj[8] * v2) * scale)


@numba.njit(cache=True, inline="always")
def newton(coef, x0, x1, x2, s):
    """Solve the cell's trilinear map x(s) = x_p for s (in place). Returns True when
    converged; stops early (False) when the iterate is clearly outside the cell."""
    for it in range(_MAX_NEWTON):
        a, b, c = s[0], s[1], s[2]
        f0 = _map_component(coef, 0, a, b, c) - x0
        f1 = _map_component(coef, 1, a, b, c) - x1
        f2 = _map_component(coef, 2, a, b, c) - x2
        # the Jacobian, row d = ∇x_d
        j00, j01, j02 = _jacobian_row(_column(coef, 0), a, b, c)
        j10, j11, j12 = _jacobian_row(_column(coef, 1), a, b, c)
        j20, j21, j22 = _jacobian_row(_column(coef, 2), a, b, c)
        adj = _adjugate(j00, j01, j02, j10, j11, j12, j20, j21, j22)
        det = j00 * adj[0] + j10 * adj[1] + j20 * adj[2]    # expanded down the first column
        if det == 0.0:
            return False
        r0, r1, r2 = _scaled_product(adj, f0, f1, f2, 1.0 / det)
        d0, d1, d2 = -r0, -r1, -r2
        s[0] = a + d0
        s[1] = b + d1
        s[2] = c + d2
        step = max(abs(d0), abs(d1), abs(d2))
        if step < _NEWTON_TOL:
            return True
        if it >= 2:
            lo = min(s[0], s[1], s[2])
            hi = max(s[0], s[1], s[2])
            if lo < -0.5 or hi > 1.5:
                return False
        for d in range(3):  # keep the iterate near the cell
            if s[d] < -2.0:
                s[d] = -2.0
            elif s[d] > 3.0:
                s[d] = 3.0
    return False


# Newton for a block of points at once (the coupling's fused update): the points'
# cells' coefficients and the iterates lie in one flat array, field f of lane q at
# f * LANES + q, and each step is one loop over all LANES lanes that LLVM vectorises.
# A lane does what :func:`newton` does for its point, in the same arithmetic, so it
# ends with the same bits; a lane that has converged or given up is left as it is.
LANES = 64
#: the fields of a lane: the point (0:3), its cell's coefficients coef[k, d] at 3 + 3k + d,
#: the iterate s (27:30) and the outcome (30: 0 running, 1 converged, −1 given up)
BLOCK_POINT, BLOCK_COEF, BLOCK_S, BLOCK_STATE, BLOCK_FIELDS = 0, 3, 27, 30, 31


@numba.njit(cache=True, inline="always")
def block_coefficients(rec, base, si, sj, work, q):
    """Lane q's coefficients in ``work`` (:func:`_corner_coefficients`), coef[k, d] at
    field 3 + 3k + d."""
    for d in range(3):
        cd = _corner_coefficients(rec, base, si, sj, d)
        for k in range(8):
            work[(BLOCK_COEF + 3 * k + d) * LANES + q] = cd[k]


@numba.njit(cache=True, inline="always")
def _lane_column(w, q, d):
    """x_d's coefficients of lane q's cell, as an 8-tuple."""
    k = (BLOCK_COEF + d) * LANES + q
    return (w[k], w[k + 3 * LANES], w[k + 6 * LANES], w[k + 9 * LANES], w[k + 12 * LANES], w[k + 15 * LANES],
            w[k + 18 * LANES], w[k + 21 * LANES])


@numba.njit(cache=True, inline="always")
def _clamped(v):
    return -2.0 if v < -2.0 else (3.0 if v > 3.0 else v)


@numba.njit(cache=True, error_model="numpy")
def newton_block(work):
    """:func:`newton` for the running lanes of ``work`` (points, coefficients and start
    filled in; state 0 for a lane to solve, −1 for one to leave), each step for all
    lanes in one vectorised loop, until none runs."""
    for it in range(_MAX_NEWTON):
        running = 0
        for q in range(LANES):
            a = work[(BLOCK_S + 0) * LANES + q]
            b = work[(BLOCK_S + 1) * LANES + q]
            c = work[(BLOCK_S + 2) * LANES + q]
            c0, c1, c2 = _lane_column(work, q, 0), _lane_column(work, q, 1), _lane_column(work, q, 2)
            f0 = _trilinear_map(c0, a, b, c) - work[(BLOCK_POINT + 0) * LANES + q]
            f1 = _trilinear_map(c1, a, b, c) - work[(BLOCK_POINT + 1) * LANES + q]
            f2 = _trilinear_map(c2, a, b, c) - work[(BLOCK_POINT + 2) * LANES + q]
            j00, j01, j02 = _jacobian_row(c0, a, b, c)
            j10, j11, j12 = _jacobian_row(c1, a, b, c)
            j20, j21, j22 = _jacobian_row(c2, a, b, c)
            adj = _adjugate(j00, j01, j02, j10, j11, j12, j20, j21, j22)
            det = j00 * adj[0] + j10 * adj[1] + j20 * adj[2]
            r0, r1, r2 = _scaled_product(adj, f0, f1, f2, 1.0 / det)
            n0 = a + (-r0)
            n1 = b + (-r1)
            n2 = c + (-r2)
            converged = max(abs(r0), abs(r1), abs(r2)) < _NEWTON_TOL
            lo = min(n0, n1, n2)
            hi = max(n0, n1, n2)
            outside = it >= 2 and (lo < -0.5 or hi > 1.5)
            state = work[BLOCK_STATE * LANES + q]
            running_before = state == 0.0
            singular = det == 0.0
            settled = converged or outside
            keep = not running_before or singular
            work[(BLOCK_S + 0) * LANES + q] = a if keep else (n0 if settled else _clamped(n0))
            work[(BLOCK_S + 1) * LANES + q] = b if keep else (n1 if settled else _clamped(n1))
            work[(BLOCK_S + 2) * LANES + q] = c if keep else (n2 if settled else _clamped(n2))
            new_state = state if not running_before else (-1.0 if singular else (
                1.0 if converged else (-1.0 if outside else 0.0)))
            work[BLOCK_STATE * LANES + q] = new_state
            running += new_state == 0.0
        if running == 0:
            return


@numba.njit(cache=True, inline="always")
def _requested_moves(s, move):
    """move[a] = −1, 0 or +1: the neighbouring cell along axis a that local s lies in.
    Returns True when any move is asked for (s is outside the cell)."""
    any_move = False
    for a in range(3):
        if s[a] < -EPS_INSIDE:
            move[a] = -1
            any_move = True
        elif s[a] > 1.0 + EPS_INSIDE:
            move[a] = 1
            any_move = True
        else:
            move[a] = 0
    return any_move


@numba.njit(cache=True, inline="always")
def _against_closed_face(b, cell, s, move, dims, kinds, converged):
    """Does a requested move press against a wall, inlet or outlet face of the block
    (one that is not a connection)? Returns (pressed, outside): outside when Newton
    converged to more than a cell beyond such a face."""
    pressed = False
    for a in range(3):
        if move[a] != 0:
            face = 2 * a + (1 if move[a] > 0 else 0)
            at_face = cell[a] == 0 if move[a] < 0 else cell[a] == dims[b, a] - 2
            if at_face and kinds[b, face] != _CONNECTION:
                pressed = True
                far = s[a] < -1.0 if move[a] < 0 else s[a] > 2.0
                if converged and far:
                    return True, True
    return pressed, False


@numba.njit(cache=True, inline="always")
def _move_within_block(b, cell, s, move, dims):
    """Take every requested move that stays in block b. Returns True if any was taken."""
    moved = False
    for a in range(3):
        if move[a] != 0:
            c = cell[a] + move[a]
            if c >= 0 and c <= dims[b, a] - 2:
                cell[a] = c
                s[a] -= move[a]
                moved = True
    return moved


@numba.njit(cache=True, inline="always")
def _enter_neighbour(b, face, cell, s, nb_perm, nb_off):
    """Map cell and local s (already one cell past the face, in block b's indices) into
    the neighbour's indices by the connection's permutation and offset."""
    v0 = cell[0]
    v1 = cell[1]
    v2 = cell[2]
    t0 = s[0]
    t1 = s[1]
    t2 = s[2]
    for r in range(3):
        flip = 0
        val = nb_off[b, face, r]
        loc = 0.0
        for q in range(3):
            p = nb_perm[b, face, r, q]
            if p != 0:
                vq = v0 if q == 0 else (v1 if q == 1 else v2)
                tq = t0 if q == 0 else (t1 if q == 1 else t2)
                val += p * vq
                if p < 0:
                    flip = 1
                    loc = 1.0 - tq
                else:
                    loc = tq
        cell[r] = val - flip
        s[r] = loc


@numba.njit(cache=True, inline="always")
def _cross_connection(b, cell, s, move, dims, kinds, nb_block, nb_perm, nb_off):
    """Every requested move crosses a block face: take the first that is a connection.
    Returns the neighbour block (cell and s now in its indices), or −1 if none is."""
    for a in range(3):
        if move[a] == 0:
            continue
        face = 2 * a + (1 if move[a] > 0 else 0)
        if kinds[b, face] != _CONNECTION:
            continue
        cell[a] += move[a]
        s[a] -= move[a]
        _enter_neighbour(b, face, cell, s, nb_perm, nb_off)
        nb = nb_block[b, face]
        for r in range(3):  # guard against an inconsistent map
            if cell[r] < 0:
                cell[r] = 0
            elif cell[r] > dims[nb, r] - 2:
                cell[r] = dims[nb, r] - 2
        return nb
    return -1


@numba.njit(cache=True)
def _walk(x0, x1, x2, b, cell, s, grid, coef, move):
    """Locate one point starting from block b, cell (in/out) and local s (in/out).
    Returns (status, block).

    Converged to more than a cell beyond a wall/inlet/outlet face of a boundary cell:
    outside (a near point walks on instead, and outside verdicts are cross-checked from
    other start nodes by the caller). A walk that keeps pressing against such a face
    while sliding along it (far points, whose extended trilinear maps do not converge)
    also ends outside."""
    rec, dims, offset, kinds = grid.record, grid.dims, grid.offset, grid.kinds
    pressed = 0
    for _ in range(_MAX_WALK):
        nj = dims[b, 1]
        nk = dims[b, 2]
        base = offset[b] + (cell[0] * nj + cell[1]) * nk + cell[2]
        trilinear_coefficients(rec, base, nj * nk, nk, coef)
        converged = newton(coef, x0, x1, x2, s)
        if not _requested_moves(s, move):
            return (INSIDE if converged else FAILED), b
        against, outside = _against_closed_face(b, cell, s, move, dims, kinds, converged)
        if outside:
            return OUTSIDE, b
        pressed = pressed + 1 if against else 0
        if pressed > _MAX_PRESSED:
            return OUTSIDE, b
        if _move_within_block(b, cell, s, move, dims):
            continue
        b_next = _cross_connection(b, cell, s, move, dims, kinds, grid.nb_block, grid.nb_perm, grid.nb_off)
        if b_next < 0:
            return OUTSIDE, b
        b = b_next
    return FAILED, b


@numba.njit(cache=True, inline="always")
def _cell_corners(base, si, sj, s):
    """The cell's eight nodes and their trilinear weights at local s, in one order:
    corner (di, dj, dk) is entry 4 di + 2 dj + dk."""
    a, b, c = s[0], s[1], s[2]
    a1, b1, c1 = 1.0 - a, 1.0 - b, 1.0 - c
    weights = (a1 * b1 * c1, a1 * b1 * c, a1 * b * c1, a1 * b * c, a * b1 * c1, a * b1 * c, a * b * c1, a * b * c)
    nodes = (base, base + 1, base + sj, base + sj + 1, base + si, base + si + 1, base + si + sj, base + si + sj + 1)
    return nodes, weights


@numba.njit(cache=True, inline="always")
def _trilinear(values, column, nodes, weights):
    """Σ w_n values[n, column] over the cell's corners, summed in corner order (the
    order fixes the rounding, so every caller gets the same bits)."""
    return (weights[0] * values[nodes[0], column] + weights[1] * values[nodes[1], column]
            + weights[2] * values[nodes[2], column] + weights[3] * values[nodes[3], column]
            + weights[4] * values[nodes[4], column] + weights[5] * values[nodes[5], column]
            + weights[6] * values[nodes[6], column] + weights[7] * values[nodes[7], column])


@numba.njit(cache=True, inline="always")
def interpolate_mapped(rec, base, si, sj, s):
    """U, Γ, C trilinear in mapped space; returns (u, ω) = (C_p⁻¹ U_p, C_p⁻¹ Γ_p), two 3-tuples."""
    n, w = _cell_corners(base, si, sj, s)
    u0, u1, u2 = _trilinear(rec, 3, n, w), _trilinear(rec, 4, n, w), _trilinear(rec, 5, n, w)
    g0, g1, g2 = _trilinear(rec, 6, n, w), _trilinear(rec, 7, n, w), _trilinear(rec, 8, n, w)
    m00, m01, m02 = _trilinear(rec, 9, n, w), _trilinear(rec, 10, n, w), _trilinear(rec, 11, n, w)
    m10, m11, m12 = _trilinear(rec, 12, n, w), _trilinear(rec, 13, n, w), _trilinear(rec, 14, n, w)
    m20, m21, m22 = _trilinear(rec, 15, n, w), _trilinear(rec, 16, n, w), _trilinear(rec, 17, n, w)
    adj = _adjugate(m00, m01, m02, m10, m11, m12, m20, m21, m22)
    inv = 1.0 / (m00 * adj[0] + m01 * adj[3] + m02 * adj[6])   # expanded along the first row
    return _scaled_product(adj, u0, u1, u2, inv), _scaled_product(adj, g0, g1, g2, inv)


@numba.njit(cache=True, inline="always")
def interpolate_physical(phys, base, si, sj, s):
    """u_f and ω trilinear in the cell's isoparametric coordinates (two 3-tuples)."""
    n, w = _cell_corners(base, si, sj, s)
    return ((_trilinear(phys, 0, n, w), _trilinear(phys, 1, n, w), _trilinear(phys, 2, n, w)),
            (_trilinear(phys, 3, n, w), _trilinear(phys, 4, n, w), _trilinear(phys, 5, n, w)))


# The location of one point is split in two: the fast path, Newton from the centre of
# the cached cell, written out in each kernel's loop (numba's inliner reference-counts
# every array handed to an inlined helper: one helper for the whole location more than
# doubled its time), and settle, a call made for the few points the fast path does not
# place.  LOCATED_CLEAR, LOCATED_NEAR_FACE, NOT_IN_CELL: the fast path's outcomes.
LOCATED_CLEAR, LOCATED_NEAR_FACE, NOT_IN_CELL = 0, 1, 2


@numba.njit(cache=True, inline="always")
def fast_path_outcome(converged, s0, s1, s2, c0, c1, c2, last0, last1, last2):
    """The fast path's outcome from Newton's (``converged``, local s) in cell c, whose
    block has cells 0..last along each axis: inside and clear of the FACE_BAND of
    the faces to the neighbouring cells, inside but within the band, or not inside.
    (Scalars: arrays handed to an inlined helper are reference-counted.)"""
    if not converged:
        return NOT_IN_CELL
    lo = min(s0, s1, s2)
    hi = max(s0, s1, s2)
    if not (lo >= -EPS_INSIDE and hi <= 1.0 + EPS_INSIDE):     # (a NaN is not inside)
        return NOT_IN_CELL
    if ((s0 > 1.0 - FACE_BAND and c0 < last0) or (s0 < -FACE_BAND and c0 > 0)
            or (s1 > 1.0 - FACE_BAND and c1 < last1) or (s1 < -FACE_BAND and c1 > 0)
            or (s2 > 1.0 - FACE_BAND and c2 < last2) or (s2 < -FACE_BAND and c2 > 0)):
        return LOCATED_NEAR_FACE
    return LOCATED_CLEAR


@numba.njit(cache=True, error_model="numpy")
def settle(x0, x1, x2, b, c, s, outcome, guess, grid, coef, move):
    """Place a point the fast path did not: walk from the cached local coordinates
    ``guess`` (3,) when it is not in its cached cell, then move a point within
    FACE_BAND of a face between two cells to the upper cell and solve it again from
    that cell's centre.  c and s (in/out) are its cell and local coordinates; returns
    (status, block).

    The answer depends on the point only, never on the cached guess: Newton starts from
    the cell centre, a point within FACE_BAND of a face between two cells of a block
    takes the upper one, and a point the walk has placed is solved again from its cell's
    centre.  (A point within 1e-10 of a face between two *blocks* may still take either
    block.)  The last bits of the mapped coordinates would otherwise depend
    on each particle's history, which differs between runs on different numbers of MPI
    ranks, and the runs would part (chaotically) after a few seconds."""
    rec, dims, offset = grid.record, grid.dims, grid.offset
    st = INSIDE
    resolve = False
    if outcome == NOT_IN_CELL:
        for d in range(3):
            s[d] = guess[d]
        st, b = _walk(x0, x1, x2, b, c, s, grid, coef, move)
        resolve = True
    if st == INSIDE:
        for _ in range(3):
            # a point within FACE_BAND of a face between two cells takes the upper
            # cell, whichever cell its Newton iteration ran in (a band far wider than
            # round-off, so the choice is the same from either side)
            for d in range(3):
                if s[d] > 1.0 - FACE_BAND and c[d] < dims[b, d] - 2:
                    c[d] += 1
                    resolve = True
                elif s[d] < -FACE_BAND and c[d] > 0:
                    c[d] -= 1
                    resolve = True
            if not resolve:
                break
            resolve = False
            nj = dims[b, 1]
            nk = dims[b, 2]
            base = offset[b] + (c[0] * nj + c[1]) * nk + c[2]
            trilinear_coefficients(rec, base, nj * nk, nk, coef)
            for d in range(3):
                s[d] = 0.5
            newton(coef, x0, x1, x2, s)
    return st, b


@numba.njit(cache=True, error_model="numpy")
def _locate_kernel(pos, blk, cell, local, status, grid, method, out_u, out_w):
    """Locate every particle from its cached guess; method 0 mapped, 1 physical,
    −1 locate only. Updates blk, cell, local in place; rows of points not inside are
    NaN.

    Fast path: Newton from the centre of the cached cell; only when the point is not
    clear inside it does :func:`settle` (the walk) run."""
    rec, phys, dims, offset = grid.record, grid.physical, grid.dims, grid.offset
    coef = np.empty((8, 3))
    move = np.empty(3, dtype=np.int64)
    c = np.empty(3, dtype=np.int64)
    s = np.empty(3)
    nan = np.nan
    for p in range(pos.shape[0]):
        b = blk[p]
        if b < 0:
            status[p] = FAILED
            continue
        x0 = pos[p, 0]
        x1 = pos[p, 1]
        x2 = pos[p, 2]
        # the fast path (as in coupling.fluid_coupling.fluid_update_kernel)
        for d in range(3):
            c[d] = cell[p, d]
            s[d] = 0.5
        nj = dims[b, 1]
        nk = dims[b, 2]
        base = offset[b] + (c[0] * nj + c[1]) * nk + c[2]
        trilinear_coefficients(rec, base, nj * nk, nk, coef)
        outcome = fast_path_outcome(newton(coef, x0, x1, x2, s), s[0], s[1], s[2], c[0], c[1], c[2],
                                    dims[b, 0] - 2, nj - 2, nk - 2)
        st = INSIDE
        if outcome != LOCATED_CLEAR:
            st, b = settle(x0, x1, x2, b, c, s, outcome, local[p], grid, coef, move)
            nj = dims[b, 1]
            nk = dims[b, 2]
            base = offset[b] + (c[0] * nj + c[1]) * nk + c[2]
        status[p] = st
        blk[p] = b
        for d in range(3):
            cell[p, d] = c[d]
            local[p, d] = s[d]
        if method < 0:
            continue
        if st != INSIDE:
            for d in range(3):
                out_u[p, d] = nan
                out_w[p, d] = nan
            continue
        if method == 0:
            u, w = interpolate_mapped(rec, base, nj * nk, nk, s)
        else:
            u, w = interpolate_physical(phys, base, nj * nk, nk, s)
        for d in range(3):
            out_u[p, d] = u[d]
            out_w[p, d] = w[d]


@numba.njit(cache=True)
def _first_guess(pos, nearest, rec, dims, offset, blk, cell, local):
    """Eq. (3) from the nearest node g: X_p = C_g (x_p − x_g) + X_g; its cell and local
    coordinates become the start of the walk."""
    for p in range(pos.shape[0]):
        g = nearest[p]
        b = np.searchsorted(offset, g, side="right") - 1
        r = g - offset[b]
        nj = dims[b, 1]
        nk = dims[b, 2]
        ig = r // (nj * nk)
        jg = (r // nk) % nj
        kg = r % nk
        dx0 = pos[p, 0] - rec[g, 0]
        dx1 = pos[p, 1] - rec[g, 1]
        dx2 = pos[p, 2] - rec[g, 2]
        blk[p] = b
        for a in range(3):
            xg = ig if a == 0 else (jg if a == 1 else kg)
            X = rec[g, 9 + 3 * a] * dx0 + rec[g, 10 + 3 * a] * dx1 + rec[g, 11 + 3 * a] * dx2 + xg
            c = int(np.floor(X))
            if c < 0:
                c = 0
            elif c > dims[b, a] - 2:
                c = dims[b, a] - 2
            t = X - c
            if t < -0.5:
                t = -0.5
            elif t > 1.5:
                t = 1.5
            cell[p, a] = c
            local[p, a] = t


# ============================================================================ Python side
@dataclass
class LocationCache:
    """Per-particle location guesses kept between calls (block −1 = unknown).

    Reorder or subset it with the same index as the particle arrays (:meth:`take`)
    when the DEM sorts or migrates particles; new particles join with block −1.
    """

    block: np.ndarray  # (N,) int64
    cell: np.ndarray  # (N, 3) int64
    local: np.ndarray  # (N, 3) float64

    @classmethod
    def cold(cls, n: int) -> LocationCache:
        return cls(np.full(n, -1, dtype=np.int64), np.zeros((n, 3), dtype=np.int64), np.full((n, 3), 0.5))

    def __len__(self):
        return len(self.block)

    def take(self, index) -> LocationCache:
        index = np.asarray(index)
        return LocationCache(np.ascontiguousarray(self.block[index]), np.ascontiguousarray(self.cell[index]),
                             np.ascontiguousarray(self.local[index]))

    def concatenate(self, other: LocationCache) -> LocationCache:
        return LocationCache(np.concatenate([self.block, other.block]), np.concatenate([self.cell, other.cell]),
                             np.concatenate([self.local, other.local]))


@dataclass(frozen=True)
class Location:
    """Where points are: block index, cell (i, j, k), mapped coordinates ξ = cell +
    local (exact for the cell's trilinear map), and which points are outside the grid
    (their other entries are meaningless)."""

    block: np.ndarray
    cell: np.ndarray
    mapped: np.ndarray
    outside: np.ndarray

    @property
    def local(self) -> np.ndarray:
        return self.mapped - self.cell


class ParticleSampler:
    """Locate particles in a multi-block grid and interpolate the fluid there.

    sampler = ParticleSampler(grid, fields)
    u, w, inside = sampler.sample(positions)            # keeps an internal cache
    u, w, inside = sampler.sample(positions, cache)     # or a cache you own
    """

    def __init__(self, grid: MultiBlockGrid, fields: NodeFields | None = None):
        self.grid = grid
        self.fields = fields
        blocks = grid.blocks
        nb = len(blocks)
        self.dims = np.array([b.shape for b in blocks], dtype=np.int64)
        counts = np.prod(self.dims, axis=1)
        self.offset = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        n_nodes = int(counts.sum())
        rec = np.zeros((n_nodes, _REC))
        phys = np.zeros((n_nodes, 6))
        for i, b in enumerate(blocks):
            sl = slice(self.offset[i], self.offset[i] + counts[i])
            rec[sl, 0:3] = b.nodes.reshape(-1, 3)
            rec[sl, 9:18] = b.basis_matrix.reshape(-1, 9)
            if fields is not None:
                rec[sl, 3:6] = fields.contravariant_velocity[i].reshape(-1, 3)
                rec[sl, 6:9] = fields.mapped_vorticity[i].reshape(-1, 3)
                phys[sl, 0:3] = fields.velocity[i].reshape(-1, 3)
                phys[sl, 3:6] = fields.vorticity[i].reshape(-1, 3)
        self._rec = rec
        self._phys = phys
        self.kinds = np.zeros((nb, 6), dtype=np.int64)
        self.nb_block = np.full((nb, 6), -1, dtype=np.int64)
        self.nb_perm = np.zeros((nb, 6, 3, 3), dtype=np.int64)
        self.nb_off = np.zeros((nb, 6, 3), dtype=np.int64)
        for i, b in enumerate(blocks):
            for f, fname in enumerate(FACE_NAMES):
                self.kinds[i, f] = _KIND_CODE[b.faces[fname].kind]
                c = grid.connections.get((b.name, fname))
                if c is not None:
                    self.nb_block[i, f] = grid.block_index(c.neighbour)
                    self.nb_perm[i, f] = c.permutation
                    self.nb_off[i, f] = c.offset
        self.arrays = GridArrays(rec, phys, self.dims, self.offset, self.kinds, self.nb_block, self.nb_perm,
                                 self.nb_off)
        self._tree = cKDTree(rec[:, 0:3])
        self._cache: LocationCache | None = None

    # ------------------------------------------------------------ internals
    def _kernel(self, pos, cache, status, method, out_u, out_w):
        _locate_kernel(pos, cache.block, cache.cell, cache.local, status, self.arrays, method, out_u, out_w)

    def _cold_start(self, pos, cache, index, rank=0):
        if len(index) == 0:
            return
        k = rank + 1
        _, nn = self._tree.query(pos[index], k=k)
        nearest = np.ascontiguousarray(nn if k == 1 else nn[:, rank], dtype=np.int64)
        blk = np.empty(len(index), dtype=np.int64)
        cell = np.empty((len(index), 3), dtype=np.int64)
        local = np.empty((len(index), 3))
        _first_guess(np.ascontiguousarray(pos[index]), nearest, self._rec, self.dims, self.offset, blk, cell, local)
        cache.block[index], cache.cell[index], cache.local[index] = blk, cell, local

    def cold_start(self, positions, cache: LocationCache, rows) -> None:
        """First guesses (KD-tree + eq. 3) for these rows of the cache, in place."""
        self._cold_start(positions, cache, rows)

    def confirm(self, positions, cache: LocationCache, rows, status, method: int):
        """Points of these rows that were not found inside from their cached guess
        (``status`` theirs, INSIDE = 0 excluded), tried again from their nearest nodes
        (coincident nodes of other blocks too).  Returns (status, u_f, ω_f) of the rows;
        those found have their cache rows updated.  ``method``: 0 mapped, 1 physical,
        −1 locate only (u_f, ω_f then meaningless)."""
        rows = np.asarray(rows, dtype=np.int64)
        status = np.array(status, dtype=np.int64)
        out_u = np.full((len(rows), 3), np.nan)
        out_w = np.full((len(rows), 3), np.nan)
        bad = np.arange(len(rows))
        for rank in range(_CONFIRM_CANDIDATES):
            if len(bad) == 0:
                break
            at = rows[bad]
            sub = cache.take(at)
            self._cold_start(positions[at], sub, np.arange(len(at)), rank=rank)
            st = np.empty(len(at), dtype=np.int64)
            su = np.empty((len(at), 3))
            sw = np.empty((len(at), 3))
            _locate_kernel(np.ascontiguousarray(positions[at]), sub.block, sub.cell, sub.local, st, self.arrays,
                           method, su, sw)
            ok = st == INSIDE
            found = at[ok]
            cache.block[found], cache.cell[found], cache.local[found] = sub.block[ok], sub.cell[ok], sub.local[ok]
            status[bad[ok]] = INSIDE
            out_u[bad[ok]], out_w[bad[ok]] = su[ok], sw[ok]
            # a walk that ended outside outranks one that did not settle
            rest = bad[~ok]
            status[rest] = np.minimum(status[rest], st[~ok])
            bad = rest
        return status, out_u, out_w

    @staticmethod
    def warn_unsettled(status, stacklevel: int = 2) -> None:
        """A RuntimeWarning counting the points whose walk did not settle, if any
        (``stacklevel`` as for ``warnings.warn``, counted from the caller)."""
        failed = int(np.count_nonzero(status == FAILED))
        if failed:
            warnings.warn(f"{failed} points could not be located (walk did not settle); reported as outside",
                          RuntimeWarning, stacklevel=stacklevel + 1)

    def _run(self, pos, cache, method):
        pos = np.ascontiguousarray(pos, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"positions must be (N, 3); got {pos.shape}")
        n = len(pos)
        if len(cache) != n:
            raise ValueError(f"the location cache holds {len(cache)} particles; {n} positions were given")
        self._cold_start(pos, cache, np.flatnonzero(cache.block < 0))
        status = np.empty(n, dtype=np.int64)
        out_u = np.empty((n, 3))
        out_w = np.empty((n, 3))
        self._kernel(pos, cache, status, method, out_u, out_w)
        bad = np.flatnonzero(status != INSIDE)
        if len(bad):
            st, su, sw = self.confirm(pos, cache, bad, status[bad], method)
            status[bad] = st
            out_u[bad], out_w[bad] = su, sw
        self.warn_unsettled(status, stacklevel=3)
        return status, out_u, out_w

    def _default_cache(self, n):
        if self._cache is None or len(self._cache) != n:
            self._cache = LocationCache.cold(n)
        return self._cache

    # ------------------------------------------------------------ public
    def locate(self, positions, cache: LocationCache | None = None) -> Location:
        """Block, cell and mapped coordinates of each point; ``outside`` marks points in
        no block. Without a cache this is a cold start (KD-tree + eq. 3)."""
        positions = np.asarray(positions, dtype=np.float64)
        cache = LocationCache.cold(len(positions)) if cache is None else cache
        status, _, _ = self._run(positions, cache, -1)
        return Location(cache.block.copy(), cache.cell.copy(), cache.cell + cache.local, status != INSIDE)

    def sample(self, positions, cache: LocationCache | None = None, method: str = "mapped"):
        """Fluid velocity and vorticity at the particles.

        Returns (fluid_velocity (N, 3), fluid_vorticity (N, 3), inside (N,) bool);
        rows of particles outside the grid are NaN. ``cache`` keeps each particle's
        cell between calls; by default the sampler keeps one for the last N used.
        method: "mapped" (the paper's procedure, default) or "physical".
        """
        if self.fields is None:
            raise ValueError("this sampler has no fields; build it with ParticleSampler(grid, fields)")
        if method not in METHODS:
            raise ValueError(f"unknown interpolation method {method!r}; valid: {', '.join(METHODS)}")
        positions = np.asarray(positions, dtype=np.float64)
        cache = self._default_cache(len(positions)) if cache is None else cache
        status, u, w = self._run(positions, cache, 0 if method == "mapped" else 1)
        return u, w, status == INSIDE

    def mapped_values(self, location: Location):
        """U_p, Γ_p and C_p (N, 3), (N, 3), (N, 3, 3): the trilinear mapped-space
        interpolants at located points (NumPy; for inspection and tests, not the hot
        path). Rows of outside points are NaN."""
        if self.fields is None:
            raise ValueError("this sampler has no fields")
        inside = ~location.outside
        b = np.where(inside, location.block, 0)
        cell = np.where(inside[:, None], location.cell, 0)
        s = np.where(inside[:, None], location.local, 0.0)
        nj, nk = self.dims[b, 1], self.dims[b, 2]
        base = self.offset[b] + (cell[:, 0] * nj + cell[:, 1]) * nk + cell[:, 2]
        acc = np.zeros((len(b), 15))
        for da in (0, 1):
            for db in (0, 1):
                for dc in (0, 1):
                    w = ((s[:, 0] if da else 1 - s[:, 0]) * (s[:, 1] if db else 1 - s[:, 1])
                         * (s[:, 2] if dc else 1 - s[:, 2]))
                    acc += w[:, None] * self._rec[base + da * nj * nk + db * nk + dc, 3:18]
        acc[~inside] = np.nan
        return acc[:, 0:3], acc[:, 3:6], acc[:, 6:15].reshape(-1, 3, 3)
