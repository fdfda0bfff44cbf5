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
the same state.  ``--walls mesh`` times the LIGGGHTS anchor's STL drum as a static
triangle mesh turning with the drum, on a bed settled in that mesh.  Dense rows go to
bench/results/drum_dense.csv (a run replaces the rows of its sizes and walls).

``--mixture`` runs a 50/50 (by number) mixture of 1 mm and 2 mm particles instead.

    python bench/drum_uniform.py --n 10000,30000,100000 [--walls mesh]
    python bench/drum_uniform.py --mixture --n 10000,30000

Writes bench/results/drum_dense.csv (drum_uniform_soft.csv with ``--protocol soft``,
drum_mixture.csv with ``--mixture``) and a PNG of time against N.  Settled beds are
cached in bench/results/cache/ (delete it to settle again).
"""
from __future__ import annotations

import argparse
import csv
import math
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from coupling.fill import fill_drum
from particles.dem import DEM
from particles.laws import ContactLaws, WallMaterial
from particles.species import Species
from particles.state import PARTICLE_FIELDS, ParticleState
from particles.walls import Drum, Triangles

RESULTS = Path(__file__).resolve().parent / "results"
#: the LIGGGHTS anchor's drum mesh generator (64 segments around, 15 along, graded end caps)
ANCHOR_STL = Path(__file__).resolve().parents[2] / "shared" / "anchors" / "liggghts" / "gen_drum_stl.py"
DRUM = Drum(diameter=0.050, length=0.090, axis=(1.0, 0.0, 0.0), angular_velocity=0.93 * 2 * math.pi)
KN_SOFT, DT_SOFT = 200.0, 1.0e-5
KN, DT = 5.0e4, 5.0e-7


def species_for(kn: float, mixture: bool, law: str = "linear"):
    """The nylon species under springs k_n, or with ``law`` "hertz-mindlin" the
    material whose Hertz contact lasts as long as the k_n one (:func:`matching_modulus`)."""
    if law == "hertz-mindlin":
        E = matching_modulus(kn)
        sizes = [Species(f"nylon-{d:g}mm", d * 1e-3, 1140.0, 0.77, 0.4, youngs_modulus=E, poisson_ratio=POISSON)
                 for d in (1, 2)]
    else:
        sizes = [Species(f"nylon-{d:g}mm", d * 1e-3, 1140.0, 0.77, 0.4, kn) for d in (1, 2)]
    return sizes if mixture else sizes[:1]


#: the hertz-mindlin rows' material: Poisson's ratio of nylon, and the Young's modulus
#: whose elastic impact at the dense beds' mean speed lasts as long as the linear law's
POISSON, IMPACT_SPEED = 0.3, 0.05


def matching_modulus(kn: float, speed: float = IMPACT_SPEED, nu: float = POISSON) -> float:
    """E of two 1 mm nylon spheres whose Hertz impact at ``speed`` lasts
    2.868 (m*²/(R* E*² v))^{1/5} = π √(m*/k_n), the linear contact's duration."""
    m = 1140.0 * math.pi / 6.0 * 1e-9 / 2.0
    r = 0.25e-3
    duration = math.pi * math.sqrt(m / kn)
    e_star = math.sqrt(2.868**5 * m * m / (r * speed * duration**5))
    return 2.0 * (1.0 - nu * nu) * e_star


def contact_laws(law: str, kn: float = KN):
    return law if law == "linear" else ContactLaws(law, wall_material=WallMaterial(matching_modulus(kn), POISSON))


def cached_bed(cache: Path, settle) -> ParticleState:
    """The bed stored at ``cache``, or ``settle()``'s, stored there."""
    if cache.exists():
        data = np.load(cache)
        return ParticleState(**{k: data[k] for k in data.files})
    state = settle()
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez(cache, **{k: getattr(state, k) for k in PARTICLE_FIELDS})
    return state


def lattice_fill(n: int, mixture: bool) -> ParticleState:
    """The anchor's start: a jittered lattice filled from the bottom, at rest."""
    counts = [n] if not mixture else [n - n // 2, n // 2]
    return fill_drum(DRUM, species_for(KN_SOFT, mixture), counts, method="lattice", arrangement="mixed",
                     seed=12345, gap=0.10, jitter=0.04)


def settled_bed(n: int, mixture: bool, soft_steps: int, log) -> ParticleState:
    """The older protocol's bed: soft springs, then 2,000 stiff steps."""
    def settle():
        t0 = time.perf_counter()
        dem = DEM(species_for(KN_SOFT, mixture), lattice_fill(n, mixture), walls=[DRUM], dt=DT_SOFT)
        dem.step(soft_steps)
        dem = DEM(species_for(KN, mixture), dem.owned_snapshot(), walls=[DRUM], dt=DT)
        dem.step(2000)
        log(f"  settled N={n} in {time.perf_counter() - t0:.1f} s")
        return dem.owned_snapshot()

    return cached_bed(RESULTS / "cache" / f"{'mix' if mixture else 'uni'}_{n}_{soft_steps}.npz", settle)


def drum_mesh() -> Triangles:
    """The anchor's STL drum as a static triangle mesh whose surface turns with the drum
    (LIGGGHTS's ``surface_ang_vel``): each triangle oriented to face the drum's inside,
    its wall velocity Ω × (x − centre) about the drum's axis."""
    import meshio

    stl = RESULTS / "cache" / "drum.stl"
    if not stl.exists():
        if not ANCHOR_STL.exists():
            raise SystemExit(f"--walls mesh needs the anchor's {ANCHOR_STL} to write the drum's STL")
        stl.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, str(ANCHOR_STL), str(stl), "0.050", "0.090", "64", "15"], check=True,
                       capture_output=True)
    mesh = meshio.read(stl)
    tri = np.ascontiguousarray(mesh.points[mesh.cells_dict["triangle"]], dtype=np.float64)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    centroid = tri.mean(axis=1)
    inward = np.einsum("ij,ij->i", normal, np.asarray(DRUM.centre) - centroid) > 0
    tri[~inward] = tri[~inward][:, [0, 2, 1]]
    spin = np.broadcast_to(DRUM.angular_velocity * np.asarray(DRUM.axis, float), tri[:, 0].shape)
    return Triangles(tri, angular_velocity=spin, origin=np.zeros_like(spin), name="drum mesh")


def drum_walls(walls: str) -> list:
    return [DRUM] if walls == "analytic" else [drum_mesh()]


#: the dense protocol (the anchor's run.sh dense_settle)
STAGES, STAGE_STEPS, STIFF_STEPS = 16, 1500, 4000


def restaged(dem: DEM, species, dt: float, walls: list) -> DEM:
    """The bed of ``dem`` under other springs and another time step, its tangential
    springs carried over (as LIGGGHTS keeps its history when the coefficients change)."""
    state = dem.state_dict()
    v, w = dem.synchronized_velocities()
    state.update(particle_velocity=v, particle_angular_velocity=w, synchronized=True, dt=dt,
                 force_acc=np.zeros_like(state["force_acc"]), torque_acc=np.zeros_like(state["torque_acc"]))
    new = DEM(species, dem.owned_snapshot(), walls=walls, dt=dt)
    new.load_state(state)
    new.compute_forces()
    return new


def dense_bed(n: int, mixture: bool, soft_steps: int, log, walls: str = "analytic") -> ParticleState:
    """The bed settled by the dense protocol in the drum's analytic walls or its mesh."""
    def settle():
        t0 = time.perf_counter()
        wall_list = drum_walls(walls)
        dem = DEM(species_for(KN_SOFT, mixture), lattice_fill(n, mixture), walls=wall_list, dt=DT_SOFT)
        dem.step(soft_steps)
        for i in range(1, STAGES + 1):
            kn = KN_SOFT * (KN / KN_SOFT) ** (i / STAGES)
            dem = restaged(dem, species_for(kn, mixture), DT * math.sqrt(KN / kn), wall_list)
            dem.step(STAGE_STEPS)
        dem = restaged(dem, species_for(KN, mixture), DT, wall_list)
        dem.step(STIFF_STEPS)
        log(f"  settled N={n} (dense, {walls} walls) in {time.perf_counter() - t0:.1f} s: "
            f"{dem.n_contacts / n:.3f} pair contacts per particle")
        return dem.owned_snapshot()

    mesh = "_mesh" if walls == "mesh" else ""
    return cached_bed(RESULTS / "cache" / f"dense_{'mix' if mixture else 'uni'}_{n}_{soft_steps}{mesh}.npz", settle)


def bed_figures(dem: DEM) -> dict:
    """Contacts per particle (pair, wall) and the mean speed of the bed now."""
    v, _ = dem.synchronized_velocities()
    n = dem.n_owned
    return dict(contacts_per_particle=dem.n_contacts / n, wall_contacts_per_particle=dem.n_wall_contacts / n,
                mean_speed=float(np.mean(np.linalg.norm(v[:n], axis=1))))


def time_bed(state: ParticleState, mixture: bool, steps: int, repeats: int, walls: str = "analytic",
             law: str = "linear"):
    best = math.inf
    for _ in range(repeats):
        st = state.take(np.arange(state.n))
        dem = DEM(species_for(KN, mixture, law), st, walls=drum_walls(walls), dt=DT, law=contact_laws(law))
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
    ap.add_argument("--walls", choices=("analytic", "mesh"), default="analytic",
                    help="the drum's analytic cylinder, or the anchor's STL as a static mesh turning with it "
                         "(dense protocol only)")
    ap.add_argument("--protocol", choices=("dense", "soft"), default="dense",
                    help="settling protocol: dense (stiffening springs, the default) or soft (the older one)")
    ap.add_argument("--law", choices=("linear", "hertz-mindlin"), default="linear",
                    help="the contact law of the timed steps (the bed is settled with the linear law); "
                         "hertz-mindlin takes the material whose contact lasts as long as the linear one's at "
                         f"{IMPACT_SPEED} m/s")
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
    if args.walls == "mesh" and args.protocol == "soft":
        ap.error("--walls mesh is timed on dense beds only; allowed: --protocol dense")
    name = "drum_mixture" if args.mixture else "drum_dense"
    name = "drum_uniform_soft" if args.protocol == "soft" and not args.mixture else name
    out = Path(args.out) if args.out else RESULTS / f"{name}.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    def log(text):
        print(text, flush=True)
    rows = []
    for n in ns:
        soft = args.soft_steps if args.soft_steps is not None else (20000 if n >= 100000 else 30000)
        if args.protocol == "dense":
            state = dense_bed(n, args.mixture, soft, log, args.walls)
        else:
            state = settled_bed(n, args.mixture, soft, log)
        seconds, dem, start = time_bed(state, args.mixture, args.steps, args.repeats, args.walls, args.law)
        end = bed_figures(dem)
        rate = n * args.steps / seconds
        row = dict(n=n, ranks=1, walls=args.walls, law=args.law, steps=args.steps, seconds=round(seconds, 4),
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
    rows = merged(out, rows)
    with open(out, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot([r for r in rows if r["walls"] == args.walls and r["law"] == args.law], out.with_suffix(".png"), name)
    log(f"wrote {out} and {out.with_suffix('.png')}")


def merged(path: Path, rows: list[dict]) -> list[dict]:
    """The table at ``path`` with ``rows`` in place of its rows of the same (n, ranks,
    walls, law): runs of the analytic drum and of its mesh, of either law, or of other
    sizes, add up (rows written before the law column are the linear law's)."""
    def key(r):
        return int(r["n"]), int(r["ranks"]), r["walls"], r["law"]

    new = {key(r) for r in rows}
    old = []
    if path.exists():
        with open(path, newline="") as f:
            for r in csv.DictReader(f):
                r.setdefault("law", "linear")
                if set(r) == set(rows[0]) and key(r) not in new:
                    old.append({k: r[k] for k in rows[0]})
    return sorted(old + rows, key=key)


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
