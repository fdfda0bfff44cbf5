"""Particles carried by a flow through a multi-block grid (pipes, bends, junctions).

The grid's wall faces bound the particles (``grids.wall_triangles`` → ``Triangles``);
the fluid solved or given on the grid pushes them (:class:`FluidCoupling`); particles
that leave the grid through an inlet or outlet are taken out of the run and recorded
(:class:`ExitRecorder`): nothing is lost silently.
"""
from __future__ import annotations

import numpy as np

import grids
from particles.species import Species
from particles.state import ParticleState
from particles.walls import Triangles


def grid_walls(grid) -> Triangles:
    """The grid's wall faces as a DEM wall (with their wall motion)."""
    tri = grids.wall_triangles(grid)
    return Triangles(tri.vertices, velocity=tri.velocity, angular_velocity=tri.angular_velocity,
                     origin=tri.origin, name=grid.name if hasattr(grid, "name") else "grid")


def release_in_box(species: list[Species], counts: list[int], lower, upper, seed: int = 0,
                   velocity=(0.0, 0.0, 0.0), max_tries: int = 200000) -> ParticleState:
    """Non-overlapping particles at random in the box [lower, upper] (largest first)."""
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
                    placed.append(p); radii.append(r); labels.append(s)
                    break
            else:
                raise ValueError(f"release: no room for another {species[s].name!r} particle in the box "
                                 f"{lower.tolist()} to {upper.tolist()}")
    n = len(placed)
    return ParticleState.from_species(species, np.array(labels, np.int64), np.array(placed).reshape(-1, 3),
                                      velocity=np.tile(np.asarray(velocity, float), (n, 1)))


class ExitRecorder:
    """Every ``every`` steps, takes out the particles that have left the grid and records
    (time, id, position, velocity) for each."""

    def __init__(self, sampler):
        self.sampler = sampler
        self.exits: list[tuple[float, int, np.ndarray, np.ndarray]] = []

    def __call__(self, sim):
        dem = sim.dem
        st = dem.state
        n = dem.n_owned
        loc = self.sampler.locate(st.position[:n])
        gone = np.flatnonzero(loc.outside)
        if len(gone) == 0 and not hasattr(dem, "comm"):
            return          # (in a parallel run every rank takes part in the removal)
        v, _ = dem.synchronized_velocities()
        for p in gone:
            self.exits.append((dem.time, int(st.ids[p]), st.position[p].copy(), v[p].copy()))
        dem.remove_particles(st.ids[gone])
