"""Two source trees of bfcdem timed on the same dense drum bed, taking turns.

For an A/B of a change: ``--a`` and ``--b`` are two checkouts (say, ``git worktree add
../before HEAD~3``).  Each round runs the timed steps once with each tree, as its own
process with that tree first on ``PYTHONPATH`` (the serial DEM, or ``--ranks 2`` under
mpiexec), A first in odd rounds and B first in even ones; the bed is
``bench/drum_uniform.py``'s cached dense bed, built with the tree this script is in.
The child uses only names both trees have (``DEM``, ``ParallelDEM``, ``SlabLayout``,
``Species``, ``Drum``, ``Triangles``); ``--walls mesh`` times the anchor's STL drum as a
static mesh whose surface turns, on its own bed.  Each run records its time, contacts
per particle and mean speed at the end, so a reader can check that both trees
timed the same state; the paired ratio A/B is taken round by round (the machine's speed
drifts between minutes).

    python bench/compare_trees.py --a . --b ../before --n 10000 --steps 3000 --rounds 8 --ranks 1,2 [--walls mesh]

Writes bench/results/compare_trees.csv (tree,ranks,round,seconds,contacts_per_particle,
mean_speed) and prints, per rank count, the median, minimum and maximum of each tree and
of the paired ratio.
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"

CHILD = r'''
import math, os, sys, time
import numpy as np
from particles.species import Species
from particles.state import ParticleState
from particles.walls import Drum, Triangles
bed, steps, ranks, mesh = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
drum = Drum(diameter=0.050, length=0.090, axis=(1.0, 0.0, 0.0), angular_velocity=0.93 * 2 * math.pi)
walls = [drum]
if mesh != "-":                 # the drum as a static triangle mesh whose surface turns
    m = np.load(mesh)
    walls = [Triangles(m["vertices"], angular_velocity=m["angular_velocity"], origin=m["origin"])]
data = np.load(bed)
state = ParticleState(**{k: data[k] for k in data.files})
species = [Species("nylon-1mm", 1.0e-3, 1140.0, 0.77, 0.4, 5.0e4)]
if ranks > 1:
    from particles.parallel import ParallelDEM, SlabLayout
    layout = SlabLayout.drum(drum, int(os.environ["PMI_SIZE"]), balance=True)   # MPICH's launcher
    dem = ParallelDEM(species, state, layout, walls=walls, dt=5e-7)
    comm = dem.comm
else:
    from particles.dem import DEM
    comm = None
    dem = DEM(species, state, walls=walls, dt=5e-7)
dem.step(5)
if comm is not None:
    comm.Barrier()
t0 = time.perf_counter()
dem.step(steps)
if comm is not None:
    comm.Barrier()
seconds = time.perf_counter() - t0
v, _ = dem.synchronized_velocities()
m = dem.n_owned
local = np.array([seconds, dem.n_contacts, float(np.sum(np.linalg.norm(v[:m], axis=1))), m])
if comm is not None:            # (the trees' own communicator: no MPI import here)
    local = sum(comm.allgather(local))
    seconds = max(comm.allgather(seconds))
if comm is None or comm.Get_rank() == 0:
    print(f"RESULT {float(seconds)!r} {float(local[1] / local[3])!r} {float(local[2] / local[3])!r}")
'''


def run_once(tree: Path, bed: Path, steps: int, ranks: int, mesh: str = "-") -> tuple[float, float, float]:
    env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-c", CHILD, str(bed), str(steps), str(ranks), mesh]
    if ranks > 1:
        mpiexec = shutil.which("mpiexec", path=os.path.dirname(sys.executable)) or shutil.which("mpiexec")
        script = RESULTS / "cache" / "compare_trees_child.py"
        script.write_text(CHILD)
        cmd = [mpiexec, "-n", str(ranks), sys.executable, "-m", "mpi4py", str(script), str(bed), str(steps),
               str(ranks), mesh]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=3600, cwd=tree)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")]
    if r.returncode or not line:
        raise SystemExit(f"{tree}: {' '.join(cmd[:3])} failed:\n{r.stdout}\n{r.stderr}")
    seconds, contacts, speed = (float(x) for x in line[0].split()[1:])
    return seconds, contacts, speed


def spread(values) -> str:
    return f"median {statistics.median(values):.4f} (min {min(values):.4f}, max {max(values):.4f})"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--a", required=True, help="the tree under test (a bfcdem checkout)")
    ap.add_argument("--b", required=True, help="the tree it is compared with")
    ap.add_argument("--n", type=int, default=10000, help="particles in the dense bed")
    ap.add_argument("--steps", type=int, default=3000, help="timed steps per run")
    ap.add_argument("--rounds", type=int, default=8, help="runs of each tree, taking turns (use an even number)")
    ap.add_argument("--ranks", default="1", help="comma-separated rank counts")
    ap.add_argument("--walls", choices=("analytic", "mesh"), default="analytic",
                    help="the analytic drum, or the anchor's STL drum as a static mesh turning with it (its bed)")
    ap.add_argument("--out", default=str(RESULTS / "compare_trees.csv"))
    args = ap.parse_args(argv)
    trees = {"A": Path(args.a).resolve(), "B": Path(args.b).resolve()}
    for name, tree in trees.items():
        if not (tree / "particles" / "dem.py").is_file():
            ap.error(f"--{name.lower()} {str(tree)!r} is not a bfcdem checkout (no particles/dem.py)")
    try:
        ranks = [int(x) for x in args.ranks.split(",")]
    except ValueError:
        ap.error(f"--ranks takes comma-separated integers; got {args.ranks!r}")
    if min(ranks) < 1 or args.rounds < 1 or args.steps < 1 or args.n < 1:
        ap.error("--ranks, --rounds, --steps and --n must be positive")
    sys.path.insert(0, str(HERE))
    import drum_uniform as du
    from table import write_rows
    soft = 20000 if args.n >= 100000 else 30000
    du.dense_bed(args.n, False, soft, print, walls=args.walls)
    bed = RESULTS / "cache" / f"dense_uni_{args.n}_{soft}{'_mesh' if args.walls == 'mesh' else ''}.npz"
    mesh = "-"
    if args.walls == "mesh":            # the triangles as arrays: names every tree has
        import numpy as np
        tri = du.drum_mesh()
        mesh = str(RESULTS / "cache" / "drum_mesh_walls.npz")
        np.savez(mesh, vertices=tri.vertices, angular_velocity=tri.angular_velocity, origin=tri.origin)
    rows = []
    for p in ranks:
        for tree in trees.values():      # compile both trees' kernels outside the timing
            run_once(tree, bed, 10, p, mesh)
        times = {"A": [], "B": []}
        for rnd in range(args.rounds):
            # A first in odd rounds, B first in even ones: on this kind of machine the
            # first of two runs in a row was seen 4 % faster, as much as a change measured
            for name in ("A", "B") if rnd % 2 == 0 else ("B", "A"):
                tree = trees[name]
                seconds, contacts, speed = run_once(tree, bed, args.steps, p, mesh)
                times[name].append(seconds)
                rows.append(dict(tree=name, ranks=p, round=rnd + 1, seconds=round(seconds, 4),
                                 contacts_per_particle=round(contacts, 4), mean_speed=round(speed, 5)))
                print(f"ranks={p} round {rnd + 1} {name}: {seconds:.4f} s, {contacts:.4f} contacts/particle, "
                      f"mean speed {speed:.5f} m/s", flush=True)
        ratios = [a / b for a, b in zip(times["A"], times["B"], strict=True)]
        print(f"ranks={p}: A {spread(times['A'])} s; B {spread(times['B'])} s; A/B paired {spread(ratios)}")
    write_rows(args.out, rows)


if __name__ == "__main__":
    sys.exit(main())
