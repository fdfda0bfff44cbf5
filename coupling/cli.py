"""The ``bfcdem`` command line: its arguments, the launch under mpiexec, and what a run
prints when it ends (the run itself is :mod:`coupling.run`'s, the same from a script).

    bfcdem run                    # the built-in default case (drum-default)
    bfcdem run CASE.toml          # a case file
    bfcdem run drum-default --out results/run1 --quiet
    bfcdem cases                  # list the built-in cases
    bfcdem analyse RUN [RUN ...]  # the drum analysis of a run (and its restarts)
    bfcdem run CASE --seeds 3     # an ensemble over fill seeds, pooled with 95 % intervals
    bfcdem results                # the paper's drum studies, written up in docs/results.md
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import warnings
from pathlib import Path

from particles.comm import launched_rank, launched_ranks

from .case import BUILTIN_CASES, CaseError, load_case
from .run import DEFAULT_CASE, STOP_FILE_VARIABLE, restart_case, run_case


def _warning_line(message, category, filename, lineno, file=None, line=None):
    print(f"bfcdem: warning: {message}", file=sys.stderr, flush=True)


def error_line(message) -> None:
    """Print a one-line error, once per job (by rank 0 under mpiexec)."""
    if launched_rank() == 0:
        print(f"bfcdem: error: {message}", file=sys.stderr, flush=True)


def launch(argv: list[str], n_ranks: int) -> int:
    """Run this command again under the installed MPI's mpiexec with ``n_ranks`` ranks."""
    import shutil
    import subprocess

    mpiexec = shutil.which("mpiexec", path=os.path.dirname(sys.executable)) or shutil.which("mpiexec")
    if mpiexec is None:
        print("bfcdem: error: --np needs mpiexec (the mpich package installs it beside Python)", file=sys.stderr)
        return 2
    import tempfile

    # A signal to this command stops the run cleanly on every rank, with a checkpoint:
    # the ranks watch a stop file (mpiexec's own signal handling kills the ranks within
    # moments, too soon for a checkpoint), and the job runs in its own session so that a
    # Ctrl-C at the terminal reaches only this process.
    stop_file = Path(tempfile.gettempdir()) / f"bfcdem-stop-{os.getpid()}"
    stop_file.unlink(missing_ok=True)
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               **{STOP_FILE_VARIABLE: str(stop_file)})
    cmd = [mpiexec, "-n", str(n_ranks), sys.executable, "-m", "mpi4py", "-m", "coupling.cli", *argv]
    job = subprocess.Popen(cmd, env=env, start_new_session=True)

    def forward(signum, frame):
        stop_file.write_text(str(signum))

    previous = {sig: signal.signal(sig, forward) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        while True:
            try:
                return job.wait()
            except KeyboardInterrupt:
                forward(signal.SIGINT, None)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        stop_file.unlink(missing_ok=True)


# -- what a run printed at its end ------------------------------------------------------

def print_report(report) -> None:
    """The headline lines of a drawn analysis (nothing for None)."""
    for line in report.lines() if report is not None else ():
        print(f"bfcdem: {line}")


def report_run(outcome) -> int:
    """Print how a run ended (once per job) and give ``bfcdem run``'s exit code: 0
    finished, 1 failed, 128 + the signal that stopped it."""
    if outcome.status == "output written":
        print(f"bfcdem: output rank wrote {outcome.folder}")
        print_report(outcome.analysis)
        return 0
    if outcome.status == "stopped":
        signum, path = outcome.stopped_by, outcome.checkpoint
        if outcome.rank == 0:
            print(f"bfcdem: {outcome.error} by signal {signum if signum is not None else '?'}; checkpoint written "
                  f"to {path} (continue with: bfcdem run --restart {path})", file=sys.stderr)
        return 128 + (signum if signum is not None else 15)
    if outcome.status == "failed":
        return _report_failure(outcome)
    if outcome.rank == 0:
        _report_finished(outcome)
    return 0


def _report_failure(outcome) -> int:
    where = ""
    if outcome.snapshots_until is not None:
        where = f"; snapshots up to t = {outcome.snapshots_until:.4g} s are in {outcome.folder}"
    if outcome.failed_state is not None:
        where += f"; the failed state is in {outcome.failed_state}"
    if outcome.rank == 0 or not outcome.collective:
        print(f"bfcdem: error: {outcome.error}{where}", file=sys.stderr, flush=True)
    if not outcome.collective:           # the other ranks wait for this one: end the job
        from particles.comm import abort
        abort(1)
    return 1


def _report_finished(o) -> None:
    if o.output_rank:
        ranks = f" on {o.compute_ranks} compute ranks and an output rank"
    else:
        ranks = f" on {o.compute_ranks} ranks" if o.compute_ranks > 1 else ""
        if o.exits is not None:
            print(f"bfcdem: {o.exits} of {o.particles} particles left the grid (exits.csv); {o.remaining} remain")
    n, steps, elapsed = o.particles, o.steps, o.elapsed
    print(f"bfcdem: {o.case.name}: {steps} steps of {o.case.dt:g} s with {n} particles{ranks} in {elapsed:.1f} s "
          f"({n * steps / elapsed:.3g} particle-steps/s)")
    if not o.output_rank:
        print(f"bfcdem: output in {o.folder} (particles.pvd for ParaView, bed.png)")
        print_report(o.analysis)


# -- the commands -----------------------------------------------------------------------

def run_ensemble(args) -> int:
    """``bfcdem run CASE --seeds K``: the members as separate processes, then the pooled analysis."""
    from .run import run_seeds
    problem = None
    if args.seeds is None:
        problem = "--jobs is for ensembles; give --seeds K too"
    elif args.seeds < 1:
        problem = f"--seeds = {args.seeds} is invalid; allowed: an integer >= 1"
    elif args.jobs is not None and args.jobs < 1:
        problem = f"--jobs = {args.jobs} is invalid; allowed: an integer >= 1"
    elif args.restart is not None or args.output_rank:
        problem = "--seeds runs members from the case's start; --restart and --output-rank are for single runs"
    elif args.np is not None and args.np < 1:
        problem = f"--np = {args.np} is invalid; allowed: an integer >= 1"
    elif args.steps is not None and args.steps <= 0:
        problem = f"--steps = {args.steps} is invalid; allowed: an integer > 0"
    if problem:
        print(f"bfcdem: error: {problem}", file=sys.stderr)
        return 2
    try:
        done = run_seeds(args.case, args.seeds, out=args.out, n_ranks=args.np or 1, jobs=args.jobs,
                         steps=args.steps, log=(lambda *a, **k: None) if args.quiet else print)
    except CaseError as exc:
        print(f"bfcdem: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"bfcdem: error: {exc}", file=sys.stderr)
        return 1
    print(f"bfcdem: ensemble of {len(done.members)} members in {done.folder}")
    print_report(done.report)
    return 0


def analyse(args) -> int:
    """``bfcdem analyse``: the case comes from the run folder's checkpoint (its [analysis] table)."""
    from .ensemble import is_ensemble
    from .reports import case_of_run, draw_analysis, draw_ensemble
    for folder in args.runs:
        if not Path(folder).is_dir():
            print(f"bfcdem: error: run folder {folder!r} does not exist", file=sys.stderr)
            return 2
    window = {"out": args.out, "average_from": args.average_from, "average_to": args.average_to}
    ensembles = [f for f in args.runs if is_ensemble(f)]
    if ensembles and len(args.runs) != 1:
        print("bfcdem: error: give one ensemble folder at a time", file=sys.stderr)
        return 2
    try:
        if ensembles:
            report = draw_ensemble(ensembles[0], **window)
        else:
            report = draw_analysis(args.runs, case_of_run(args.runs[-1]), **window)
    except (ValueError, KeyError) as exc:
        print(f"bfcdem: error: {exc}", file=sys.stderr)
        return 2
    print_report(report)
    return 0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bfcdem", description="Parallel DEM on boundary-fitted grids")
    sub = parser.add_subparsers(dest="command", required=True)
    p_run = sub.add_parser("run", help="run a case (default: the built-in drum-default)")
    p_run.add_argument("case", nargs="?", default=None,
                       help=f"a case file (TOML) or a built-in case: {', '.join(BUILTIN_CASES)} "
                            f"(default {DEFAULT_CASE}; with --restart, the checkpoint's)")
    p_run.add_argument("--out", default=None, help="output folder (new or empty); default bfcdem-output/NAME-TIME")
    p_run.add_argument("--steps", type=int, default=None, help="run this many steps instead of the case's")
    p_run.add_argument("--quiet", action="store_true", help="no progress bar")
    p_run.add_argument("--restart", metavar="CHECKPOINT", default=None,
                       help="continue the run saved in a checkpoint.npz (its case comes with it)")
    p_run.add_argument("--output-rank", action="store_true",
                       help="use the last MPI rank to write the output while the others compute")
    p_run.add_argument("--np", type=int, default=None, metavar="N",
                       help="run on N MPI ranks (launches the installed mpiexec); "
                            "or start the whole command under mpiexec -n N")
    p_run.add_argument("--seeds", type=int, default=None, metavar="K",
                       help="run an ensemble of K members with fill seeds s0 .. s0+K-1 into --out, "
                            "pooled with 95 %% intervals (a finished member is not rerun)")
    p_run.add_argument("--jobs", type=int, default=None, metavar="J",
                       help="with --seeds: members run at once (default: one per free core)")
    sub.add_parser("cases", help="list the built-in cases")
    p_an = sub.add_parser("analyse", help="draw the drum analysis of a run (and its restarts) from its samples")
    p_an.add_argument("runs", nargs="+", metavar="RUN", help="run folders holding samples/ (a run and its restarts)")
    p_an.add_argument("--out", default=None, help="folder for the figures (default: RUN/analysis of the last RUN)")
    p_an.add_argument("--average-from", type=float, default=None, metavar="T",
                      help="start of the time-averaging window [s] (default: the case's, else 20)")
    p_an.add_argument("--average-to", type=float, default=None, metavar="T",
                      help="end of the window [s] (default: the last sample)")
    p_res = sub.add_parser("results", help="rerun the paper's drum studies (what is missing) and write docs/results.md")
    p_res.add_argument("--runs", default="bfcdem-results", help="folder of the runs (default bfcdem-results)")
    p_res.add_argument("--docs", default="docs", help="folder of the page and its figures (default docs)")
    p_res.add_argument("--steps", type=int, default=None, help="shorten every run to this many steps (a trial)")
    p_res.add_argument("--seeds", type=int, default=None, metavar="K",
                       help="at most K members per ensemble (default: each study's own, 3)")
    p_res.add_argument("--jobs", type=int, default=None, metavar="J",
                       help="member runs at once (default: one per core)")
    p_res.add_argument("--screen-only", action="store_true", help="only the calibration screen")
    return parser


def _np_problem(n_ranks: int) -> str | None:
    if n_ranks < 1:
        return f"--np = {n_ranks} is invalid; allowed: an integer >= 1"
    if launched_ranks() > 1:
        return "--np is for starting a run; under mpiexec leave it out"
    return None


def _checked_launch(args, argv) -> int:
    """``bfcdem run --np N`` (N > 1): the case and its layout checked here, then the run
    under mpiexec."""
    try:
        from .runner import layout_for
        compute_ranks = args.np - 1 if args.output_rank else args.np
        if compute_ranks < 1:
            raise CaseError("--output-rank needs --np 2 or more (compute ranks plus one writer)")
        if args.restart is not None:
            spec = restart_case(args.restart, args.case)[1]
        else:
            spec = load_case(args.case or DEFAULT_CASE)
        layout_for(spec, compute_ranks)     # a layout that does not fit fails here
    except CaseError as exc:
        print(f"bfcdem: error: {exc}", file=sys.stderr)
        return 2
    warn_if_oversubscribed(args.np)
    rest = list(argv if argv is not None else sys.argv[1:])
    i = rest.index("--np") if "--np" in rest else None
    if i is not None:
        del rest[i:i + 2]
    else:
        rest = [a for a in rest if not a.startswith("--np=")]
    return launch(rest, args.np)


def run_command(args, argv) -> int:
    """``bfcdem run``: an ensemble, a launch under mpiexec, or the run on this process."""
    if args.steps is not None and args.steps <= 0:
        print(f"bfcdem: error: --steps = {args.steps} is invalid; allowed: an integer > 0", file=sys.stderr)
        return 2
    if launched_rank() == 0:
        from particles import drop_stale_numba_caches
        drop_stale_numba_caches()
    if args.seeds is not None or args.jobs is not None:
        return run_ensemble(args)
    if args.np is not None:
        problem = _np_problem(args.np)
        if problem:
            print(f"bfcdem: error: {problem}", file=sys.stderr)
            return 2
        if args.np > 1:
            return _checked_launch(args, argv)
    try:
        outcome = run_case(args.case, out=args.out, steps=args.steps, restart=args.restart, quiet=args.quiet,
                           output_rank=args.output_rank)
    except (CaseError, FileExistsError) as exc:
        error_line(exc)
        return 2
    return report_run(outcome)


def main(argv=None) -> int:
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")    # the kernels are serial: no idle thread pool
    args = _parser().parse_args(argv)
    warnings.showwarning = _warning_line
    if args.command == "results":
        from .results import main as results_main
        return results_main(args)
    if args.command == "cases":
        for name in BUILTIN_CASES:
            print(f"{name}: {load_case(name).description}")
        return 0
    if args.command == "analyse":
        return analyse(args)
    return run_command(args, argv)


def warn_if_oversubscribed(n_ranks: int) -> None:
    """A warning when the ranks asked for are more than the cores this process may use."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if n_ranks > cores:
        warnings.warn(f"--np {n_ranks} is more than the {cores} cores of this machine: the ranks take turns "
                      f"on the cores and wait for each other every step, so the run will be many times slower "
                      f"than on {cores} rank{'s' if cores > 1 else ''}", stacklevel=2)


def finish(code: int):
    """Exit with ``code``.  Under mpiexec a rank that ends on purpose with a non-zero
    code (bad input, a stop by a signal, a guard) ends MPI itself first: the runner of
    ``python -m mpi4py`` would otherwise abort the job and print an abort line as if
    it had crashed."""
    sys.stdout.flush()
    sys.stderr.flush()
    mpi = sys.modules.get("mpi4py.MPI")
    if code and mpi is not None and mpi.Is_initialized() and not mpi.Is_finalized():
        mpi.Finalize()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    finish(main())
