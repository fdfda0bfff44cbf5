"""What one-way coupling adds to a step of the drum benchmark.

The dense settled uniform beds of ``bench/drum_uniform.py`` (its default protocol); the air in the drum turning as a
solid body at 0.93 rev/s on the 4-sub-block drum grid (``grids.drum``); drag
(Schiller–Naumann), Magnus lift (Oesterlé–Bui Dinh), damping torque (Dennis et al.)
and buoyancy.  Times 1,000 steps without and with the coupling, for the default
coupling interval (from the particles' response time) and for an interval of 1 step.

    python bench/fluid_cost.py --n 10000,30000,100000 --repeats 5

The runs without coupling, with the default interval and with an interval of 1 take
turns, ``--repeats`` times, and the fastest of each is kept: the machine's speed drifts
by ±15 % from minute to minute, as much as the cost measured.  Each turn's coupled runs
are also set against the same turn's run without coupling: the added fraction's
smallest, median and largest over the turns show the spread.  With an interval of 1
every step is an update, so that row's ns per particle and step is the cost of one
update per particle (plus a step run from Python rather than in the compiled loop).

Writes bench/results/fluid_cost.csv (n, interval, seconds, contact_seconds, added_fraction,
fluid_ns_per_particle_step from the fastest runs; added_min, added_median, added_max and
ns_per_particle_step_median from the turns).

    python bench/fluid_cost.py --n 10000,30000 --breakdown

times the parts of one update instead (interval 1, the bed after 5 steps): the whole
update, the fused kernel alone, and the pieces it fuses as separate passes (the
sampler's location, then its interpolation, and the laws' kernel), in ns per particle;
and, last, one update as it runs inside a coupled run of 1,000 steps at the default
interval (each update timed where it falls, after the interval's steps have taken the
caches) beside the same update called back to back.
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


def timed(call, repeats):
    """(fastest, median) seconds of ``repeats`` calls."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        call()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times))


def breakdown(state, grid, flow, model, repeats=40):
    """ns per particle of one update and of its parts, as {part: (fastest, median)}."""
    dem = DEM(du.species_for(du.KN, False), state.take(np.arange(state.n)), walls=[du.DRUM], dt=du.DT)
    coupling = FluidCoupling(grid, flow, model, interval=1).attach(dem)
    dem.step(5)
    st, n = dem.state, dem.n_owned
    sampler, cache = coupling.sampler, coupling._location_cache(dem, n)
    x = np.ascontiguousarray(st.position[:n])
    status, u, w = np.empty(n, np.int64), np.empty((n, 3)), np.empty((n, 3))
    force, torque = np.zeros((n, 3)), np.zeros((n, 3))

    def update():
        dem.external_force[:] = 0.0
        dem.external_torque[:] = 0.0
        coupling(dem)

    parts = {"whole update (FluidCoupling.__call__, the held arrays zeroed)": update}
    if hasattr(coupling, "_add_on_grid"):
        parts["  the fused kernel and its Python around it"] = lambda: coupling._add_on_grid(dem, n)
    parts.update({
        "  pieces as separate passes: location (sampler kernel, locate only)":
            lambda: sampler._kernel(x, cache, status, -1, u, w),
        "  location + mapped interpolation (sampler kernel)": lambda: sampler._kernel(x, cache, status, 0, u, w),
        "  the laws (FluidForceModel.add_to)":
            lambda: model.add_to(u, w, st.velocity[:n], st.angular_velocity[:n], st.radius[:n], st.mass[:n],
                                 dem.gravity, force, torque),
    })
    for call in parts.values():
        call()
    times = {name: tuple(t / n * 1e9 for t in timed(call, repeats)) for name, call in parts.items()}
    times["one update inside a coupled run (default interval), after its steps"] = in_situ(state, grid, flow, model)
    return times


def in_situ(state, grid, flow, model, steps=1000):
    """(fastest, median) ns per particle of the updates of a coupled run at the default
    interval, each timed where the run makes it."""
    dem = DEM(du.species_for(du.KN, False), state.take(np.arange(state.n)), walls=[du.DRUM], dt=du.DT)
    update, seconds = FluidCoupling(grid, flow, model).attach(dem), []
    dem.step(5)

    def timed_update(engine):
        t0 = time.perf_counter()
        update(engine)
        seconds.append(time.perf_counter() - t0)

    dem.external_forces[0] = timed_update
    dem.step(steps)
    return min(seconds) / dem.n_owned * 1e9, float(np.median(seconds)) / dem.n_owned * 1e9


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", default="10000,30000,100000")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5, help="turns of the three runs (the fastest of each kept)")
    ap.add_argument("--breakdown", action="store_true", help="time the parts of one update instead")
    ap.add_argument("--out", default=str(HERE / "results" / "fluid_cost.csv"), help="the CSV file written")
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
        if args.breakdown:
            print(f"N={n}: ns per particle of one update (fastest, median of 40 calls)")
            for name, (fastest, median) in breakdown(state, grid, flow, model).items():
                print(f"  {name:70s} {fastest:7.1f} {median:7.1f}", flush=True)
            continue
        turns, used = {0: [], -1: [], 1: []}, {}
        for _ in range(args.repeats):
            for interval in (0, -1, 1):
                seconds, k = run(state, args.steps, interval, grid, flow, model)
                turns[interval].append(seconds)
                used[interval] = k
        base = min(turns[0])
        for interval in (-1, 1):
            seconds, k = min(turns[interval]), used[interval]
            added = seconds / base - 1
            paired = np.array(turns[interval]) / np.array(turns[0]) - 1
            paired_ns = (np.array(turns[interval]) - np.array(turns[0])) / (n * args.steps) * 1e9
            rows.append(dict(n=n, interval=k, seconds=round(seconds, 4), contact_seconds=round(base, 4),
                             added_fraction=round(added, 4),
                             fluid_ns_per_particle_step=round((seconds - base) / (n * args.steps) * 1e9, 2),
                             added_min=round(float(paired.min()), 4), added_median=round(float(np.median(paired)), 4),
                             added_max=round(float(paired.max()), 4),
                             ns_per_particle_step_median=round(float(np.median(paired_ns)), 2)))
            print(f"N={n:>7} interval={k:>3}  contact {base:.3f} s  coupled {seconds:.3f} s  "
                  f"+{100 * added:.1f} % (fastest runs); turn by turn +{100 * paired.min():.1f} / "
                  f"{100 * np.median(paired):.1f} / {100 * paired.max():.1f} % (min / median / max), "
                  f"{np.median(paired_ns):.1f} ns per particle and step (median)", flush=True)
    if rows:
        write_rows(args.out, rows)


if __name__ == "__main__":
    sys.exit(main())
