"""The one place that speaks to MPI: start-up, the abort hook, the world's size and
rank, the collective agreements a run needs, the message tags, the counts-then-data
exchange with peer ranks and the MPI library's C entry points for the compiled step.

Everything else in bfcdem goes through these names, so a serial run never imports
mpi4py (and so never starts MPI), and every message tag is named here once.

Communication in the hot path is peer to peer with numpy buffers; the few collectives
that carry Python objects (``broadcast``, ``gather_objects``) are for start-up, errors
and checkpoints only.
"""
from __future__ import annotations

import atexit
import ctypes
import enum
import os
import sys
import time

import numpy as np

from .bundles import MPIFunctions, MPIHandles


def mpi():
    """The ``mpi4py.MPI`` module (importing it starts MPI)."""
    from mpi4py import MPI

    return MPI


class Tag(enum.IntEnum):
    """Message tags, one range per kind of message (an exchange of k blocks uses the
    tag and the k tags above it)."""

    MIGRATION = 100
    GHOSTS = 200
    GHOST_REFRESH = 300
    GHOST_WINDOW = 400
    OUTPUT_HEADER = 900
    OUTPUT_FLOATS = 901
    OUTPUT_INTS = 902
    OUTPUT_FLUSHED = 903
    OUTPUT_CLOSED = 904


def pin_threads():
    """One numba/BLAS thread per rank (set before numpy/numba start their pools)."""
    for var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def _launcher_variable(names: tuple, default: int) -> int:
    """The first of the MPI launcher's integer variables ``names`` that is set."""
    for var in names:
        value = os.environ.get(var)
        if value and value.isdigit():
            return int(value)
    return default


def launched_ranks() -> int:
    """The number of ranks the MPI launcher started (1 when not under a launcher),
    read from the launcher's environment so that a serial run never starts MPI."""
    return _launcher_variable(("PMI_SIZE", "OMPI_COMM_WORLD_SIZE", "MPI_LOCALNRANKS", "PMIX_SIZE"), 1)


def launched_rank() -> int:
    """This process's rank in the job the MPI launcher started (0 when not under a
    launcher), from the launcher's environment likewise."""
    return _launcher_variable(("PMI_RANK", "OMPI_COMM_WORLD_RANK", "PMIX_RANK"), 0)


def world():
    return mpi().COMM_WORLD


def world_size() -> int:
    return world().Get_size()


def world_rank() -> int:
    return world().Get_rank()


ABORT_GRACE_SECONDS = 1.0


def abort(code: int = 1):
    """End every rank of the job now (after an error on one rank alone)."""
    sys.stderr.flush()
    world().Abort(code)


def install_abort_hook():
    """An uncaught exception on any rank aborts the whole job instead of hanging the others."""
    if world_size() == 1:
        return
    previous = sys.excepthook

    def hook(kind, value, tb):
        previous(kind, value, tb)
        sys.stderr.flush()
        # MPICH's launcher discards output it has not yet read from a rank's pipe
        # once an abort reaches it; a short pause lets the traceback through.
        time.sleep(ABORT_GRACE_SECONDS)
        world().Abort(1)

    sys.excepthook = hook


# -- collectives ------------------------------------------------------------------------

def any_rank(comm, flag: bool) -> bool:
    """True on every rank when ``flag`` is true on any (the stop agreement)."""
    if comm is None or comm.Get_size() == 1:
        return bool(flag)
    agreed = np.zeros(1)
    comm.Allreduce(np.array([1.0 if flag else 0.0]), agreed, op=mpi().MAX)
    return bool(agreed[0] > 0)


def max_over_ranks(comm, value: float) -> float:
    """The largest ``value`` over the ranks (NaN counts as +inf)."""
    local = np.array([value if value == value else np.inf], dtype=np.float64)
    if comm is None or comm.Get_size() == 1:
        return float(local[0])
    out = np.zeros(1)
    comm.Allreduce(local, out, op=mpi().MAX)
    return float(out[0])


def min_over_ranks(comm, value):
    """The smallest ``value`` (a Python number) over the ranks."""
    if comm is None or comm.Get_size() == 1:
        return value
    return comm.allreduce(value, op=mpi().MIN)


def sum_over_ranks(comm, value):
    """The sum of ``value`` (a Python number) over the ranks."""
    if comm is None or comm.Get_size() == 1:
        return value
    return comm.allreduce(value)


def sum_array_over_ranks(comm, local: np.ndarray) -> np.ndarray:
    """Element-wise sum of a numpy array over the ranks (every rank gets it)."""
    if comm is None or comm.Get_size() == 1:
        return local.copy()
    total = np.empty_like(local)
    comm.Allreduce(local, total, op=mpi().SUM)
    return total


def extent_over_ranks(comm, x: np.ndarray) -> tuple[float, float]:
    """(min, max) of ``x`` over all ranks (inf, -inf where no rank has a value)."""
    local = np.array([np.min(x, initial=np.inf), -np.max(x, initial=-np.inf)])
    if comm is not None and comm.Get_size() > 1:
        out = np.empty(2)
        comm.Allreduce(local, out, op=mpi().MIN)
        local = out
    return float(local[0]), float(-local[1])


def broadcast(comm, value, root: int = 0):
    """``value`` from ``root`` on every rank (a Python object: start-up and errors only)."""
    if comm is None or comm.Get_size() == 1:
        return value
    return comm.bcast(value, root=root)


def gather_objects(comm, value, root: int = 0):
    """The ranks' ``value`` as a list on ``root`` (None elsewhere); pickled, so for
    checkpoints and tests, not for every step."""
    if comm is None or comm.Get_size() == 1:
        return [value]
    return comm.gather(value, root=root)


def gather_rows(comm, local: np.ndarray, root: int = 0):
    """The rows of each rank's 2-D array, stacked in rank order on ``root`` (None
    elsewhere), as numpy buffers."""
    if comm is None or comm.Get_size() == 1:
        return local
    counts = comm.gather(local.shape[0], root=root)
    width = local.shape[1]
    out = np.empty((sum(counts), width), local.dtype) if comm.Get_rank() == root else None
    comm.Gatherv(np.ascontiguousarray(local), (out, [c * width for c in counts]) if out is not None else None,
                 root=root)
    return out


def wait_all(requests):
    if requests:
        mpi().Request.Waitall(list(requests))


# -- peer to peer -----------------------------------------------------------------------

class Exchanger:
    """Counts-then-data exchange of numpy blocks with the peer ranks."""

    def __init__(self, comm, peers):
        self.comm = comm
        self.peers = list(peers)

    def exchange(self, blocks: dict, dtypes: tuple, tag: Tag) -> dict:
        """``blocks[peer]``: tuple of 2-D arrays (rows, width) per dtype; returns the same
        per peer, received."""
        comm = self.comm
        nblk = len(dtypes)
        counts_out = {p: np.array([b.shape[0] for b in blocks[p]] + [b.shape[1] for b in blocks[p]], np.int64)
                      for p in self.peers}
        counts_in = {p: np.empty(2 * nblk, np.int64) for p in self.peers}
        reqs = []
        for p in self.peers:
            reqs.append(comm.Irecv(counts_in[p], source=p, tag=int(tag)))
            reqs.append(comm.Isend(counts_out[p], dest=p, tag=int(tag)))
        wait_all(reqs)
        received = {p: tuple(np.empty((counts_in[p][k], counts_in[p][nblk + k]), dtypes[k])
                             for k in range(nblk)) for p in self.peers}
        reqs = []
        for p in self.peers:
            for k in range(nblk):
                if received[p][k].size:
                    reqs.append(comm.Irecv(received[p][k], source=p, tag=int(tag) + 1 + k))
                if blocks[p][k].size:
                    reqs.append(comm.Isend(np.ascontiguousarray(blocks[p][k]), dest=p, tag=int(tag) + 1 + k))
        wait_all(reqs)
        return received

    def swap(self, send: dict, receive: dict, tag: Tag):
        """Send ``send[peer]`` to each peer and receive into ``receive[peer]`` (buffers of
        sizes both sides know)."""
        reqs = [self.comm.Irecv(receive[p], source=p, tag=int(tag)) for p in self.peers]
        reqs += [self.comm.Isend(send[p], dest=p, tag=int(tag)) for p in self.peers]
        wait_all(reqs)


# -- the compiled step's entry points ---------------------------------------------------

class EntryPoints:
    """The MPI library's C functions, for the compiled step loop.

    The parallel step exchanges ghosts and reduces the largest displacement every step;
    from Python that is a round trip through the interpreter per step.  Calling MPI from
    compiled code keeps stretches of steps inside one numba call, as in a serial run.
    The functions are passed to the kernel as ctypes arguments (not globals) so that it
    can still be cached.  Needs an MPI whose handles are C ints (MPICH and its
    derivatives, as the ``mpich`` wheel); ``available()`` is None elsewhere and the
    step loop stays in Python.  ``serial()`` gives functions of the same types that are
    never called, so that a serial run goes through the same compiled loop."""

    def __init__(self, functions, comm: int, double: int, op_max: int, status_bytes: int):
        self.functions = MPIFunctions(*functions)
        self.handles = MPIHandles(comm, double, op_max, int(Tag.GHOST_REFRESH))
        self.status_bytes = status_bytes

    @staticmethod
    def _types():
        c_int, c_void_p = ctypes.c_int, ctypes.c_void_p
        point_to_point = ctypes.CFUNCTYPE(c_int, c_void_p, c_int, c_int, c_int, c_int, c_int, c_void_p)
        return (ctypes.CFUNCTYPE(c_int, c_void_p, c_void_p, c_int, c_int, c_int, c_int), point_to_point,
                point_to_point, ctypes.CFUNCTYPE(c_int, c_int, c_void_p, c_void_p), ctypes.CFUNCTYPE(c_int, c_int))

    @classmethod
    def from_library(cls, library: str, comm) -> EntryPoints:
        MPI = mpi()
        lib = ctypes.CDLL(library)
        names = ("MPI_Allreduce", "MPI_Isend", "MPI_Irecv", "MPI_Waitall", "MPI_Win_sync")
        functions = tuple(kind((name, lib)) for kind, name in zip(cls._types(), names, strict=True))
        return cls(functions, int(MPI._handleof(comm)), int(MPI._handleof(MPI.DOUBLE)),
                   int(MPI._handleof(MPI.MAX)), int(MPI._sizeof(MPI.Status)))

    _serial = None

    @classmethod
    def serial(cls) -> EntryPoints:
        """Stand-ins for a run without peers: the step loop never calls them."""
        if cls._serial is None:
            def refuse(*args):
                raise RuntimeError("an MPI call in a run without peers")
            cls._serial = cls(tuple(kind(refuse) for kind in cls._types()), 0, 0, 0, 0)
        return cls._serial

    @classmethod
    def available(cls, comm):
        if os.environ.get("BFCDEM_COMPILED_MPI", "1") == "0":
            return None
        MPI = mpi()
        handles = (MPI.Comm, MPI.Datatype, MPI.Op, MPI.Request, MPI.Win)
        if any(MPI._sizeof(h) != 4 for h in handles):
            return None
        library = _loaded_mpi_library()
        if library is None:
            return None
        try:
            return cls.from_library(library, comm)
        except (OSError, AttributeError):
            return None


def c_handle(handle) -> int:
    """An MPI handle as the C int it is (mpi4py gives MPICH's negative ones unsigned)."""
    return ctypes.c_int(int(mpi()._handleof(handle)) & 0xFFFFFFFF).value


# -- memory shared by the ranks ---------------------------------------------------------

def one_shared_memory(comm) -> bool:
    """Whether every rank of ``comm`` runs on one machine, where they can share memory
    (collective).  ``BFCDEM_SHARED_GHOSTS=0`` says no, so that the ghosts travel as
    messages (to compare the two)."""
    if comm is None or comm.Get_size() == 1 or os.environ.get("BFCDEM_SHARED_GHOSTS", "1") == "0":
        return False
    node = comm.Split_type(mpi().COMM_TYPE_SHARED)
    whole = node.Get_size() == comm.Get_size()
    node.Free()
    return whole


class SharedWindow:
    """``doubles`` doubles on every rank of ``comm`` that every other rank can read: an
    MPI-3 shared-memory window (``MPI_Win_allocate_shared``), held open in one passive
    epoch for its whole life, so that a rank reads its peers' parts with plain loads.

    ``rows`` is every rank's part in one array (over the span of the node's window),
    rank r's from ``base[r]``.  The ranks order their writes and reads themselves: a
    writer calls ``MPI_Win_sync`` before a collective that the reader leaves only after
    the writer has entered it, and the reader calls it after.  Allocating and freeing
    are collective; a window still open when Python exits is freed then, in the order
    of allocation, which is the same on every rank."""

    _open: list = []
    _freed_at_exit = False

    def __init__(self, comm, doubles: int):
        MPI = mpi()
        self.doubles = int(doubles)
        self.rank = comm.Get_rank()
        self.win = MPI.Win.Allocate_shared(8 * self.doubles, 8, comm=comm)
        self.win.Lock_all(MPI.MODE_NOCHECK)
        starts = [self.win.Shared_query(r)[0].address for r in range(comm.Get_size())]
        low = min(starts)
        span = max(starts) + 8 * self.doubles - low
        if any((a - low) % 8 for a in starts):
            raise RuntimeError("the shared window's parts are not aligned to doubles")
        self.rows = np.ctypeslib.as_array((ctypes.c_double * (span // 8)).from_address(low))
        self.base = [(a - low) // 8 for a in starts]
        self.handle = c_handle(self.win)
        if not SharedWindow._freed_at_exit:
            atexit.register(SharedWindow.free_all)
            SharedWindow._freed_at_exit = True
        SharedWindow._open.append(self)

    def free(self):
        """Give the window back (collective)."""
        if self in SharedWindow._open:
            SharedWindow._open.remove(self)
            self.rows = np.zeros(0)
            self.win.Unlock_all()
            self.win.Free()

    @classmethod
    def free_all(cls):
        if mpi().Is_finalized():
            return
        for window in list(cls._open):
            window.free()


def _loaded_mpi_library() -> str | None:
    """Path of the MPI library mpi4py has loaded (from the process's memory map)."""
    try:
        with open("/proc/self/maps") as maps:
            for line in maps:
                path = line.split()[-1]
                name = os.path.basename(path)
                if name.startswith("libmpi.so") or name.startswith("libmpich.so"):
                    return path
    except OSError:
        pass
    return None
