"""The named bundles of arrays the compiled kernels take.

A kernel is given a few of these instead of dozens of arrays: numba passes a named
tuple of arrays as its members (nothing is copied or boxed), and a function cached for
one bundle type stays cached.  Each bundle is one concept:

* ``Bodies``: the particles (local rows: the owned ones, then the ghosts);
* ``Sums``: the 64-bit fixed-point force and torque sums and their quanta;
* ``Motion``: what the integrator adds besides the sums (gravity, held external forces),
  the clock, and the last list build (positions, step) with what bounds the next one;
* ``PairList`` / ``WallList``: the Verlet candidates with their contact histories;
* ``LawTable``: a contact law by its registry code and its coefficient tables
  (per species pair for particles, per species for walls);
* ``Exchange``: the ghost refresh with the peer ranks (no peers in a serial run);
* ``MPIHandles`` / ``MPIFunctions``: the MPI library's handles and C functions.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Bodies(NamedTuple):
    position: np.ndarray         # (N, 3)
    velocity: np.ndarray         # (N, 3), half a step behind between steps
    angular_velocity: np.ndarray  # (N, 3)
    radius: np.ndarray           # (N,)
    mass: np.ndarray             # (N,)
    inertia: np.ndarray          # (N,)
    species: np.ndarray          # (N,) int64
    ids: np.ndarray              # (N,) int64, global


#: a particle's fixed-point sums are one row of ``Sums.rows``: the force in columns
#: FORCE..FORCE+2 (units of force_quantum), the torque in TORQUE..TORQUE+2 (units of
#: torque_quantum).  A contact's read-modify-write of B's sums then touches one or two
#: lines of 64 bytes, not two to four of two (N, 3) arrays
FORCE, TORQUE, SUM_COLUMNS = 0, 3, 6


class Sums(NamedTuple):
    rows: np.ndarray             # (N, SUM_COLUMNS) int64: force, then torque
    force_quantum: float
    torque_quantum: float
    inv_force_quantum: float
    inv_torque_quantum: float
    force_limit: float           # a contact force beyond this is a blow-up


class Motion(NamedTuple):
    gravity: np.ndarray          # (3,)
    external_force: np.ndarray   # (N, 3) held fluid forces, or (0, 3)
    external_torque: np.ndarray
    reference: np.ndarray        # (N_owned, 3) positions at the last list build
    moved: np.ndarray            # (1,) a bound on any particle's displacement since then [m]
    extent: float                # the largest |coordinate| of the reference positions [m]
    dt: float
    half_skin2: float            # (skin / 2)²: a larger displacement needs a rebuild
    step: int                    # steps taken before this call (the time is step · dt)
    build_step: int              # the step of the last list build
    skin: float
    wall_speed: float            # the fastest point of a moving triangle [m/s]; 0 without
    near_skin: float             # contact.NEAR_SKIN_FRACTION × skin
    uniform_mass: float          # the owned particles' mass when all are equal, else 0
    uniform_inertia: float       # and their moment of inertia


class PairList(NamedTuple):
    row_start: np.ndarray        # (N + 1,) CSR half list
    neighbour: np.ndarray        # (K,) int32
    row: np.ndarray              # (K,) int32, the row of each entry: its pair's lower-id particle
    history: np.ndarray          # (K, 3) tangential spring, lower-id frame
    touching: np.ndarray         # (K,) uint8
    contacts: np.ndarray         # (K,) int32 scratch: the entries in contact in a force call
    ghost_entries: np.ndarray    # (G,) int32 the entries of pairs with a ghost (none serially)
    near: np.ndarray             # (K,) int32: the near entries (contact.list_near_entries), near_count[0] of them
    near_particles: np.ndarray   # (K, 2) uint32: each near entry's particles, row then neighbour
    near_count: np.ndarray       # (1,) int64
    near_moved: np.ndarray       # (1,) the most a particle may have moved since the near entries were listed [m]
    reach: np.ndarray            # (1,) r_A + r_B of every entry when all the rows' radii are equal, else 0


class WallList(NamedTuple):
    row_start: np.ndarray        # (N_owned + 1,)
    element: np.ndarray          # (W,) element index
    particle: np.ndarray         # (W,) uint32, the row (owned particle) of each entry
    contacts: np.ndarray         # (W,) int64 scratch: the entries that may touch, in a force call
    history: np.ndarray          # (W, 3)
    touching: np.ndarray         # (W,) uint8
    element_type: np.ndarray     # (E,) walls.PLANE ...
    element_params: np.ndarray   # (E, walls.N_PARAMS), the moving rows placed at the time
    moving: np.ndarray           # (M,) the elements that move (walls.Triangles(moves=True))
    reference: np.ndarray        # (M, walls.N_PARAMS) their rows at t = 0
    longest_row: int             # the most candidates of one particle (room for the kernel's scratch)


class LinearOnly(NamedTuple):
    """A ``LawTable`` whose every contact is linear: its kernels are compiled with that
    law alone (numba tells the kinds apart by their types)."""

    code: int


class HertzMindlinOnly(NamedTuple):
    """A ``LawTable`` whose every contact is Hertz–Mindlin."""

    code: int


class PerPairLaws(NamedTuple):
    """A ``LawTable`` of several laws: each contact branches on its pair's code."""

    code: int


class LawTable(NamedTuple):
    kind: tuple                  # LinearOnly, HertzMindlinOnly or PerPairLaws
    law: np.ndarray              # codes of laws in particles.laws.LAWS, as kn
    kn: np.ndarray               # (S, S) for pairs, (S,) for walls
    kt: np.ndarray
    cn: np.ndarray
    ct: np.ndarray
    mu: np.ndarray
    mu_roll: np.ndarray


class Report(NamedTuple):
    """Where a force kernel writes each list entry's force and overlap instead of
    adding to the sums (``DEM.contacts``)."""

    force: np.ndarray            # (K, 3)
    overlap: np.ndarray          # (K,)


class Exchange(NamedTuple):
    """The ghost refresh: a ghost's kinematics are 9 doubles (position, velocity, spin),
    rows of them flat in the buffers.  Where the ranks share memory each rank writes its
    rows into its own part of ``window_rows`` (``comm.SharedWindow``), in two halves
    taken by the step's parity, and reads its ghosts from the peers' parts; otherwise
    they travel as messages through the send and receive buffers."""

    n_owned: int
    peers: np.ndarray            # (P,) peer ranks
    send_rows: np.ndarray        # rows sent, peer after peer
    send_start: np.ndarray       # (P + 1,)
    recv_start: np.ndarray       # (P + 1,) ghost rows from n_owned, peer after peer
    send_buffer: np.ndarray      # (9 * rows,) for messages
    recv_buffer: np.ndarray
    requests: np.ndarray         # MPI_Request handles, two per peer
    statuses: np.ndarray         # room for as many MPI_Status
    window: int                  # MPI_Win handle of window_rows (unused without one)
    window_rows: np.ndarray      # every rank's part of the window, (0,) for messages
    own_base: int                # where this rank's part starts in window_rows
    half: int                    # doubles in each parity's half of a part
    peer_base: np.ndarray        # (P,) where each peer's rows for this rank start (parity 0)


class MPIHandles(NamedTuple):
    comm: int
    double: int
    op_max: int
    tag: int


class MPIFunctions(NamedTuple):
    """ctypes pointers to MPI_Allreduce, MPI_Isend, MPI_Irecv, MPI_Waitall and
    MPI_Win_sync."""

    allreduce: object
    isend: object
    irecv: object
    waitall: object
    win_sync: object


def no_peers(n_owned: int) -> Exchange:
    """The exchange of a rank that has no peers (a serial run)."""
    none = np.zeros(0, np.int64)
    return Exchange(n_owned, none, none, np.zeros(1, np.int64), np.zeros(1, np.int64), np.zeros(0), np.zeros(0),
                    np.zeros(0, np.int32), np.zeros(0, np.uint8), 0, np.zeros(0), 0, 0, none)
