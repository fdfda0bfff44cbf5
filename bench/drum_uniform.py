"""The paper's drum benchmark (SPEC §6.1) on one core.

N uniform 1 mm nylon spheres (1140 kg/m³, e = 0.77, μ = 0.4, k_n = 5e4 N/m,
k_t = 2/7 k_n) in the closed drum D = 50 mm, L = 90 mm turning at 0.93 rev/s about x.
As the LIGGGHTS anchor does: a jittered lattice filled from the bottom settles with
soft springs (k_n = 200 N/m, Δt = 1e-5 s, the drum turning), then relaxes 2,000 steps
at k_n = 5e4 N/m, Δt = 5e-7 s; then 1,000 steps at Δt = 5e-7 s are timed.

``--mixture`` runs a 50/50 (by number) mixture of 1 mm and 2 mm particles instead.

    python bench/drum_uniform.py --n 10000,30000,100000
    python bench/drum_uniform.py --mixture --n 10000,30000

Writes bench/results/drum_uniform.csv (or drum_mixture.csv) and a PNG of time against
N.  Settled beds are cached in bench/results/cache/ (delete it to settle again).
"""
from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from coupling.fill import fill_drum
from particles.dem import DEM
from particles.species import Species
from particles.state import ParticleState
from particles.walls import Drum

RESULTS = Path(__file__).resolve().parent / "results"
DRUM = Drum(diameter=0.050, length=0.090, axis=(1.0, 0.0, 0.0), angular_velocity=0.93 * 2 * math.pi)
KN_SOFT, DT_SOFT = 200.0, 1.0e-5
KN, DT = 5.0e4, 5.0e-7


def species_for(kn: float, mixture: bool):
    small = Species("nylon-1mm", 1.0e-3, 1140.0, 0.77, 0.4, kn)
    if not mixture:
        return [small]
    return [small, Species("nylon-2mm", 2.0e-3, 1140.0, 0.77, 0.4, kn)]


def settled_bed(n: int, mixture: bool, soft_steps: int, log) -> ParticleState:
    cache = RESULTS / "cache" / f"{'mix' if mixture else 'uni'}_{n}_{soft_steps}.npz"
    sp_soft = species_for(KN_SOFT, mixture)
    if cache.exists():
        data = np.load(cache)
        return ParticleState(**{k: data[k] for k in data.files})
    counts = [n] if not mixture else [n - n // 2, n // 2]
    state = fill_drum(DRUM, sp_soft, counts, method="lattice", arrangement="mixed", seed=12345,
                      gap=0.10, jitter=0.04)
    t0 = time.perf_counter()
    dem = DEM(sp_soft, state, walls=[DRUM], dt=DT_SOFT)
    dem.step(soft_steps)
    v, w = dem.synchronized_velocities()
    state = dem.state
    state.velocity, state.angular_velocity = v, w
    dem = DEM(species_for(KN, mixture), state, walls=[DRUM], dt=DT)
    dem.step(2000)
    v, w = dem.synchronized_velocities()
    state = dem.state
    state.velocity, state.angular_velocity = v, w
    log(f"  settled N={n} in {time.perf_counter() - t0:.1f} s")
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez(cache, **{k: getattr(state, k) for k in
                       ("position", "velocity", "angular_velocity", "radius", "mass", "inertia",
                        "species", "ids")})
    return state


def time_bed(state: ParticleState, mixture: bool, steps: int, repeats: int):
    best = math.inf
    for _ in range(repeats):
        st = state.take(np.arange(state.n))
        dem = DEM(species_for(KN, mixture), st, walls=[DRUM], dt=DT)
        dem.step(5)     # compile and warm caches outside the timing
        t0 = time.perf_counter()
        dem.step(steps)
        best = min(best, time.perf_counter() - t0)
    return best, dem


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", default="500,1000,3000,10000,30000,100000",
                    help="comma-separated particle counts")
    ap.add_argument("--steps", type=int, default=1000, help="timed steps")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per N (the fastest is kept)")
    ap.add_argument("--soft-steps", type=int, default=None,
                    help="settling steps with soft springs (default 30000, 20000 for N >= 100000)")
    ap.add_argument("--mixture", action="store_true", help="50/50 mixture of 1 mm and 2 mm particles")
    ap.add_argument("--out", default=None, help="CSV path")
    args = ap.parse_args(argv)
    try:
        ns = [int(x) for x in args.n.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--n must be comma-separated integers; got {args.n!r}")
    if not ns or min(ns) <= 0:
        ap.error(f"--n must list positive particle counts; got {args.n!r}")
    if args.steps <= 0:
        ap.error(f"--steps must be > 0; got {args.steps}")
    name = "drum_mixture" if args.mixture else "drum_uniform"
    out = Path(args.out) if args.out else RESULTS / f"{name}.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    log = lambda s: print(s, flush=True)
    rows = []
    for n in ns:
        soft = args.soft_steps if args.soft_steps is not None else (20000 if n >= 100000 else 30000)
        state = settled_bed(n, args.mixture, soft, log)
        seconds, dem = time_bed(state, args.mixture, args.steps, args.repeats)
        rate = n * args.steps / seconds
        row = dict(n=n, ranks=1, steps=args.steps, seconds=round(seconds, 4),
                   particle_steps_per_s=f"{rate:.4g}",
                   bytes_per_particle=round(dem.memory_bytes() / n, 1))
        rows.append(row)
        log(f"N={n:>7} {seconds:8.3f} s / {args.steps} steps  {rate:.3g} particle-steps/s  "
            f"{row['bytes_per_particle']} B/particle  contacts {dem.n_contacts} wall {dem.n_wall_contacts} "
            f"rebuilds {dem.rebuilds}")
    with open(out, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot(rows, out.with_suffix(".png"), name)
    log(f"wrote {out} and {out.with_suffix('.png')}")


def plot(rows, path, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = np.array([r["n"] for r in rows], float)
    s = np.array([r["seconds"] for r in rows], float)
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.loglog(n, s, "o-", label="bfcdem, 1 rank")
    if len(n) > 1:
        ax.loglog(n, s[-1] * n / n[-1], "k:", label="linear in N")
    ax.set_xlabel("particles N")
    ax.set_ylabel(f"seconds per {rows[0]['steps']} steps")
    ax.set_title(title.replace("_", " "))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    sys.exit(main())
