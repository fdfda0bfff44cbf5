"""Particles carried by a flow through a multi-block grid (pipes, bends, junctions).

The grid's wall faces bound the particles (``grids.wall_triangles`` → ``Triangles``);
the fluid solved or given on the grid pushes them (:class:`FluidCoupling`); particles
that leave the grid through an inlet or outlet are taken out of the run and recorded
(:class:`ExitRecorder`): nothing is lost silently.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

import grids
from particles.species import Species
from particles.state import ParticleState
from particles.walls import Triangles, _closest_on_triangle


def grid_walls(grid) -> Triangles:
    """The grid's wall faces as a DEM wall (with their wall motion)."""
    tri = grids.wall_triangles(grid)
    return Triangles(tri.vertices, velocity=tri.velocity, angular_velocity=tri.angular_velocity,
                     origin=tri.origin, name=grid.name if hasattr(grid, "name") else "grid")


def release_in_box(species: list[Species], counts: list[int], lower, upper, seed: int = 0,
                   velocity=(0.0, 0.0, 0.0), max_tries: int = 200000) -> ParticleState:
    """Non-overlapping particles at random in the box [lower, upper] (largest first)."""
    from .fill import MAX_RANDOM_PARTICLES
    if sum(counts) > MAX_RANDOM_PARTICLES:
        raise ValueError(f"release.counts asks for {sum(counts)} particles; allowed: at most "
                         f"{MAX_RANDOM_PARTICLES} (each is placed at random, tested against all placed)")
    rng = np.random.default_rng(seed)
    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    placed, radii, labels = [], [], []
    for s in sorted(range(len(species)), key=lambda s: -species[s].diameter):
        r = species[s].radius
        for _ in range(counts[s]):
            for _ in range(max_tries):
                p = rng.uniform(lower + r, upper - r)
                if not placed or np.all(np.linalg.norm(np.asarray(placed) - p, axis=1) > np.asarray(radii) + r):
                    placed.append(p)
                    radii.append(r)
                    labels.append(s)
                    break
            else:
                raise ValueError(f"no room for another {species[s].name!r} particle in the box "
                                 f"{lower.tolist()} to {upper.tolist()}")
    n = len(placed)
    return ParticleState.from_species(species, np.array(labels, np.int64), np.array(placed).reshape(-1, 3),
                                      velocity=np.tile(np.asarray(velocity, float), (n, 1)))


class ExitRecorder:
    """Every ``every`` steps, takes out the particles that have left the grid through an
    inlet or outlet and records (time, id, position, velocity) for each.  A particle
    outside the grid anywhere else (through a wall, or far from any opening) stops the
    run (``guards.RunStopped``).

    ``check_time``: the simulated time between two calls; an exit lies beyond an
    opening, nearer to it than to any wall and within the particle's travel since the
    last call plus its diameter."""

    def __init__(self, sampler, check_time: float = 0.0):
        self.sampler = sampler
        self.check_time = float(check_time)
        self.exits: list[tuple[float, int, np.ndarray, np.ndarray]] = []
        grid = sampler.grid
        walls = grids.boundary_triangles(grid, ("wall",))
        openings = grids.boundary_triangles(grid, ("inlet", "outlet"))
        vertices = np.concatenate([walls.vertices, openings.vertices])
        self._triangles = np.ascontiguousarray(vertices.reshape(-1, 9))
        self._is_opening = np.concatenate([np.zeros(len(walls), bool), np.ones(len(openings), bool)])

    def _through_opening(self, position, radius, speed) -> np.ndarray:
        """Which of these points outside the grid have left it through an opening."""
        if not self._is_opening.any() or len(position) == 0:
            return np.zeros(len(position), bool)
        nearest, distance = nearest_triangle(np.ascontiguousarray(position), self._triangles)
        return self._is_opening[nearest] & (distance <= speed * self.check_time + 2.0 * radius)

    def __call__(self, sim):
        from .guards import stop_on_first
        dem = sim.dem
        st = dem.state
        n = dem.n_owned
        loc = self.sampler.locate(st.position[:n])
        outside = np.flatnonzero(loc.outside)
        v, _ = dem.synchronized_velocities()
        speed = np.linalg.norm(v[outside], axis=1)
        exits = self._through_opening(st.position[outside], st.radius[outside], speed)
        escaped = np.zeros(n, bool)
        escaped[outside[~exits]] = True
        stop_on_first(dem, escaped, lambda row: "has left the grid, not through an inlet or outlet")
        gone = outside[exits]
        if len(gone) == 0 and not hasattr(dem, "comm"):
            return          # (in a parallel run every rank takes part in the removal)
        for p in gone:
            self.exits.append((dem.time, int(st.ids[p]), st.position[p].copy(), v[p].copy()))
        dem.remove_particles(st.ids[gone])


@njit(cache=True)
def nearest_triangle(points, triangles):
    """For each point, the nearest triangle (rows of 9 vertex coordinates) and its distance."""
    n = points.shape[0]
    best = np.zeros(n, np.int64)
    dist = np.full(n, np.inf)
    P = np.zeros((triangles.shape[0], 18))
    P[:, 9:18] = triangles
    for p in range(n):
        x, y, z = points[p, 0], points[p, 1], points[p, 2]
        for t in range(triangles.shape[0]):
            cx, cy, cz, _ = _closest_on_triangle(x, y, z, P, t)
            d = math.sqrt((cx - x) ** 2 + (cy - y) ** 2 + (cz - z) ** 2)
            if d < dist[p]:
                dist[p] = d
                best[p] = t
    return best, dist
