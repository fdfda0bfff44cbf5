"""Wall-list build and wall forces: the grid's triangle drum against the analytic drum.

~30,000 spheres (d = 1.5 mm) filled on a lattice in the paper's drum and let settle at
the bottom (against the analytic drum), then, on that one state, the time of
``build_wall_list`` (one call per rebuild) and of ``wall_forces`` (one call per step)
for each wall: the analytic ``Drum`` (3 elements) and the drum grid's wall triangles
at two resolutions.  Writes bench/results/mesh_wall.csv.

    python bench/mesh_wall.py [--particles 30000] [--settle 3000]
"""
import argparse
import math
import time
import warnings
from pathlib import Path

import numpy as np
from table import write_rows

import grids
from coupling import fill_drum
from particles import walls as W
from particles.dem import DEM
from particles.species import Species
from particles.timestep import ContactResolutionWarning

D, L = 0.05, 0.09


def best_of(f, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t)
    return min(times), out


def time_wall(name, wall, dem):
    """The times of build_wall_list and wall_forces for one wall on dem's state, as a row."""
    st = dem.state
    ws = W.WallSet(wall)
    args_b = (st.position, st.radius, ws.element_type, ws.element_params, dem.skin, 40 * st.n)
    W.build_wall_list(*args_b)                       # compile
    t_build, (rs, el, over) = best_of(lambda: W.build_wall_list(*args_b), 5)
    assert not over
    el = el[: rs[-1]].copy()
    walls = W.new_wall_list(rs, el, ws)
    sums = dem.sums._replace(rows=np.zeros_like(dem.sum_rows))

    def call():
        return W.wall_forces(dem.bodies, sums, walls, dem.wall_law, dem.dt)

    call()
    t_forces, (n_contacts, _) = best_of(call, 20)
    t_brute = float("nan")
    if ws.n_elements < 10000:
        t_brute, ref = best_of(lambda: W.build_wall_list_brute_force(*args_b), 1)
        assert np.array_equal(ref[0], rs) and np.array_equal(ref[1][: rs[-1]], el)
    print(f"{name:>16}: {ws.n_elements:6d} elements, {len(el):6d} candidates, {n_contacts:5d} contacts; "
          f"build_wall_list {1e3 * t_build:7.2f} ms (brute force {1e3 * t_brute:8.0f} ms), "
          f"wall_forces {1e3 * t_forces:6.2f} ms per step")
    return dict(wall=name, elements=ws.n_elements, particles=st.n, candidates=len(el), contacts=n_contacts,
                build_wall_list_ms=1e3 * t_build, brute_force_ms=1e3 * t_brute, wall_forces_ms=1e3 * t_forces)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--particles", type=int, default=30000)
    ap.add_argument("--settle", type=int, default=4000, help="steps of 5 µs to settle")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "mesh_wall.csv"))
    args = ap.parse_args()
    sp = [Species("s", 1.5e-3, 1140.0, 0.77, 0.4, 5e4)]
    drum = W.Drum(D, L, angular_velocity=0.93 * 2 * math.pi)
    state = fill_drum(drum, sp, [args.particles])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContactResolutionWarning)
        dem = DEM(sp, state, walls=[drum], dt=5e-6)
    t = time.perf_counter()
    dem.step(args.settle)
    print(f"settled {state.n} particles for {args.settle} steps in {time.perf_counter() - t:.1f} s; "
          f"{dem.n_wall_contacts} wall contacts")
    walls = {"analytic drum": [drum]}
    for around, axial in ((48, 72), (192, 144)):
        wt = grids.wall_triangles(grids.drum(D, L, cells_around=around, cells_axial=axial,
                                             angular_velocity=drum.angular_velocity))
        walls[f"mesh {around}x{axial}"] = [W.Triangles(wt.vertices, wt.velocity, wt.angular_velocity, wt.origin)]
    rows = [time_wall(name, wall, dem) for name, wall in walls.items()]
    write_rows(args.out, rows)


if __name__ == "__main__":
    main()
