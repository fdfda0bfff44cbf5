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
from typing import Protocol

import numpy as np

from . import comm as mpi_comm
from . import huge_pages, neighbours
from .bundles import Exchange
from .comm import EntryPoints, Exchanger, Tag
from .dem import DEM, sum_rows
from .laws import DEFAULT_LAW
from .state import PARTICLE_FIELDS, ContactRecords, ParticleState
from .step import gather_kinematics, scatter_kinematics

FLOAT_FIELDS = [k for k, (t, _) in PARTICLE_FIELDS.items() if t is np.float64]
INT_FIELDS = [k for k, (t, _) in PARTICLE_FIELDS.items() if t is np.int64]


class Layout(Protocol):
    """How sub-blocks are laid out over the ranks (``SlabLayout``, ``GridLayout``)."""

    balance: bool       # whether the layout follows the particles at each rebuild

    @property
    def n_ranks(self) -> int: ...

    def owner(self, position: np.ndarray) -> np.ndarray:
        """The rank owning each position (−1 outside every sub-block)."""

    def peers(self, rank: int) -> list[int]:
        """The ranks that share a boundary with ``rank``."""

    def near_boundary(self, rank: int, peer: int, position: np.ndarray, band: float) -> np.ndarray:
        """Rows within ``band`` of the boundary ``rank`` shares with ``peer``."""

    def rebalanced(self, comm, position: np.ndarray, band: float) -> Layout:
        """The layout for the particles now (collective); ``self`` when it stays."""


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
              balance: bool = False) -> SlabLayout:
        """``n_ranks`` equal slabs of [lower, upper] along ``axis`` (the paper's axial blocks)."""
        if not (isinstance(n_ranks, int) and n_ranks >= 1):
            raise ValueError(f"number of sub-blocks = {n_ranks!r} is invalid; allowed: an integer >= 1")
        edges = np.linspace(lower, upper, n_ranks + 1)
        return cls(axis=axis, cuts=tuple(float(c) for c in edges[1:-1]), balance=bool(balance))

    @classmethod
    def grouped(cls, lower: float, upper: float, n_blocks: int, n_ranks: int, axis: int = 0,
                balance: bool = False) -> SlabLayout:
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
    def drum(cls, drum, n_ranks: int, n_blocks: int | None = None, balance: bool = False) -> SlabLayout:
        """The drum split into ``n_blocks`` equal axial sub-blocks (the paper's), dealt
        to ``n_ranks`` ranks; with ``balance`` the cuts then follow the particles."""
        axis = np.asarray(drum.axis, float)
        k = int(np.argmax(np.abs(axis)))
        if not np.allclose(np.abs(axis) / np.linalg.norm(axis), np.eye(3)[k]):
            raise ValueError("axial sub-blocks need a drum axis along x, y or z")
        c = float(np.asarray(drum.centre, float)[k])
        return cls.grouped(c - 0.5 * drum.length, c + 0.5 * drum.length,
                           n_ranks if n_blocks is None else n_blocks, n_ranks, axis=k, balance=balance)

    def rebalanced(self, comm, position: np.ndarray, band: float) -> SlabLayout:
        """The layout with its cuts at the quantiles of the particles' count along the
        axis (collective: every rank passes its owned positions and gets the same cuts).

        The count histogram (``BALANCE_BINS`` bins between the extreme positions) is
        summed over the ranks; each cut then goes where the cumulative count reaches
        r/P of the total.  A cut is kept more than ``band`` from the old cuts on either
        side of it, so that no particle has to move further than a neighbouring rank,
        and the layout stays as it was when a slab would come out thinner than the
        exchange band."""
        if self.n_ranks == 1 or not self.balance:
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
    largest cell edge so that no particle near the face between nodes is missed).
    The blocks stay with their ranks (no rebalancing)."""

    balance = False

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

    def rebalanced(self, comm, position: np.ndarray, band: float) -> GridLayout:
        return self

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


@dataclass(frozen=True)
class ExchangeRegion:
    """What this rank shares with one peer between two rebuilds: the rows of its own
    particles within the exchange band of their common boundary (sent every step) and
    the rows where the peer's copies of its own sit here (the ghosts)."""

    peer: int
    rows: np.ndarray
    ghosts: slice


def _exchange_bundle(n_owned: int, regions: list[ExchangeRegion], status_bytes: int, window=None) -> Exchange:
    """The compiled step's view of the exchange regions: the ghost refresh's buffers,
    peer after peer, in one array each way; or, with a ``window``
    (``comm.SharedWindow``), this rank's part of it (``peer_base``, where each peer's
    rows for this rank start, is left for the caller to fill)."""
    sizes = [len(r.rows) for r in regions]
    send_start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    recv_start = np.array([0] + [r.ghosts.stop - n_owned for r in regions], np.int64)
    send_rows = np.concatenate([r.rows for r in regions] + [np.zeros(0, np.int64)]).astype(np.int64)
    peers = np.array([r.peer for r in regions], np.int64)
    peer_base = np.zeros(len(regions), np.int64)
    if window is None:
        messages = (np.empty(9 * int(send_start[-1])), np.empty(9 * int(recv_start[-1])),
                    np.zeros(2 * len(regions), np.int32), np.zeros(2 * len(regions) * status_bytes, np.uint8))
        return Exchange(n_owned, peers, send_rows, send_start, recv_start, *messages, 0, np.zeros(0), 0, 0,
                        peer_base)
    return Exchange(n_owned, peers, send_rows, send_start, recv_start, np.zeros(0), np.zeros(0), np.zeros(0, np.int32),
                    np.zeros(0, np.uint8), window.handle, window.rows, window.base[window.rank], window.doubles // 2,
                    peer_base)


# rows of room a ghost window is given beyond the largest need when it is (re)allocated,
# as a fraction: the exchange regions change at every rebuild
WINDOW_HEADROOM = 0.25


class ParallelDEM(DEM):
    """The DEM on one rank of a domain-decomposed run.

    Every rank is given the same global initial ``state`` and keeps the particles of its
    sub-block.  ``layout`` assigns sub-blocks to ranks (one per rank)."""

    def __init__(self, species, state: ParticleState, layout: Layout, walls=(), dt: float = 1e-5,
                 gravity=(0.0, 0.0, -9.81), skin: float | None = None, comm=None, check_dt: bool = True,
                 law=DEFAULT_LAW):
        self.comm = mpi_comm.world() if comm is None else comm
        self.rank = self.comm.Get_rank()
        if layout.n_ranks != self.comm.Get_size():
            raise ValueError(f"the layout has {layout.n_ranks} sub-blocks for {self.comm.Get_size()} ranks; "
                             f"allowed: one sub-block per rank")
        self.layout = layout
        self.peers = layout.peers(self.rank)
        self.exchanger = Exchanger(self.comm, self.peers)
        self.n_global = state.n
        self.regions: list[ExchangeRegion] = []
        self._max_radius = float(max(s.radius for s in species))
        self._mpi = EntryPoints.available(self.comm)
        self._share_memory = self._mpi is not None and mpi_comm.one_shared_memory(self.comm)
        self._window = None
        self.window_allocations = 0
        super().__init__(species, state.take(self._own_rows(state.position)), walls=walls, dt=dt,
                         gravity=gravity, skin=skin, check_dt=check_dt, law=law)

    @property
    def band(self) -> float:
        """Width of the exchange region: the largest diameter plus the skin."""
        return 2.0 * self._max_radius + self.skin

    def _own_rows(self, position: np.ndarray) -> np.ndarray:
        owner = self.layout.owner(position)
        return np.flatnonzero(np.where(owner < 0, 0, owner) == self.rank)   # outside: rank 0

    def _exchange(self):
        return self._exchange_now, self._mpi.handles, self._mpi.functions

    # -- collective rebuild: migration, exchange regions, lists ----------------
    def rebuild(self, records: ContactRecords | None = None):
        recs = self._records(records)
        owned, (held, sums), recs = self._migrate(recs)
        # owned particles in space-filling-curve order, for locality
        order = neighbours.renumbering_order(owned.position, self._max_radius)
        owned.reorder(order)
        held, sums = held[order], sums[order]
        self._add_ghosts(owned)
        n = self.state.n
        self.sum_rows = sum_rows(n)
        self.sum_rows[: owned.n] = sums
        if self.has_external:
            self.external_force = huge_pages.zeros((n, 3))
            self.external_torque = huge_pages.zeros((n, 3))
            self.external_force[: owned.n] = held[:, :3]
            self.external_torque[: owned.n] = held[:, 3:]
        self._exchange_now = self._exchange_for(owned.n)
        self._build_lists(recs)

    @property
    def ghost_refresh(self) -> str:
        """How the compiled step refreshes the ghosts: through "shared memory" (every rank
        on one machine) or "messages"."""
        return "shared memory" if self._share_memory else "messages"

    def _exchange_for(self, n_owned: int) -> Exchange:
        """The step's exchange bundle for the new exchange regions (collective)."""
        status_bytes = 0 if self._mpi is None else self._mpi.status_bytes
        if not self._share_memory:
            return _exchange_bundle(n_owned, self.regions, status_bytes)
        self._fit_window(sum(len(r.rows) for r in self.regions))
        ex = _exchange_bundle(n_owned, self.regions, status_bytes, self._window)
        # each peer says where its rows for this rank start among all the rows it writes
        offsets = {p: np.empty(1, np.int64) for p in self.peers}
        self.exchanger.swap({r.peer: ex.send_start[k:k + 1] for k, r in enumerate(self.regions)}, offsets,
                            Tag.GHOST_WINDOW)
        for k, r in enumerate(self.regions):
            ex.peer_base[k] = self._window.base[r.peer] + 9 * int(offsets[r.peer][0])
        return ex

    def _fit_window(self, rows: int):
        """A ghost window with room for ``rows`` rows in each parity's half of this rank's
        part, allocated anew, by every rank together, when any rank's rows outgrow it
        (the windows of all the ranks are of one size)."""
        most = int(mpi_comm.max_over_ranks(self.comm, float(rows)))
        if self._window is not None and most <= self._window.doubles // 18:
            return
        if self._window is not None:
            self._window.free()
        self._window = mpi_comm.SharedWindow(self.comm, 18 * (most + int(WINDOW_HEADROOM * most) + 1))
        self.window_allocations += 1

    def _carried(self) -> tuple[np.ndarray, np.ndarray]:
        """What travels with each owned particle besides its fields: the held external
        (fluid) forces (n_owned, 6), and their rows of the force and torque sums
        (``Sums.rows``: zero after a kick; a restored checkpoint's otherwise)."""
        m = self.n_owned
        held = np.zeros((m, 6))
        if self.has_external:
            held = np.concatenate([self.external_force[:m], self.external_torque[:m]], axis=1)
        return held, self.sum_rows[:m].copy()

    def _migrate(self, recs: ContactRecords):
        """Particles that left this sub-block move to the rank they entered, with every
        contact record that involves them.  Returns (owned particles, what they carry,
        this rank's records)."""
        st = self.state
        owned = st.take(np.arange(self.n_owned))      # the ghosts go
        held, sums = self._carried()
        if self.layout.balance:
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
            blocks[peer] = (f, i, held[rows], sums[rows], *recs.involving(owned.ids[rows]).arrays())
        got = self.exchanger.exchange(blocks, (np.float64, np.int64, np.float64, np.int64) + ContactRecords.DTYPES,
                                      tag=Tag.MIGRATION)
        stay = np.flatnonzero(~leaving)
        owned = ParticleState.concatenate([owned.take(stay)] + [_unpack(*got[p][:2]) for p in self.peers])
        held = np.concatenate([held[stay]] + [got[p][2].reshape(-1, 6) for p in self.peers])
        sums = np.concatenate([sums[stay]] + [got[p][3].reshape(-1, 6) for p in self.peers])
        arrived = [ContactRecords(*(a.reshape(-1, w) for a, w in zip(got[p][4:], (2, 3, 2, 3), strict=True)))
                   for p in self.peers]
        return owned, (held, sums), ContactRecords.concatenate([recs] + arrived)

    def _add_ghosts(self, owned: ParticleState):
        """The exchange regions: copies of the particles near each shared boundary, from
        the peers, after this rank's own."""
        rows = {p: self.layout.near_boundary(self.rank, p, owned.position, self.band) for p in self.peers}
        got = self.exchanger.exchange({p: _pack(owned, rows[p]) for p in self.peers}, (np.float64, np.int64),
                                      tag=Tag.GHOSTS)
        parts, start = [owned], owned.n
        self.regions = []
        for p in self.peers:
            ghosts = _unpack(*got[p])
            parts.append(ghosts)
            self.regions.append(ExchangeRegion(p, rows[p], slice(start, start + ghosts.n)))
            start += ghosts.n
        self.state = ParticleState.concatenate(parts)
        self.n_owned = owned.n

    # -- stepping --------------------------------------------------------------
    def _max_over_ranks(self, local: float) -> float:
        return mpi_comm.max_over_ranks(self.comm, local)

    def _refresh_ghosts(self):
        """Send the exchange regions' new positions, velocities and spins (the Python
        step, as messages; the compiled one does the same from ``particles.step``)."""
        ex = self._exchange_now
        bodies = self.bodies
        send, receive = {}, {}
        for k, p in enumerate(self.peers):
            a, b = ex.send_start[k], ex.send_start[k + 1]
            send[p] = ex.send_buffer[9 * a:9 * b]
            receive[p] = ex.recv_buffer[9 * ex.recv_start[k]:9 * ex.recv_start[k + 1]]
            gather_kinematics(bodies, ex.send_rows[a:b], ex.send_buffer, 9 * a)
        self.exchanger.swap(send, receive, Tag.GHOST_REFRESH)
        scatter_kinematics(ex.recv_buffer, 0, ex.recv_start[-1], self.n_owned, bodies)

    def _advance(self, n: int) -> int:
        """Up to ``n`` steps with the external forces held, in one compiled call where
        the MPI library allows (``comm.EntryPoints``); returns the steps taken."""
        if self._mpi is None:
            for _ in range(n):
                self._python_step()
            return n
        return super()._advance(n)

    # -- reading the state across ranks -----------------------------------------
    def gather(self, root: int = 0):
        """The owned particles of every rank on ``root``, sorted by id, with synchronized
        velocities (None elsewhere)."""
        local = self.owned_snapshot()
        f, i = _pack(local, np.arange(local.n))
        fb = mpi_comm.gather_rows(self.comm, f, root)
        ib = mpi_comm.gather_rows(self.comm, i, root)
        if self.rank != root:
            return None
        out = _unpack(fb, ib)
        return out.take(np.argsort(out.ids, kind="stable"))

    def global_count(self) -> int:
        return int(mpi_comm.sum_over_ranks(self.comm, self.n_owned))
