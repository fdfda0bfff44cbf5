"""What one-way coupling adds to a step of the drum benchmark.

The dense settled uniform beds of ``bench/drum_uniform.py`` (its default protocol); the air in the drum turning as a
solid body at 0.93 rev/s on the 4-sub-block drum grid (``grids.drum``); drag
(Schiller–Naumann), Magnus lift (Oesterlé–Bui Dinh), damping torque (Dennis et al.)
and buoyancy.  Times 1,000 steps without and with the coupling, for the default
coupling interval (from the particles' response time) and for an interval of 1 step.

    python bench/fluid_cost.py --n 10000,30000,100000 --repeats 5

The runs without coupling, with the default interval and with an interval of 1 take
turns, ``--repeats`` times, and the fastest of each is kept: the machine's speed drifts
by ±15 % from minute to minute, as much as the cost measured.

Writes bench/results/fluid_cost.csv (n, interval, seconds, contact_seconds, added_fraction,
fluid_ns_per_particle_step).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import drum_uniform as du  # noqa: E402
from table import write_rows  # noqa: E402

import fluid  # noqa: E402
import grids  # noqa: E402
from coupling.fluid_coupling import FluidCoupling  # noqa: E402
from particles.dem import DEM  # noqa: E402
from particles.fluid_forces import FluidForceModel  # noqa: E402


def run(state, steps, interval, grid, flow, model):
    dem = DEM(du.species_for(du.KN, False), state.take(np.arange(state.n)), walls=[du.DRUM], dt=du.DT)
    coupling = None
    if interval != 0:
        coupling = FluidCoupling(grid, flow, model, interval=None if interval < 0 else interval).attach(dem)
    dem.step(5)
    t0 = time.perf_counter()
    dem.step(steps)
    return time.perf_counter() - t0, (coupling.interval if coupling else 0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", default="10000,30000,100000")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5, help="turns of the three runs (the fastest of each kept)")
    args = ap.parse_args(argv)
    if args.repeats < 1 or args.steps < 1:
        ap.error("--repeats and --steps must be at least 1")
    grid = grids.drum(angular_velocity=0.93 * 2 * math.pi)
    flow = fluid.SolidBodyRotation((0.93 * 2 * math.pi, 0.0, 0.0))
    model = FluidForceModel(fluid.AIR, drag="schiller-naumann", lift="oesterle-bui-dinh",
                            torque="dennis-singh-ingham")
    rows = []
    for n in [int(x) for x in args.n.split(",")]:
        state = du.dense_bed(n, False, 20000 if n >= 100000 else 30000, print)
        fastest, used = {}, {}
        for _ in range(args.repeats):
            for interval in (0, -1, 1):
                seconds, k = run(state, args.steps, interval, grid, flow, model)
                fastest[interval] = min(seconds, fastest.get(interval, np.inf))
                used[interval] = k
        base = fastest[0]
        for interval in (-1, 1):
            seconds, k = fastest[interval], used[interval]
            added = seconds / base - 1
            rows.append(dict(n=n, interval=k, seconds=round(seconds, 4), contact_seconds=round(base, 4),
                             added_fraction=round(added, 4),
                             fluid_ns_per_particle_step=round((seconds - base) / (n * args.steps) * 1e9, 2)))
            print(f"N={n:>7} interval={k:>3}  contact {base:.3f} s  coupled {seconds:.3f} s  "
                  f"+{100 * added:.1f} %", flush=True)
    write_rows(HERE / "results" / "fluid_cost.csv", rows)


if __name__ == "__main__":
    sys.exit(main())
