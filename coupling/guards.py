"""Run-time guards: a run that has gone wrong stops, it never ends as if it had not.

Each guard is called every few hundred steps (``Simulation.every``) and raises
:class:`RunStopped` for the offending particle with the lowest id, naming the step, the
id and the position.  In a parallel run every rank calls it and every rank raises the
same error at the same step (one small reduction per call), so that the failed state
can be gathered into ``checkpoint-failed.npz`` and the message printed once.

* :class:`EscapeGuard`: a particle's centre has left the drum;
* :class:`SpeedGuard`: a particle moves faster than anything in the case can make it
  (:func:`speed_bound`): the sign of a blown-up run long before it leaves the domain;
* ``transport.ExitRecorder``: a particle has left a grid other than through an inlet
  or outlet.
"""
from __future__ import annotations

import math

import numpy as np

from particles.comm import broadcast, min_over_ranks
from particles.dem import SimulationError

#: the speed bound is this many times the sum of the case's speed scales
SPEED_BOUND_FACTOR = 10.0


class RunStopped(SimulationError):
    """A guard stopped the run; raised on every rank at the same step."""

    collective = True


def stop_on_first(dem, bad: np.ndarray, describe) -> None:
    """Raise :class:`RunStopped` for the particle with the lowest id among this rank's
    owned rows flagged ``bad`` (on every rank of a parallel run, with the same message).
    ``describe(row)`` tells what is wrong with the particle in that row."""
    ids = dem.state.ids[: dem.n_owned]
    rows = np.flatnonzero(bad)
    first = int(rows[np.argmin(ids[rows])]) if len(rows) else -1
    comm = getattr(dem, "comm", None)
    if comm is None:
        if first >= 0:
            raise RunStopped(_message(dem, first, describe))
        return
    mine = int(ids[first]) if first >= 0 else np.iinfo(np.int64).max
    lowest = min_over_ranks(comm, mine)
    if lowest == np.iinfo(np.int64).max:
        return
    owner = min_over_ranks(comm, dem.rank if mine == lowest else comm.Get_size())
    raise RunStopped(broadcast(comm, _message(dem, first, describe) if dem.rank == owner else None, root=owner))


def _message(dem, row: int, describe) -> str:
    st = dem.state
    return f"step {dem.step_count}: particle id {int(st.ids[row])} at {st.position[row].tolist()} {describe(row)}"


class EscapeGuard:
    """Stops the run when a particle's centre has left the drum (through a wall: a
    blown-up contact or too large a step), naming the step, the id and the position."""

    def __init__(self, drum):
        self.drum = drum

    def __call__(self, sim):
        dem = sim.dem
        m = dem.n_owned
        inside = self.drum.contains(dem.state.position[:m], np.zeros(m))
        stop_on_first(dem, ~inside, lambda row: "has left the drum through its wall")


class SpeedGuard:
    """Stops the run when a particle moves faster than ``bound`` [m/s] (or its velocity
    is not finite); ``why`` says what the bound was derived from."""

    def __init__(self, bound: float, why: str):
        self.bound = float(bound)
        self.why = why

    def __call__(self, sim):
        dem = sim.dem
        v = dem.state.velocity[: dem.n_owned]
        speed = np.sqrt(np.einsum("ij,ij->i", v, v))
        stop_on_first(dem, ~(speed <= self.bound), lambda row: (
            f"moves at {speed[row]:.3g} m/s, beyond the {self.bound:.3g} m/s that this case allows "
            f"({self.why}): the run has blown up; reduce time.step or fluid.interval"))


def wall_speed(walls, grid=None) -> float:
    """The fastest point of any wall [m/s] (a drum's rim, a moving plane, a grid face, a mesh)."""
    fastest = max((w.fastest_speed() for w in walls), default=0.0)
    if grid is not None:
        import grids
        tri = grids.wall_triangles(grid)
        if len(tri):
            pts = tri.vertices.reshape(-1, 3)
            rows = np.repeat(np.arange(len(tri)), 3)
            fastest = max(fastest, float(np.linalg.norm(tri.wall_velocity(pts, rows), axis=1).max()))
    return fastest


def domain_extent(case, grid=None) -> float:
    """The diagonal of a box holding the case's domain and particles [m]."""
    points = []
    if case.drum is not None:
        c = np.asarray(case.drum.centre, float)
        half = 0.5 * math.hypot(case.drum.diameter, case.drum.length) + 0.5 * case.drum.diameter
        points += [c - half, c + half]
    if grid is not None:
        nodes = np.concatenate([b.nodes.reshape(-1, 3) for b in grid.blocks])
        points += [nodes.min(axis=0), nodes.max(axis=0)]
    if case.release is not None:
        points += [np.asarray(case.release["lower"], float), np.asarray(case.release["upper"], float)]
    points += [np.asarray(p.point, float) for p in case.planes]
    for mesh in case.meshes:
        vertices = np.asarray(mesh.vertices).reshape(-1, 3)
        points += [vertices.min(axis=0), vertices.max(axis=0)]
    pts = np.array(points)
    return float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))


def speed_scales(case, dem, grid=None, fluid_speed: float = 0.0, settling: float = math.inf) -> dict[str, float]:
    """The speeds [m/s] that the case can give a particle: its walls, a free fall across
    the domain (no faster than ``settling``, the terminal speed in the case's fluid), the
    fluid, the release and the recoil from the overlaps allowed at the start (1 % of a
    diameter, released at the stiffest contact's frequency)."""
    from .runner import START_OVERLAP_TOLERANCE
    g = float(math.hypot(*case.gravity))
    release = float(np.linalg.norm(case.release["velocity"])) if case.release is not None else 0.0
    modes = getattr(dem, "contact_modes", None) or []
    omega = max((m.omega for m in modes), default=0.0)
    d_max = max(s.diameter for s in case.species)
    return {"walls": wall_speed(case.walls, grid if (case.grid or {}).get("walls", True) else None),
            "free fall": min(settling, math.sqrt(2.0 * g * domain_extent(case, grid))),
            "fluid": fluid_speed, "release": release,
            "start overlaps": START_OVERLAP_TOLERANCE * d_max * omega}


#: at the case's fastest speed a particle may travel at most this fraction of the
#: smallest diameter in a step (else it can pass through a particle or a wall unseen)
MAX_TRAVEL_PER_STEP = 0.1


def check_travel(case, scales: dict[str, float]) -> None:
    """A CaseError naming time.step when the case's fastest speed (its walls, a free
    fall across it, its fluid and release: the scales without the start-up recoil, which
    the contact check covers) carries a particle further than
    :data:`MAX_TRAVEL_PER_STEP` of the smallest diameter in one step."""
    from .case import CaseError
    moving = {k: v for k, v in scales.items() if k != "start overlaps"}
    speed = sum(moving.values())
    d_min = min(s.diameter for s in case.species)
    if not math.isfinite(speed):
        scale = next(k for k, v in moving.items() if not math.isfinite(v))
        key = {"walls": "the walls' speeds", "free fall": "time.gravity", "fluid": "fluid",
               "release": "release.velocity"}
        raise CaseError(f"{key[scale]}: the {scale} speed of this case is not finite ({moving[scale]}); allowed: "
                        f"values for which it is")
    if not speed * case.dt <= MAX_TRAVEL_PER_STEP * d_min:
        parts = ", ".join(f"{k} {v:.3g}" for k, v in moving.items() if v > 0)
        raise CaseError(f"time.step: at the fastest speed this case can give a particle, {speed:.3g} m/s ({parts}), "
                        f"it travels {speed * case.dt:.3g} m in a step of {case.dt:g} s, more than "
                        f"{MAX_TRAVEL_PER_STEP:.0%} of the smallest diameter ({d_min:g} m), and can pass through a "
                        f"particle or a wall unseen; largest allowed step: {MAX_TRAVEL_PER_STEP * d_min / speed:.3g} s")


def speed_bound(scales: dict[str, float]) -> tuple[float, str]:
    """(bound, what it is) from :func:`speed_scales`."""
    parts = ", ".join(f"{k} {v:.3g}" for k, v in scales.items() if v > 0)
    return SPEED_BOUND_FACTOR * sum(scales.values()), f"{SPEED_BOUND_FACTOR:g} x the sum of its speeds: {parts} m/s"
