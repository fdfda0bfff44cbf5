"""The paper's parallel-efficiency benchmark (SPEC §6.1, Figs. 4 and 5).

The dense settled uniform drum beds of ``bench/drum_uniform.py`` (1 mm nylon, k_n = 5e4 N/m,
Δt = 5e-7 s), 1,000 steps timed on 1 rank (the serial DEM) and on 2 (and 4) ranks, the
drum split into axial sub-blocks: count-balanced by default (the cuts follow the
particles so that every rank owns the same number), ``--layout equal`` for the
paper's equal lengths.  Speed-up = 1-rank time / P-rank time.

    python bench/drum_parallel.py --n 10000,30000,100000 --ranks 1,2 --rounds 3 --ceiling

Writes bench/results/drum_parallel.csv (n,ranks,steps,seconds,particle_steps_per_s,speedup)
and drum_parallel.png (time against N, speed-up against N); drum_parallel_equal.* with
``--layout equal``.  Each multi-rank run is a
separate ``mpiexec -n P python -m mpi4py`` job; a run's time is the slowest rank's.

``--ceiling`` also measures what the machine itself allows: P copies of the serial
benchmark run at once, as independent processes that share nothing but the machine;
P × (time alone) / (slowest time together) is the speed-up no P-rank code can beat on
it (2.0 on two truly independent cores; less where the cores share a physical core,
caches or memory bandwidth).  Written to drum_parallel_ceiling.csv
(n,copies,steps,alone_s,together_s,ceiling_speedup) and drawn into the speed-up plot.

``--lockstep`` measures what meeting every step costs on the machine, apart from the
messages: each rank of the P-rank job steps its own slab (its owned particles and its
ghosts, as a serial DEM) with no messages at all, timing every block of
``--lockstep-block`` steps.  Ranks that met after every block would take the sum over
the blocks of the slowest rank's block; the ranks apart take the slowest rank's sum.
The loss = (sum of the blocks' maxima) / (the largest sum) − 1 comes from the ranks'
fluctuations alone (the machine's noise, each rank's own rebuilds and near-list
passes) and is what no code that exchanges ghosts every block can avoid.  Blocks of
one step include Python's call of the step (some 20 µs).  Written to
drum_parallel_lockstep.csv (n,ranks,pass,block,steps,slab_s,met_every_block_s,loss).

``--mpi-cost`` times the step's MPI calls alone on the P-rank job's exchange regions:
the ghost refresh and the speed reduction, as the compiled step makes them, 5,000 times
without the rest of the step (fastest of 5), then each alone (the refresh alone through
the shared window is its two copies, with nothing to order them).  Written to
drum_parallel_mpi.csv (n,ranks,pass,ghosts_per_rank,refresh_bytes,refresh_by,meeting_us,reduction_us,
refresh_us); refresh_by is "window" or "messages" (``BFCDEM_SHARED_GHOSTS=0``).
"""
from __future__ import annotations

import argparse
import csv
import os
import shutil
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
RESULTS = HERE / "results"


def worker(n: int, steps: int, repeats: int, soft_steps: int, balance: bool):
    import time

    import drum_uniform as du

    from particles.comm import install_abort_hook, max_over_ranks, world
    from particles.parallel import ParallelDEM, SlabLayout
    install_abort_hook()
    comm = world()
    state = du.dense_bed(n, False, soft_steps, lambda *a, **k: None)      # settled by the parent
    best = np.inf
    for _ in range(repeats):
        dem = ParallelDEM(du.species_for(du.KN, False), state.take(np.arange(state.n)),
                          SlabLayout.drum(du.DRUM, comm.Get_size(), balance=balance), walls=[du.DRUM], dt=du.DT)
        dem.step(5)
        comm.Barrier()
        t0 = time.perf_counter()
        dem.step(steps)
        comm.Barrier()
        best = min(best, max_over_ranks(comm, time.perf_counter() - t0))
    owned = comm.gather(dem.n_owned)
    if comm.Get_rank() == 0:
        print(f"RESULT {best!r} {','.join(map(str, owned))}", flush=True)


def lockstep_worker(n: int, steps: int, block: int, soft_steps: int, balance: bool):
    import time

    import drum_uniform as du

    from particles.comm import install_abort_hook, world
    from particles.dem import DEM
    from particles.parallel import ParallelDEM, SlabLayout
    install_abort_hook()
    comm = world()
    state = du.dense_bed(n, False, soft_steps, lambda *a, **k: None)
    species = du.species_for(du.KN, False)
    split = ParallelDEM(species, state.take(np.arange(state.n)),
                        SlabLayout.drum(du.DRUM, comm.Get_size(), balance=balance), walls=[du.DRUM], dt=du.DT)
    slab = DEM(species, split.state.take(np.arange(split.state.n)), walls=[du.DRUM], dt=du.DT)
    del split                   # (its arrays would double the process's memory)
    slab.step(5)
    blocks = np.empty(steps // block)
    comm.Barrier()
    for b in range(blocks.size):
        t0 = time.perf_counter()
        slab.step(block)
        blocks[b] = time.perf_counter() - t0
    every = comm.gather(blocks)
    if comm.Get_rank() == 0:
        met = float(np.max(every, axis=0).sum())
        apart = max(float(t.sum()) for t in every)
        print(f"RESULT {apart!r} {met!r}", flush=True)


def mpi_cost_worker(n: int, soft_steps: int, balance: bool):
    import time

    import drum_uniform as du
    from numba import njit

    from particles.comm import install_abort_hook, max_over_ranks, sum_over_ranks, world
    from particles.parallel import ParallelDEM, SlabLayout
    from particles.step import _largest_over_ranks, finish_ghost_refresh, post_ghost_refresh

    @njit
    def meet(times, bodies, exchange, handles, functions, refresh, reduce):
        scratch = np.zeros(2)
        err = 0
        for step in range(times):
            nreq = 0
            if refresh:
                nreq, e = post_ghost_refresh(bodies, exchange, handles, functions, step & 1)
                err |= e
            if reduce:
                err |= _largest_over_ranks(0.1, exchange, handles, functions, scratch)[1]
            if refresh:
                err |= finish_ghost_refresh(bodies, exchange, functions, nreq, step & 1)
        return err

    install_abort_hook()
    comm = world()
    state = du.dense_bed(n, False, soft_steps, lambda *a, **k: None)
    dem = ParallelDEM(du.species_for(du.KN, False), state.take(np.arange(state.n)),
                      SlabLayout.drum(du.DRUM, comm.Get_size(), balance=balance), walls=[du.DRUM], dt=du.DT)
    if dem._mpi is None:
        raise SystemExit("--mpi-cost needs the compiled step's MPI entry points (an MPICH-like MPI)")
    figures = []
    for refresh, reduce in ((True, True), (False, True), (True, False)):
        args = (dem.bodies, dem._exchange_now, dem._mpi.handles, dem._mpi.functions, refresh, reduce)
        meet(10, *args)
        best = np.inf
        for _ in range(5):
            comm.Barrier()
            t0 = time.perf_counter()
            if meet(5000, *args):
                raise SystemExit("an MPI call failed")
            best = min(best, (time.perf_counter() - t0) / 5000)
        figures.append(max_over_ranks(comm, best))
    ghosts = sum_over_ranks(comm, dem.state.n - dem.n_owned) // comm.Get_size()
    row_bytes = 9 * dem.state.position.itemsize       # a ghost's kinematics
    way = "window" if dem.ghost_refresh == "shared memory" else "messages"
    if comm.Get_rank() == 0:
        print(f"RESULT {ghosts} {ghosts * row_bytes} " + " ".join(f"{f * 1e6:.2f}" for f in figures) + f" {way}",
              flush=True)


def serial_time(n, steps, repeats, soft_steps):
    import drum_uniform as du
    state = du.dense_bed(n, False, soft_steps, print)
    seconds, _, _ = du.time_bed(state, False, steps, repeats)
    return seconds


def serial_worker(n, steps, repeats, soft_steps):
    import drum_uniform as du
    state = du.dense_bed(n, False, soft_steps, lambda *a, **k: None)
    seconds, _, _ = du.time_bed(state, False, steps, repeats)
    print(f"RESULT {seconds!r}", flush=True)


def mpi_job(mpiexec, ranks, mode, n, steps, soft, *options):
    """The numbers on the RESULT line of a ``--worker``-style job on ``ranks`` ranks."""
    cmd = [mpiexec, "-n", str(ranks), sys.executable, "-m", "mpi4py", str(Path(__file__).resolve()),
           mode, str(n), str(steps), str(soft), *options]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")]
    if r.returncode or not line:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{r.stdout}\n{r.stderr}")
    return line[0].split()[1:]


def together_time(n, steps, repeats, soft, copies):
    """The slowest of ``copies`` serial benchmarks started at once."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--serial-worker", str(n), str(steps), str(soft),
           "--repeats", str(repeats)]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(copies)]
    seconds = []
    for p in procs:
        out, err = p.communicate(timeout=3600)
        line = [ln for ln in out.splitlines() if ln.startswith("RESULT")]
        if p.returncode or not line:
            raise SystemExit(f"{' '.join(cmd)} failed:\n{out}\n{err}")
        seconds.append(float(line[0].split()[1]))
    return max(seconds)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", default="500,1000,3000,10000,30000,100000")
    ap.add_argument("--ranks", default="1,2", help="comma-separated rank counts (1 = the serial DEM)")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per job (the fastest is kept)")
    ap.add_argument("--rounds", type=int, default=1,
                    help="passes over the whole table, the fastest of each kept (default 1)")
    ap.add_argument("--layout", choices=("balanced", "equal"), default="balanced",
                    help="sub-blocks with equal particle counts (default) or the paper's equal lengths")
    ap.add_argument("--ceiling", action="store_true",
                    help="also time P independent serial runs at once (the machine's own ceiling)")
    ap.add_argument("--lockstep", action="store_true",
                    help="also time each rank's slab apart, block by block (what meeting every block costs)")
    ap.add_argument("--lockstep-block", type=int, default=10,
                    help="steps between the meetings --lockstep assumes (default 10; 1 includes Python's call)")
    ap.add_argument("--mpi-cost", action="store_true",
                    help="also time the step's MPI calls alone (the ghost refresh and the speed reduction)")
    ap.add_argument("--mpi-cost-worker", nargs=2, type=int, metavar=("N", "SOFT"), help=argparse.SUPPRESS)
    ap.add_argument("--lockstep-worker", nargs=3, type=int, metavar=("N", "STEPS", "SOFT"), help=argparse.SUPPRESS)
    ap.add_argument("--worker", nargs=3, type=int, metavar=("N", "STEPS", "SOFT"), help=argparse.SUPPRESS)
    ap.add_argument("--serial-worker", nargs=3, type=int, metavar=("N", "STEPS", "SOFT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        n, steps, soft = args.worker
        return worker(n, steps, args.repeats, soft, args.layout == "balanced")
    if args.mpi_cost_worker:
        n, soft = args.mpi_cost_worker
        return mpi_cost_worker(n, soft, args.layout == "balanced")
    if args.lockstep_worker:
        n, steps, soft = args.lockstep_worker
        return lockstep_worker(n, steps, args.lockstep_block, soft, args.layout == "balanced")
    if args.serial_worker:
        n, steps, soft = args.serial_worker
        return serial_worker(n, steps, args.repeats, soft)
    try:
        ns = [int(x) for x in args.n.split(",")]
        ranks = [int(x) for x in args.ranks.split(",")]
    except ValueError:
        ap.error("--n and --ranks take comma-separated integers")
    if min(ns) <= 0 or min(ranks) <= 0:
        ap.error("--n and --ranks must be positive")
    if args.rounds < 1 or args.repeats < 1:
        ap.error("--rounds and --repeats must be at least 1")
    if not 1 <= args.lockstep_block <= args.steps:
        ap.error(f"--lockstep-block = {args.lockstep_block} is invalid; allowed: 1 to --steps ({args.steps})")
    import drum_uniform as du

    mpiexec = shutil.which("mpiexec", path=os.path.dirname(sys.executable)) or shutil.which("mpiexec")
    # every measurement is repeated in --rounds passes over all of them and the fastest
    # kept: on a shared machine whose speed drifts from minute to minute, a slow spell
    # then spoils one pass, not one column of the table
    best: dict = {}
    lockstep, mpi_cost = [], []
    for rnd in range(args.rounds):
        for n in ns:
            soft = 20000 if n >= 100000 else 30000
            du.dense_bed(n, False, soft, print)       # settled (or read) here, before any worker starts
            for p in ranks:
                if p == 1:
                    seconds = serial_time(n, args.steps, args.repeats, soft)
                else:
                    seconds = float(mpi_job(mpiexec, p, "--worker", n, args.steps, soft, "--repeats",
                                            str(args.repeats), "--layout", args.layout)[0])
                best[(n, p)] = min(seconds, best.get((n, p), np.inf))
                print(f"pass {rnd + 1}/{args.rounds} N={n:>7} ranks={p} {seconds:8.3f} s", flush=True)
                if args.ceiling and p > 1:
                    together = together_time(n, args.steps, args.repeats, soft, p)
                    best[(n, p, "together")] = min(together, best.get((n, p, "together"), np.inf))
                    print(f"pass {rnd + 1}/{args.rounds} N={n:>7} {p} independent serial runs at once: "
                          f"{together:8.3f} s", flush=True)
                if args.mpi_cost and p > 1:
                    *figures, way = mpi_job(mpiexec, p, "--mpi-cost-worker", n, soft, "--layout", args.layout)
                    ghosts, size, meeting, reduction, refresh = (float(x) for x in figures)
                    mpi_cost.append({"n": n, "ranks": p, "pass": rnd + 1, "ghosts_per_rank": int(ghosts),
                                     "refresh_bytes": int(size), "refresh_by": way, "meeting_us": meeting,
                                     "reduction_us": reduction, "refresh_us": refresh})
                    print(f"pass {rnd + 1}/{args.rounds} N={n:>7} {p} ranks' MPI calls alone: {meeting:.1f} us a "
                          f"step (the reduction {reduction:.1f}, the refresh of {int(size)} B {refresh:.1f})",
                          flush=True)
                if args.lockstep and p > 1:
                    apart, met = (float(x) for x in mpi_job(
                        mpiexec, p, "--lockstep-worker", n, args.steps, soft, "--lockstep-block",
                        str(args.lockstep_block), "--layout", args.layout))
                    lockstep.append({"n": n, "ranks": p, "pass": rnd + 1, "block": args.lockstep_block,
                                     "steps": args.steps, "slab_s": round(apart, 4),
                                     "met_every_block_s": round(met, 4), "loss": round(met / apart - 1.0, 4)})
                    print(f"pass {rnd + 1}/{args.rounds} N={n:>7} {p} slabs apart {apart:8.3f} s, meeting every "
                          f"{args.lockstep_block} steps {met:8.3f} s: {met / apart - 1.0:+.1%}", flush=True)
    rows, ceiling = [], []
    for n in ns:
        base = best[(n, 1)] if 1 in ranks else serial_time(n, args.steps, args.repeats,
                                                           20000 if n >= 100000 else 30000)
        for p in ranks:
            seconds = best[(n, p)]
            rows.append(dict(n=n, ranks=p, steps=args.steps, seconds=round(seconds, 4),
                             particle_steps_per_s=f"{n * args.steps / seconds:.4g}",
                             speedup=round(base / seconds, 3)))
            print(f"N={n:>7} ranks={p} {seconds:8.3f} s  {n * args.steps / seconds:.3g} particle-steps/s  "
                  f"speed-up {base / seconds:.2f}", flush=True)
            if (n, p, "together") in best:
                together = best[(n, p, "together")]
                ceiling.append(dict(n=n, copies=p, steps=args.steps, alone_s=round(base, 4),
                                    together_s=round(together, 4),
                                    ceiling_speedup=round(p * base / together, 3)))
                print(f"N={n:>7} {p} independent serial runs at once: {together:8.3f} s each, "
                      f"ceiling speed-up {p * base / together:.2f}", flush=True)
    out = RESULTS / ("drum_parallel.csv" if args.layout == "balanced" else "drum_parallel_equal.csv")
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    if ceiling:
        with open(RESULTS / "drum_parallel_ceiling.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(ceiling[0]))
            w.writeheader()
            w.writerows(ceiling)
        print(f"wrote {RESULTS / 'drum_parallel_ceiling.csv'}")
    for table, name in ((lockstep, "drum_parallel_lockstep.csv"), (mpi_cost, "drum_parallel_mpi.csv")):
        if table:
            with open(RESULTS / name, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=list(table[0]))
                w.writeheader()
                w.writerows(table)
            print(f"wrote {RESULTS / name}")
    plot(rows, out.with_suffix(".png"), ceiling)
    print(f"wrote {out} and {out.with_suffix('.png')}")


def plot(rows, path, ceiling=()):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for p in sorted({r["ranks"] for r in rows}):
        sel = [r for r in rows if r["ranks"] == p]
        n = [r["n"] for r in sel]
        a.loglog(n, [r["seconds"] for r in sel], "o-", label=f"{p} rank{'s' if p > 1 else ''}")
        if p > 1:
            b.semilogx(n, [r["speedup"] for r in sel], "o-", label=f"{p} ranks")
            b.axhline(p, color="k", lw=0.5, ls=":")
            mine = [c for c in ceiling if c["copies"] == p]
            if mine:
                b.semilogx([c["n"] for c in mine], [c["ceiling_speedup"] for c in mine], "s--", color="gray",
                           label=f"{p} independent serial runs (machine ceiling)")
    for axes, ylabel, title in ((a, f"seconds per {rows[0]['steps']} steps", "time against N (Fig. 4)"),
                                (b, "speed-up (1-rank time / P-rank time)", "speed-up against N (Fig. 5)")):
        axes.set_xlabel("particles N")
        axes.set_ylabel(ylabel)
        axes.legend()
        axes.grid(True, which="both", alpha=0.3)
        axes.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    sys.exit(main())
