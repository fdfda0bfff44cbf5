"""The paper's drum benchmark (SPEC §6.1) on one core.

N uniform 1 mm nylon spheres (1140 kg/m³, e = 0.77, μ = 0.4, k_n = 5e4 N/m,
k_t = 2/7 k_n) in the closed drum D = 50 mm, L = 90 mm turning at 0.93 rev/s about x.
As the LIGGGHTS anchor's dense protocol does (``in.settle_dense``): a jittered lattice
filled from the bottom settles with soft springs (k_n = 200 N/m, Δt = 1e-5 s, the drum
turning; 30,000 steps, 20,000 from N = 100,000), then the springs stiffen in 16
geometric stages of 1,500 steps to k_n = 5e4 N/m (Δt = 5e-7 s √(5e4/k_n), about 15
steps per contact, the springs carried from stage to stage), then 4,000 steps at
k_n = 5e4 N/m, Δt = 5e-7 s; then 1,000 steps at Δt = 5e-7 s are timed.  No stage
releases a large stored overlap, so the timed bed is at rest in contact, as a bed in a
turning drum is.  ``--protocol soft`` is the older protocol (soft springs, then 2,000
stiff steps), whose timed bed still bounces.

Each row records the contacts per particle (pair and wall) and the mean speed at the
start and the end of the timed steps, so that a reader can check that two codes timed
the same state.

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


#: the dense protocol (the anchor's run.sh dense_settle)
STAGES, STAGE_STEPS, STIFF_STEPS = 16, 1500, 4000


def restaged(dem: DEM, species, dt: float) -> DEM:
    """The bed of ``dem`` under other springs and another time step, its tangential
    springs carried over (as LIGGGHTS keeps its history when the coefficients change)."""
    state = dem.state_dict()
    v, w = dem.synchronized_velocities()
    state.update(particle_velocity=v, particle_angular_velocity=w, synchronized=True, dt=dt,
                 force_acc=np.zeros_like(state["force_acc"]), torque_acc=np.zeros_like(state["torque_acc"]))
    new = DEM(species, dem.owned_snapshot(), walls=[DRUM], dt=dt)
    new.load_state(state)
    new.compute_forces()
    return new


def dense_bed(n: int, mixture: bool, soft_steps: int, log) -> ParticleState:
    cache = RESULTS / "cache" / f"dense_{'mix' if mixture else 'uni'}_{n}_{soft_steps}.npz"
    if cache.exists():
        data = np.load(cache)
        return ParticleState(**{k: data[k] for k in data.files})
    counts = [n] if not mixture else [n - n // 2, n // 2]
    state = fill_drum(DRUM, species_for(KN_SOFT, mixture), counts, method="lattice", arrangement="mixed",
                      seed=12345, gap=0.10, jitter=0.04)
    t0 = time.perf_counter()
    dem = DEM(species_for(KN_SOFT, mixture), state, walls=[DRUM], dt=DT_SOFT)
    dem.step(soft_steps)
    for i in range(1, STAGES + 1):
        kn = KN_SOFT * (KN / KN_SOFT) ** (i / STAGES)
        dem = restaged(dem, species_for(kn, mixture), DT * math.sqrt(KN / kn))
        dem.step(STAGE_STEPS)
    dem = restaged(dem, species_for(KN, mixture), DT)
    dem.step(STIFF_STEPS)
    state = dem.owned_snapshot()
    log(f"  settled N={n} (dense) in {time.perf_counter() - t0:.1f} s: {dem.n_contacts / n:.3f} pair contacts "
        f"per particle")
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez(cache, **{k: getattr(state, k) for k in
                       ("position", "velocity", "angular_velocity", "radius", "mass", "inertia",
                        "species", "ids")})
    return state


def bed_figures(dem: DEM) -> dict:
    """Contacts per particle (pair, wall) and the mean speed of the bed now."""
    v, _ = dem.synchronized_velocities()
    n = dem.n_owned
    return dict(contacts_per_particle=dem.n_contacts / n, wall_contacts_per_particle=dem.n_wall_contacts / n,
                mean_speed=float(np.mean(np.linalg.norm(v[:n], axis=1))))


def time_bed(state: ParticleState, mixture: bool, steps: int, repeats: int):
    best = math.inf
    for _ in range(repeats):
        st = state.take(np.arange(state.n))
        dem = DEM(species_for(KN, mixture), st, walls=[DRUM], dt=DT)
        dem.step(5)     # compile and warm caches outside the timing
        start = bed_figures(dem)
        t0 = time.perf_counter()
        dem.step(steps)
        best = min(best, time.perf_counter() - t0)
    return best, dem, start


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", default="500,1000,3000,10000,30000,100000",
                    help="comma-separated particle counts")
    ap.add_argument("--steps", type=int, default=1000, help="timed steps")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per N (the fastest is kept)")
    ap.add_argument("--soft-steps", type=int, default=None,
                    help="settling steps with soft springs (default 30000, 20000 for N >= 100000)")
    ap.add_argument("--mixture", action="store_true", help="50/50 mixture of 1 mm and 2 mm particles")
    ap.add_argument("--protocol", choices=("dense", "soft"), default="dense",
                    help="settling protocol: dense (stiffening springs, the default) or soft (the older one)")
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
    name = ("drum_mixture" if args.mixture else "drum_uniform") + ("_soft" if args.protocol == "soft" else "")
    out = Path(args.out) if args.out else RESULTS / f"{name}.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    def log(text):
        print(text, flush=True)
    rows = []
    for n in ns:
        soft = args.soft_steps if args.soft_steps is not None else (20000 if n >= 100000 else 30000)
        bed = dense_bed if args.protocol == "dense" else settled_bed
        state = bed(n, args.mixture, soft, log)
        seconds, dem, start = time_bed(state, args.mixture, args.steps, args.repeats)
        end = bed_figures(dem)
        rate = n * args.steps / seconds
        row = dict(n=n, ranks=1, walls="analytic", steps=args.steps, seconds=round(seconds, 4),
                   particle_steps_per_s=f"{rate:.4g}",
                   contacts_per_particle=round(end["contacts_per_particle"], 4),
                   wall_contacts_per_particle=round(end["wall_contacts_per_particle"], 4),
                   bytes_per_particle=round(dem.memory_bytes() / n, 1),
                   contacts_per_particle_start=round(start["contacts_per_particle"], 4),
                   mean_speed_start=round(start["mean_speed"], 5), mean_speed_end=round(end["mean_speed"], 5))
        rows.append(row)
        log(f"N={n:>7} {seconds:8.3f} s / {args.steps} steps  {rate:.3g} particle-steps/s  "
            f"{row['bytes_per_particle']} B/particle  contacts/particle {row['contacts_per_particle_start']} -> "
            f"{row['contacts_per_particle']} (wall {row['wall_contacts_per_particle']})  mean speed "
            f"{row['mean_speed_start']} -> {row['mean_speed_end']} m/s  rebuilds {dem.rebuilds}")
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
