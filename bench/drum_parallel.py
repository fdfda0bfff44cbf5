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
    ap.add_argument("--worker", nargs=3, type=int, metavar=("N", "STEPS", "SOFT"), help=argparse.SUPPRESS)
    ap.add_argument("--serial-worker", nargs=3, type=int, metavar=("N", "STEPS", "SOFT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        n, steps, soft = args.worker
        return worker(n, steps, args.repeats, soft, args.layout == "balanced")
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
    import drum_uniform as du

    mpiexec = shutil.which("mpiexec", path=os.path.dirname(sys.executable)) or shutil.which("mpiexec")
    # every measurement is repeated in --rounds passes over all of them and the fastest
    # kept: on a shared machine whose speed drifts from minute to minute, a slow spell
    # then spoils one pass, not one column of the table
    best: dict = {}
    for rnd in range(args.rounds):
        for n in ns:
            soft = 20000 if n >= 100000 else 30000
            du.dense_bed(n, False, soft, print)       # settled (or read) here, before any worker starts
            for p in ranks:
                if p == 1:
                    seconds = serial_time(n, args.steps, args.repeats, soft)
                else:
                    cmd = [mpiexec, "-n", str(p), sys.executable, "-m", "mpi4py", str(Path(__file__).resolve()),
                           "--worker", str(n), str(args.steps), str(soft), "--repeats", str(args.repeats),
                           "--layout", args.layout]
                    r = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
                    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")]
                    if r.returncode or not line:
                        raise SystemExit(f"{' '.join(cmd)} failed:\n{r.stdout}\n{r.stderr}")
                    seconds = float(line[0].split()[1])
                best[(n, p)] = min(seconds, best.get((n, p), np.inf))
                print(f"pass {rnd + 1}/{args.rounds} N={n:>7} ranks={p} {seconds:8.3f} s", flush=True)
                if args.ceiling and p > 1:
                    together = together_time(n, args.steps, args.repeats, soft, p)
                    best[(n, p, "together")] = min(together, best.get((n, p, "together"), np.inf))
                    print(f"pass {rnd + 1}/{args.rounds} N={n:>7} {p} independent serial runs at once: "
                          f"{together:8.3f} s", flush=True)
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
