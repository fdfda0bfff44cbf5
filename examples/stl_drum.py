"""A drum given as an STL file: the same fill settled in the analytic drum and in its mesh.

The drum (40 mm across, 24 mm long, axis along x, turning at π rad/s) is written as a
binary STL of 96 × 8 facets with two end fans (``grids.cylinder_surface``, normals into
the drum), read back as a mesh wall whose surface turns with it
(``Simulation.add_mesh_wall(..., moves="surface")``: the triangles stay, the wall
velocity at a contact is Ω × x), and filled with 400 spheres of 2 mm.  The same fill is
run for 0.4 s in the analytic ``Drum``; the bed's centroid and its spread come out the
same within a fraction of a diameter (the facets' sagitta is 5 µm).

Run it as ``python examples/stl_drum.py [FOLDER]``; it writes FOLDER/drum.stl (default: a
temporary folder) and prints the centroid of each bed (a few seconds on one core).
"""
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

import grids
from coupling import Drum, Simulation, Species, fill_drum

NYLON = Species("nylon", diameter=2.0e-3, density=1140.0, restitution=0.77, friction=0.4,
                normal_stiffness=2.0e3)
DRUM = Drum(diameter=0.040, length=0.024, angular_velocity=math.pi)
COUNT = 400
TIME_STEP = 1.0e-5
DURATION = 0.4


def settled_bed(walls=(), mesh=None) -> np.ndarray:
    """The positions after DURATION in ``walls`` plus the mesh wall from the file ``mesh``."""
    sim = Simulation([NYLON], walls=list(walls), dt=TIME_STEP)
    if mesh is not None:
        sim.add_mesh_wall(mesh, angular_velocity=(DRUM.angular_velocity, 0.0, 0.0), moves="surface")
    sim.add_state(fill_drum(DRUM, [NYLON], [COUNT], seed=1))
    sim.run(duration=DURATION)
    return sim.state()["position"]


def main(folder=None) -> dict:
    """Both beds: their centroids [m], spreads [m] and how many spheres stay inside."""
    folder = Path(folder or tempfile.mkdtemp())
    stl = grids.cylinder_surface(DRUM.diameter, DRUM.length, 96, 8).write(folder / "drum.stl")
    beds = {"analytic": settled_bed([DRUM]), "stl": settled_bed(mesh=stl)}
    out = {}
    for name, p in beds.items():
        out[name] = {"centroid": p.mean(axis=0), "spread": p.std(axis=0),
                     "inside": int(DRUM.contains(p, np.full(len(p), 0.5 * NYLON.diameter * 0.99)).sum())}
    return out


if __name__ == "__main__":
    for name, r in main(sys.argv[1] if len(sys.argv) > 1 else None).items():
        c = 1e3 * r["centroid"]
        print(f"{name:>8}: centroid [{c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}] mm, spread "
              f"{1e3 * r['spread'][2]:.3f} mm (z), {r['inside']} of {COUNT} inside")
