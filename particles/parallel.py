"""Domain decomposition: the rank layouts, exchange regions, migration and the parallel
DEM (SPEC §1, §5); the MPI calls themselves are in ``particles.comm``.

Each rank owns the particles whose centres lie in its sub-block and integrates them.
Particles within an *exchange band* (the largest diameter plus the Verlet skin) of a
shared boundary are copied to the neighbouring rank, which keeps them as ghosts beyond
its boundary and computes their contacts with its own particles; ghosts are refreshed
every step.  When the neighbour lists are rebuilt (all ranks together, when any
particle anywhere has moved half the skin) particles that have left their sub-block
move to the rank they entered, with the tangential history of their contacts.

Why the answer does not depend on the number of ranks: a pair is always evaluated with
the lower global id first from bitwise-identical inputs (ghosts are exact copies), so
the two ranks that see a boundary pair compute the same force; and every particle sums
its forces in 64-bit fixed point, so the order in which contacts arrive cannot change
the sum (``particles.contact``).  Rebuild times do not enter the result either: a list
only has to hold every pair in contact.

Communication is peer to peer with numpy buffers (``Isend``/``Irecv``), never pickled
objects; rank 0 only takes part in reductions and gathers output.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from . import comm as mpi_comm
from . import contact, neighbours
from .comm import EntryPoints, Exchanger, Tag
from . import walls as walls_mod
from .dem import DEM
from .integrate import kick_drift
from .state import PARTICLE_FIELDS, ParticleState

FLOAT_FIELDS = [k for k, (t, _) in PARTICLE_FIELDS.items() if t is np.float64]
INT_FIELDS = [k for k, (t, _) in PARTICLE_FIELDS.items() if t is np.int64]
KINEMATIC_FIELDS = ("position", "velocity", "angular_velocity")


#: bins of the particle-count histogram along the axis that balanced cuts are set from
BALANCE_BINS = 4096


@dataclass(frozen=True)
class SlabLayout:
    """Sub-blocks that are slabs along a coordinate axis: rank r owns
    cuts[r-1] <= x[axis] < cuts[r] (the outer slabs extend to infinity).

    With ``balance`` the cuts move at every neighbour-list rebuild so that each rank owns
    nearly the same number of particles (``rebalanced``); without it they stay where
    they were set (the paper's fixed equal sub-blocks).  Either way the answer is the
    same, bit for bit: only the work is shared differently."""

    axis: int
    cuts: tuple
    balance: bool = False

    @property
    def n_ranks(self) -> int:
        return len(self.cuts) + 1

    @classmethod
    def equal(cls, lower: float, upper: float, n_ranks: int, axis: int = 0,
              balance: bool = False) -> "SlabLayout":
        """``n_ranks`` equal slabs of [lower, upper] along ``axis`` (the paper's axial blocks)."""
        if not (isinstance(n_ranks, int) and n_ranks >= 1):
            raise ValueError(f"number of sub-blocks = {n_ranks!r} is invalid; allowed: an integer >= 1")
        edges = np.linspace(lower, upper, n_ranks + 1)
        return cls(axis=axis, cuts=tuple(float(c) for c in edges[1:-1]), balance=bool(balance))

    @classmethod
    def grouped(cls, lower: float, upper: float, n_blocks: int, n_ranks: int, axis: int = 0,
                balance: bool = False) -> "SlabLayout":
        """``n_blocks`` equal slabs of [lower, upper] dealt to ``n_ranks`` ranks in
        contiguous groups of nearly equal size."""
        if not (isinstance(n_blocks, int) and n_blocks >= 1):
            raise ValueError(f"sub_blocks = {n_blocks!r} is invalid; allowed: an integer >= 1")
        if not 1 <= n_ranks <= n_blocks:
            raise ValueError(f"{n_ranks} ranks for {n_blocks} sub-blocks: each rank needs at least one "
                             f"sub-block; allowed: 1 to {n_blocks} ranks")
        edges = np.linspace(lower, upper, n_blocks + 1)
        first = [round(r * n_blocks / n_ranks) for r in range(n_ranks + 1)]
        return cls(axis=axis, cuts=tuple(float(edges[b]) for b in first[1:-1]), balance=bool(balance))

    @classmethod
    def drum(cls, drum, n_ranks: int, n_blocks: int | None = None, balance: bool = False) -> "SlabLayout":
        """The drum split into ``n_blocks`` equal axial sub-blocks (the paper's), dealt
        to ``n_ranks`` ranks; with ``balance`` the cuts then follow the particles."""
        axis = np.asarray(drum.axis, float)
        k = int(np.argmax(np.abs(axis)))
        if not np.allclose(np.abs(axis) / np.linalg.norm(axis), np.eye(3)[k]):
            raise ValueError("axial sub-blocks need a drum axis along x, y or z")
        c = float(np.asarray(drum.centre, float)[k])
        return cls.grouped(c - 0.5 * drum.length, c + 0.5 * drum.length,
                           n_ranks if n_blocks is None else n_blocks, n_ranks, axis=k, balance=balance)

    def rebalanced(self, comm, position: np.ndarray, band: float) -> "SlabLayout":
        """The layout with its cuts at the quantiles of the particles' count along the
        axis (collective: every rank passes its owned positions and gets the same cuts).

        The count histogram (``BALANCE_BINS`` bins between the extreme positions) is
        summed over the ranks; each cut then goes where the cumulative count reaches
        r/P of the total.  A cut is kept more than ``band`` from the old cuts on either
        side of it, so that no particle has to move further than a neighbouring rank,
        and the layout stays as it was when a slab would come out thinner than the
        exchange band."""
        if self.n_ranks == 1:
            return self
        x = position[:, self.axis]
        lo, hi = mpi_comm.extent_over_ranks(comm, x)
        if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
            return self
        counts = np.histogram(x, bins=BALANCE_BINS, range=(lo, hi))[0].astype(np.int64)
        total = mpi_comm.sum_array_over_ranks(comm, counts)
        cumulative = np.concatenate([[0], np.cumsum(total)]).astype(np.float64)
        edges = np.linspace(lo, hi, BALANCE_BINS + 1)
        targets = cumulative[-1] * np.arange(1, self.n_ranks) / self.n_ranks
        # the first edge at which the cumulative count reaches each target, linear within its bin
        k = np.searchsorted(cumulative, targets, side="left")
        below = cumulative[k - 1]
        within = np.where(cumulative[k] > below, (targets - below) / (cumulative[k] - below), 1.0)
        wanted = edges[k - 1] + within * (edges[k] - edges[k - 1])
        old = np.concatenate([[-np.inf], self.cuts, [np.inf]])
        cuts = np.clip(wanted, old[:-2] + band, old[2:] - band)
        if np.any(np.diff(cuts) <= band):
            return self
        return SlabLayout(axis=self.axis, cuts=tuple(float(c) for c in cuts), balance=True)

    def owner(self, position: np.ndarray) -> np.ndarray:
        return np.searchsorted(np.asarray(self.cuts), position[:, self.axis], side="right").astype(np.int64)

    def peers(self, rank: int) -> list[int]:
        return [p for p in (rank - 1, rank + 1) if 0 <= p < self.n_ranks]

    def near_boundary(self, rank: int, peer: int, position: np.ndarray, band: float) -> np.ndarray:
        """Rows within ``band`` of the boundary shared with ``peer`` (the exchange region)."""
        x = position[:, self.axis]
        if peer == rank + 1:
            return np.flatnonzero(x >= self.cuts[rank] - band)
        return np.flatnonzero(x < self.cuts[rank - 1] + band)


class GridLayout:
    """Sub-blocks that are blocks of a multi-block grid (a T-junction, a bend, a drum).

    The grid's sub-block groups (``Block.group``) are dealt to the ranks in contiguous
    runs; with more ranks than groups, single blocks are.  A particle belongs to the
    rank of the block its centre lies in (found by the grid's point location); the
    exchange region with a peer is every particle within ``band`` of a face shared with
    one of the peer's blocks (measured to the face's nodes, widened by the face's
    largest cell edge so that no particle near the face between nodes is missed)."""

    def __init__(self, grid, n_ranks: int):
        from scipy.spatial import cKDTree

        import grids
        if not (isinstance(n_ranks, int) and n_ranks >= 1):
            raise ValueError(f"number of ranks = {n_ranks!r} is invalid; allowed: an integer >= 1")
        groups = list(grid.groups.values())
        units = groups if n_ranks <= len(groups) else [(b.name,) for b in grid.blocks]
        if n_ranks > len(units):
            raise ValueError(f"{n_ranks} ranks for a grid of {len(units)} blocks: each rank needs at least "
                             f"one block; allowed: 1 to {len(units)} ranks")
        first = [round(r * len(units) / n_ranks) for r in range(n_ranks + 1)]
        self.rank_of_block = np.empty(len(grid.blocks), np.int64)
        for r in range(n_ranks):
            for unit in units[first[r]:first[r + 1]]:
                for name in unit:
                    self.rank_of_block[grid.block_index(name)] = r
        self._n_ranks = n_ranks
        self.grid = grid
        self.sampler = grids.ParticleSampler(grid)
        # shared faces between ranks: (rank, peer) -> (KD-tree of the face nodes, widening)
        faces: dict[tuple[int, int], list] = {}
        for (bname, fname), c in grid.connections.items():
            r = int(self.rank_of_block[grid.block_index(bname)])
            p = int(self.rank_of_block[grid.block_index(c.neighbour)])
            if r != p:
                faces.setdefault((r, p), []).append(grid.block(bname).face_nodes(fname))
        self._trees = {}
        for key, nodes in faces.items():
            pts = np.concatenate([n.reshape(-1, 3) for n in nodes])
            edge = max(float(np.max(np.linalg.norm(np.diff(n, axis=a), axis=-1)))
                       for n in nodes for a in (0, 1) if n.shape[a] > 1)
            self._trees[key] = (cKDTree(pts), edge)

    @property
    def n_ranks(self) -> int:
        return self._n_ranks

    def owner(self, position: np.ndarray) -> np.ndarray:
        """The rank of the block each centre lies in, −1 outside the grid."""
        loc = self.sampler.locate(position)
        out = np.where(loc.outside, -1, self.rank_of_block[np.maximum(loc.block, 0)])
        return out.astype(np.int64)

    def peers(self, rank: int) -> list[int]:
        return sorted({p for (r, p) in self._trees if r == rank})

    def near_boundary(self, rank: int, peer: int, position: np.ndarray, band: float) -> np.ndarray:
        tree, edge = self._trees[(rank, peer)]
        if len(position) == 0:
            return np.zeros(0, np.int64)
        d, _ = tree.query(position, distance_upper_bound=band + edge)
        return np.flatnonzero(np.isfinite(d))


def _pack(state: ParticleState, rows: np.ndarray):
    f = np.concatenate([getattr(state, k)[rows].reshape(len(rows), PARTICLE_FIELDS[k][1])
                        for k in FLOAT_FIELDS], axis=1)
    i = np.stack([getattr(state, k)[rows] for k in INT_FIELDS], axis=1)
    return np.ascontiguousarray(f), np.ascontiguousarray(i)


def _unpack(f: np.ndarray, i: np.ndarray) -> ParticleState:
    kw, col = {}, 0
    for k in FLOAT_FIELDS:
        width = PARTICLE_FIELDS[k][1]
        kw[k] = f[:, col:col + width] if width == 3 else f[:, col]
        col += width
    for c, k in enumerate(INT_FIELDS):
        kw[k] = i[:, c]
    return ParticleState(**kw)


@njit(cache=True)
def _gather_kinematics(position, velocity, angular_velocity, rows, out):
    for m in range(rows.shape[0]):
        r = rows[m]
        for c in range(3):
            out[m, c] = position[r, c]
            out[m, 3 + c] = velocity[r, c]
            out[m, 6 + c] = angular_velocity[r, c]


@njit(cache=True)
def _scatter_kinematics(data, start, position, velocity, angular_velocity):
    for m in range(data.shape[0]):
        r = start + m
        for c in range(3):
            position[r, c] = data[m, c]
            velocity[r, c] = data[m, 3 + c]
            angular_velocity[r, c] = data[m, 6 + c]


@njit(cache=True)
def _ghost_pairs_last(row_start, neighbour, n_owned, split):
    """Reorder each row of a fresh half list so that its pairs with ghosts come last;
    split[i] is where they start.  Rows of ghosts hold only pairs with ghosts
    (split[i] = row_start[i])."""
    n = row_start.shape[0] - 1
    width = 0
    for i in range(n):
        width = max(width, row_start[i + 1] - row_start[i])
    row = np.empty(width, neighbour.dtype)
    for i in range(n):
        a, b = row_start[i], row_start[i + 1]
        if i >= n_owned:
            split[i] = a
            continue
        m = 0
        for ghosts in range(2):             # owned neighbours first, then the ghosts
            if ghosts:
                split[i] = a + m
            for k in range(a, b):
                if (neighbour[k] >= n_owned) == (ghosts == 1):
                    row[m] = neighbour[k]
                    m += 1
        neighbour[a:b] = row[: b - a]


@njit(cache=True)
def _advance_parallel(n_steps, half_skin2, n_owned, position, velocity, angular_velocity, radius, mass,
                      inertia, species, ids, force_acc, torque_acc, force_quantum, torque_quantum,
                      force_limit, gravity, external_force, external_torque, first_kick, dt, reference,
                      row_start, neighbour, reach, history, touching, kn, kt, cn, ct, mu, mu_roll,
                      wall_row_start, wall_element, wall_history, wall_touching, element_type,
                      element_params, wkn, wkt, wcn, wct, wmu, wmu_roll,
                      ghost_split, peers, send_rows, send_start, recv_start, send_buffer, recv_buffer,
                      requests, statuses, mpi_allreduce, mpi_isend, mpi_irecv, mpi_waitall, comm,
                      mpi_double, mpi_max, tag):
    """Up to ``n_steps`` parallel steps without leaving compiled code: the same
    arithmetic as ``ParallelDEM._python_step`` (kick-drift of the owned particles, the
    largest displacement reduced over the ranks, the ghosts refreshed from the peers,
    contact forces), so the answer is bitwise the same.  While the ghosts are on their
    way the pairs of owned particles and the wall contacts are evaluated; the pairs with
    ghosts (``ghost_split`` onwards in each row) once they have arrived.

    Stops, as every rank does at the same step, when a particle anywhere has moved half
    the skin (or is not finite): the lists must be rebuilt.  Returns (steps taken,
    forces computed for the last step, contacts, wall contacts, forces beyond the limit,
    MPI error code)."""
    empty_f = np.zeros((0, 3))
    empty_o = np.zeros(0)
    local = np.zeros(1)
    worst = np.zeros(1)
    m = n_owned
    kick = first_kick
    nc = 0
    nw = 0
    n_peers = peers.shape[0]
    for step in range(n_steps):
        w = kick_drift(position[:m], velocity[:m], angular_velocity[:m], mass[:m], inertia[:m],
                       force_acc[:m], torque_acc[:m], force_quantum, torque_quantum, gravity,
                       external_force[:m], external_torque[:m], kick, dt, reference)
        kick = dt
        local[0] = w if w == w else np.inf
        err = mpi_allreduce(local.ctypes.data, worst.ctypes.data, 1, mpi_double, mpi_max, comm)
        if err != 0:
            return step + 1, False, nc, nw, 0, err
        if not worst[0] < half_skin2:
            return step + 1, False, nc, nw, 0, 0
        # ghost refresh: the exchange regions' kinematics, one message each way per peer
        nreq = 0
        for k in range(n_peers):
            count = recv_start[k + 1] - recv_start[k]
            if count > 0:
                err |= mpi_irecv(recv_buffer[recv_start[k]:].ctypes.data, 9 * count, mpi_double,
                                 peers[k], tag, comm, requests[nreq:].ctypes.data)
                nreq += 1
        for k in range(n_peers):
            a, b = send_start[k], send_start[k + 1]
            _gather_kinematics(position, velocity, angular_velocity, send_rows[a:b], send_buffer[a:b])
            count = b - a
            if count > 0:
                err |= mpi_isend(send_buffer[send_start[k]:].ctypes.data, 9 * count, mpi_double,
                                 peers[k], tag, comm, requests[nreq:].ctypes.data)
                nreq += 1
        # meanwhile: the pairs among owned particles and the wall contacts
        force_acc[m:] = 0             # forces on ghosts are their owners' business
        torque_acc[m:] = 0
        nc, bad = contact.pair_forces_in_ranges(
            position, velocity, angular_velocity, radius, inertia, species, ids, row_start[:-1], ghost_split,
            neighbour, reach, history, touching, kn, kt, cn, ct, mu, mu_roll, dt, force_acc, torque_acc,
            1.0 / force_quantum, 1.0 / torque_quantum, force_limit, False, empty_f, empty_o)
        nw, bad_w = walls_mod.wall_forces(position, velocity, angular_velocity, radius, inertia, species,
                                          wall_row_start, wall_element, wall_history, wall_touching,
                                          element_type, element_params, wkn, wkt, wcn, wct, wmu, wmu_roll,
                                          dt, force_acc, torque_acc, 1.0 / force_quantum,
                                          1.0 / torque_quantum, force_limit, False, empty_f, empty_o)
        if nreq > 0:
            err |= mpi_waitall(nreq, requests.ctypes.data, statuses.ctypes.data)
        if err != 0:
            return step + 1, False, nc, nw, 0, err
        _scatter_kinematics(recv_buffer, m, position, velocity, angular_velocity)
        # then the pairs with ghosts
        nc_ghost, bad_ghost = contact.pair_forces_in_ranges(
            position, velocity, angular_velocity, radius, inertia, species, ids, ghost_split, row_start[1:],
            neighbour, reach, history, touching, kn, kt, cn, ct, mu, mu_roll, dt, force_acc, torque_acc,
            1.0 / force_quantum, 1.0 / torque_quantum, force_limit, False, empty_f, empty_o)
        nc += nc_ghost
        if bad + bad_w + bad_ghost:
            return step + 1, True, nc, nw, bad + bad_w + bad_ghost, 0
    return n_steps, True, nc, nw, 0, 0


class ParallelDEM(DEM):
    """The DEM on one rank of a domain-decomposed run.

    Every rank is given the same global initial ``state`` and keeps the particles of its
    sub-block.  ``layout`` assigns sub-blocks to ranks (one per rank)."""

    def __init__(self, species, state: ParticleState, layout: SlabLayout, walls=(), dt: float = 1e-5,
                 gravity=(0.0, 0.0, -9.81), skin: float | None = None, comm=None, check_dt: bool = True):
        self.comm = mpi_comm.world() if comm is None else comm
        self.rank = self.comm.Get_rank()
        if layout.n_ranks != self.comm.Get_size():
            raise ValueError(f"the layout has {layout.n_ranks} sub-blocks for {self.comm.Get_size()} ranks; "
                             f"allowed: one sub-block per rank")
        self.layout = layout
        self.peers = layout.peers(self.rank)
        self.exchanger = Exchanger(self.comm, self.peers)
        self.n_global = state.n
        owner = layout.owner(state.position)
        mine = np.flatnonzero(np.where(owner < 0, 0, owner) == self.rank)   # outside: rank 0
        self._ghost_rows: dict[int, np.ndarray] = {}
        self._ghost_slots: dict[int, slice] = {}
        self._max_radius = float(max(s.radius for s in species))
        self._mpi = EntryPoints.available(self.comm)
        self._peer_ranks = np.asarray(self.peers, np.int64)
        if self._mpi is not None:       # one send and one receive per peer and step
            self._requests = np.zeros(2 * len(self.peers), np.int32)
            self._statuses = np.zeros(2 * len(self.peers) * self._mpi.status_bytes, np.uint8)
        super().__init__(species, state.take(mine), walls=walls, dt=dt, gravity=gravity, skin=skin,
                         check_dt=check_dt)

    @property
    def band(self) -> float:
        """Width of the exchange region: the largest diameter plus the skin."""
        return 2.0 * self._max_radius + self.skin

    # -- collective rebuild: migration, exchange regions, lists ----------------
    def rebuild(self, records=None):
        st = self.state
        recs = self._records(records)
        # the ghosts go; the owned particles stay (their forces are summed: acc is zero here)
        n_own = self.n_owned
        owned = st.take(np.arange(n_own))
        # the held external (fluid) forces travel with their particles
        # so do the force sums (zero after a kick; a restored checkpoint's otherwise)
        sums = np.concatenate([self.force_acc[:n_own], self.torque_acc[:n_own]], axis=1)
        held = np.zeros((n_own, 6))
        if self.has_external:
            held = np.concatenate([self.external_force[:n_own], self.external_torque[:n_own]], axis=1)
        # migration: particles that left this sub-block move to the rank they entered,
        # with every contact record that involves them
        if getattr(self.layout, "balance", False):
            self.layout = self.layout.rebalanced(self.comm, owned.position, self.band)
        dest = self.layout.owner(owned.position)
        dest = np.where(dest < 0, self.rank, dest)      # outside every block: stays (an outlet takes it)
        leaving = dest != self.rank
        bad = leaving & ~np.isin(dest, self.peers)
        if np.any(bad):
            p = int(np.flatnonzero(bad)[0])
            raise RuntimeError(f"particle id {int(owned.ids[p])} jumped past a neighbouring sub-block "
                               f"(at {owned.position[p].tolist()}): the sub-blocks are thinner than a step's travel")
        blocks = {}
        for peer in self.peers:
            rows = np.flatnonzero(dest == peer)
            f, i = _pack(owned, rows)
            gone = owned.ids[rows]
            sel = np.isin(recs[0][:, 0], gone) | np.isin(recs[0][:, 1], gone)
            wsel = np.isin(recs[2][:, 0], gone)
            blocks[peer] = (f, i, recs[1][sel], recs[0][sel], recs[3][wsel], recs[2][wsel], held[rows],
                            sums[rows])
        dtypes = (np.float64, np.int64, np.float64, np.int64, np.float64, np.int64, np.float64, np.int64)
        got = self.exchanger.exchange(blocks, dtypes, tag=Tag.MIGRATION)
        parts = [owned.take(np.flatnonzero(~leaving))]
        held_parts = [held[~leaving]]
        sum_parts = [sums[~leaving]]
        extra = []
        for peer in self.peers:
            f, i, h, pr, wh, wk, hf, sf = got[peer]
            parts.append(_unpack(f, i))
            held_parts.append(hf.reshape(-1, 6))
            sum_parts.append(sf.reshape(-1, 6))
            extra.append((pr, h, wk, wh))
        owned = ParticleState.concatenate(parts)
        held = np.concatenate(held_parts)
        sums = np.concatenate(sum_parts)
        recs = tuple(np.concatenate([recs[k]] + [e[k] for e in extra]) for k in range(4))
        # owned particles in space-filling-curve order, for locality
        order = neighbours.spatial_order(owned.position, 4.0 * self._max_radius + self.skin)
        owned.reorder(order)
        held = held[order]
        sums = sums[order]
        # exchange regions: copies of the particles near each shared boundary
        self._ghost_rows = {p: self.layout.near_boundary(self.rank, p, owned.position, self.band)
                            for p in self.peers}
        got = self.exchanger.exchange({p: _pack(owned, self._ghost_rows[p]) for p in self.peers},
                                      (np.float64, np.int64), tag=Tag.GHOSTS)
        parts, start = [owned], owned.n
        for p in self.peers:
            g = _unpack(*got[p])
            parts.append(g)
            self._ghost_slots[p] = slice(start, start + g.n)
            start += g.n
        self.state = ParticleState.concatenate(parts)
        self.n_owned = owned.n
        self.force_acc = np.zeros((self.state.n, 3), np.int64)
        self.torque_acc = np.zeros((self.state.n, 3), np.int64)
        self.force_acc[: owned.n] = sums[:, :3]
        self.torque_acc[: owned.n] = sums[:, 3:]
        if self.has_external:
            self.external_force = np.zeros((self.state.n, 3))
            self.external_torque = np.zeros((self.state.n, 3))
            self.external_force[: owned.n] = held[:, :3]
            self.external_torque[: owned.n] = held[:, 3:]
        # the ghost refresh's buffers, peer after peer, in one array each way
        sizes = [len(self._ghost_rows[p]) for p in self.peers]
        self._send_start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self._recv_start = np.array([0] + [self._ghost_slots[p].stop - owned.n for p in self.peers], np.int64)
        self._send_rows = np.concatenate([self._ghost_rows[p] for p in self.peers] + [np.zeros(0, np.int64)]
                                         ).astype(np.int64)
        self._send_buffer = np.empty((int(self._send_start[-1]), 9))
        self._recv_buffer = np.empty((int(self._recv_start[-1]), 9))
        self._send_buffers = {p: self._send_buffer[self._send_start[k]:self._send_start[k + 1]]
                              for k, p in enumerate(self.peers)}
        self._recv_buffers = {p: self._recv_buffer[self._recv_start[k]:self._recv_start[k + 1]]
                              for k, p in enumerate(self.peers)}
        self._build_lists(recs)

    def _arrange_pairs(self, row_start, neighbour):
        """Pairs with ghosts last in each row: the compiled step evaluates the others
        while the ghosts are on their way."""
        self._ghost_split = np.empty(len(row_start) - 1, np.int64)
        _ghost_pairs_last(row_start, neighbour, self.n_owned, self._ghost_split)

    def _refresh_ghosts(self):
        """Send the exchange regions' new positions, velocities and spins (every step).

        The sizes are fixed between rebuilds, so this is one Isend/Irecv pair per peer
        into buffers allocated at the rebuild."""
        st = self.state
        for p in self.peers:
            _gather_kinematics(st.position, st.velocity, st.angular_velocity, self._ghost_rows[p],
                               self._send_buffers[p])
        self.exchanger.swap(self._send_buffers, self._recv_buffers, Tag.GHOST_REFRESH)
        for p in self.peers:
            _scatter_kinematics(self._recv_buffers[p], self._ghost_slots[p].start,
                                st.position, st.velocity, st.angular_velocity)

    # -- stepping --------------------------------------------------------------
    # ``DEM.step`` drives these two: compiled stretches between the steps that evaluate
    # the external (fluid) forces, which take the Python step.

    def _python_step(self):
        """One step, each phase called from Python (the external forces evaluated at its
        end when the step is a multiple of ``external_interval``)."""
        st = self.state
        m = self.n_owned
        kick = 0.5 * self.dt if self._synchronized else self.dt
        local = kick_drift(st.position[:m], st.velocity[:m], st.angular_velocity[:m], st.mass[:m],
                           st.inertia[:m], self.force_acc[:m], self.torque_acc[:m], self.force_quantum,
                           self.torque_quantum, self.gravity, self.external_force[:m],
                           self.external_torque[:m], kick, self.dt, self._reference)
        self._synchronized = False
        self.step_count += 1
        self.time = self.step_count * self.dt
        if not mpi_comm.max_over_ranks(self.comm, local) < (0.5 * self.skin) ** 2:
            if not np.all(np.isfinite(self.state.position[:m])):
                self._raise_non_finite()
            self.rebuild()
        else:
            self._refresh_ghosts()
        # external (fluid) forces: evaluated every external_interval steps, held in
        # between (and carried along by migrating particles), as in the serial DEM
        self.compute_forces(external=self.step_count % self.external_interval == 0)

    def _advance(self, n: int) -> int:
        """Up to ``n`` steps with the external forces held, in one compiled call where
        the MPI library allows (``comm.EntryPoints``); returns the steps taken."""
        mpi = self._mpi
        if mpi is None:
            for _ in range(n):
                self._python_step()
            return n
        st, t, w = self.state, self.tables, self.walls
        kick = 0.5 * self.dt if self._synchronized else self.dt
        taken, forced, nc, nw, bad, err = _advance_parallel(
            n, (0.5 * self.skin) ** 2, self.n_owned, st.position, st.velocity, st.angular_velocity,
            st.radius, st.mass, st.inertia, st.species, st.ids, self.force_acc, self.torque_acc,
            self.force_quantum, self.torque_quantum, self.force_limit, self.gravity,
            self.external_force, self.external_torque, kick, self.dt, self._reference,
            self._row_start, self._neighbour, self._reach, self._history, self._touching,
            t.kn, t.kt, t.cn, t.ct, t.mu, t.mu_roll,
            self._wall_row_start, self._wall_element, self._wall_history, self._wall_touching,
            w.element_type, w.element_params, t.wall_kn, t.wall_kt, t.wall_cn, t.wall_ct, t.wall_mu,
            t.wall_mu_roll, self._ghost_split, self._peer_ranks, self._send_rows, self._send_start,
            self._recv_start, self._send_buffer, self._recv_buffer, self._requests, self._statuses,
            mpi.allreduce, mpi.isend, mpi.irecv, mpi.waitall, mpi.comm, mpi.double, mpi.max, int(Tag.GHOST_REFRESH))
        if err:
            raise RuntimeError(f"step {self.step_count + taken}: an MPI call of the step loop failed "
                               f"with error code {err}")
        return self._after_advance(taken, forced, nc, nw, bad)

    # -- reading the state across ranks -----------------------------------------
    def gather(self, root: int = 0):
        """The owned particles of every rank on ``root``, sorted by id, with synchronized
        velocities (None elsewhere)."""
        local = self.owned_snapshot()
        m = local.n
        f, i = _pack(local, np.arange(m))
        counts = self.comm.gather(m, root=root)
        if self.rank == root:
            fb = np.empty((sum(counts), f.shape[1])); ib = np.empty((sum(counts), i.shape[1]), np.int64)
        else:
            fb = ib = None
        self.comm.Gatherv(f, (fb, [c * f.shape[1] for c in counts]) if self.rank == root else None, root=root)
        self.comm.Gatherv(i, (ib, [c * i.shape[1] for c in counts]) if self.rank == root else None, root=root)
        if self.rank != root:
            return None
        out = _unpack(fb, ib)
        return out.take(np.argsort(out.ids, kind="stable"))

    def global_count(self) -> int:
        return int(self.comm.allreduce(self.n_owned))
