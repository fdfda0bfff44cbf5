"""The ``bfcdem`` command line.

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
import json
import os
import signal
import sys
from pathlib import Path
import time
import warnings

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from .case import BUILTIN_CASES, CaseError, load_case


def _warning_line(message, category, filename, lineno, file=None, line=None):
    print(f"bfcdem: warning: {message}", file=sys.stderr, flush=True)


def _mpi_env(names: tuple, default: int) -> int:
    """The first of the launcher's integer variables ``names`` that is set, else ``default``."""
    for var in names:
        try:
            return int(os.environ[var])
        except (KeyError, ValueError):
            pass
    return default


def mpi_world_rank() -> int:
    """This process's rank in the MPI job it was started in (0 outside mpiexec)."""
    return _mpi_env(("PMI_RANK", "OMPI_COMM_WORLD_RANK"), 0)


def error_line(message) -> None:
    """Print a one-line error, once per job (by rank 0 under mpiexec)."""
    if mpi_world_rank() == 0:
        print(f"bfcdem: error: {message}", file=sys.stderr, flush=True)


def mpi_world_size() -> int:
    """The size of the MPI job this process was started in (1 outside mpiexec)."""
    return _mpi_env(("PMI_SIZE", "OMPI_COMM_WORLD_SIZE", "MPI_LOCALNRANKS"), 1)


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
               BFCDEM_STOP_FILE=str(stop_file))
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


STOP_FILE_CHECK_STEPS = 1000       # how often the ranks of a launched job look for a stop request


def writer_step_pending(sim, case) -> bool:
    """True when the last step was not a snapshot step (the final state still to write)."""
    return sim.step_count % case.snapshot_every != 0


def run_case(case_spec: str | None, out: str | None, quiet: bool, steps: int | None,
             output_rank: bool = False, restart: str | None = None) -> int:
    from particles.dem import SimulationError

    from .output import SnapshotWriter, bed_png, new_run_folder
    from .simulation import RunInterrupted

    size = mpi_world_size()
    quiet_asked = quiet             # (ranks other than 0 are made quiet below)
    checkpoint = None
    if out is not None:
        from .output import check_out_folder
        check_out_folder(out)          # on every rank, before anything is built
    if restart is not None:
        checkpoint, case = restart_case(restart, case_spec)
    else:
        case = load_case(case_spec or DEFAULT_CASE)
    rank = 0
    if size > 1:
        from particles.comm import install_abort_hook, pin_threads
        pin_threads()
        install_abort_hook()
        from mpi4py import MPI
        rank = MPI.COMM_WORLD.Get_rank()
        if rank != 0:
            quiet = True
            warnings.simplefilter("ignore")

    from .runner import build, trajectories_png
    names = [s.name for s in case.species]
    compute, sender = None, None
    if output_rank:
        if size < 2:
            raise CaseError("--output-rank needs at least 2 MPI ranks (compute ranks plus one writer)")
        from mpi4py import MPI
        world = MPI.COMM_WORLD
        folder = new_run_folder(out, case.name) if rank == 0 else None
        folder = world.bcast(folder, root=0)          # start-up only
        writer_rank = size - 1
        compute = world.Split(0 if rank < writer_rank else 1, rank)
        if rank == writer_rank:
            from .output_rank import run_writer

            # a signal stops the compute ranks, which checkpoint and then end this loop
            signal.signal(signal.SIGTERM, lambda signum, frame: None)
            signal.signal(signal.SIGINT, lambda signum, frame: None)
            recorder = _recorder(folder, case)
            run_writer(world, list(range(writer_rank)), folder, names, drum=case.drum,
                       title=f"{case.name}: final snapshot", recorder=recorder)
            print(f"bfcdem: output rank wrote {folder}")
            if recorder is not None:
                draw_analysis([folder], case)
            return 0
        from .output_rank import SnapshotSender
        sender = SnapshotSender(world, writer_rank)
        run = build(case, n_ranks=size - 1, comm=compute, parallel=True)
    else:
        run = build(case, n_ranks=size)
        folder = new_run_folder(out, case.name) if rank == 0 else None
    sim = run.sim
    if checkpoint is not None:
        from .checkpoint import restore
        try:
            restore(sim.dem, checkpoint)
        except (ValueError, KeyError) as exc:
            raise CaseError(f"--restart: {restart} cannot be restored: {exc}") from None
    total = max(0, case.steps - sim.step_count) if steps is None else steps
    writer = SnapshotWriter(folder, names) if (rank == 0 and sender is None) else None
    # every compute rank takes part in a checkpoint (gathered to rank 0, which writes)
    checkpoint_path = None
    if folder is not None:          # (with an output rank every rank knows the folder)
        checkpoint_path = folder / "checkpoint.npz"
    if size > 1 and sender is None:
        from mpi4py import MPI
        checkpoint_path = MPI.COMM_WORLD.bcast(checkpoint_path, root=0)   # start-up only

    recorder = _recorder(folder, case) if (rank == 0 and sender is None) else None

    def save_checkpoint(s):
        # the samples up to the checkpoint are on disk with it
        if recorder is not None:
            recorder.flush()
        if sender is not None and checkpoint_path is not None:
            sender.flush(s.dem, first_compute_rank=compute.Get_rank() == 0)
        if checkpoint_path is not None:
            from .checkpoint import write_checkpoint
            write_checkpoint(checkpoint_path, s.dem, case_source=case.source)

    if case.checkpoint_every and checkpoint_path is not None:
        sim.every(case.checkpoint_every, save_checkpoint)
    stopped_by = []

    def on_signal(signum, frame):
        stopped_by.append(signum)
        sim.request_stop()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    stop_file = os.environ.get("BFCDEM_STOP_FILE")
    if size > 1 and stop_file:
        def watch_stop_file(s):
            """``bfcdem run --np N`` was signalled: stop here, on every rank"""
            if os.path.exists(stop_file):
                try:
                    stopped_by.append(int(Path(stop_file).read_text() or 15))
                except (OSError, ValueError):
                    stopped_by.append(15)
                s.request_stop()

        sim.every(STOP_FILE_CHECK_STEPS, watch_stop_file)

    tracks: dict[int, list] = {}

    def snapshot(s):
        if sender is not None:       # the output rank writes; the compute ranks go on
            sender.send(s.dem)
            return
        state = s.state()            # collective in a parallel run
        if writer is not None:
            writer.write(s.time, state)
            if run.grid is not None:
                for pid, x in zip(state["ids"], state["position"]):
                    tracks.setdefault(int(pid), []).append(x.copy())

    snapshot(sim)
    sim.every(case.snapshot_every, snapshot)

    def sample(s):
        """positions for the analysis (collective in a parallel run)"""
        if sender is not None:
            from .output_rank import SAMPLE
            sender.send(s.dem, SAMPLE)
            return
        state = s.state()
        if recorder is not None:
            recorder.add(s.time, state)

    if case.sample_every:
        sample(sim)
        sim.every(case.sample_every, sample)
    n = sim.n_particles
    bar = None
    contacts = ContactCount(sim, size > 1)
    if not quiet:
        from tqdm import tqdm
        bar = tqdm(total=total, unit="step", desc=case.name, file=sys.stderr, mininterval=0.5)

    def progress(done, total_steps, elapsed):
        if quiet_asked:
            return
        in_force = contacts()       # collective: every rank takes part
        if bar is not None:
            bar.update(done - bar.n)
            rate = n * done / elapsed if elapsed > 0 else 0.0
            bar.set_postfix_str(f"{rate:.3g} particle-steps/s, t={sim.time:.3f} s, "
                                f"{in_force} contacts", refresh=False)

    t_start = time.perf_counter()
    step_start = sim.step_count

    def log_line(s):
        """time, step, rate, kinetic energy, contacts (collective in a parallel run)"""
        dem = s.dem
        ke, nc = dem.kinetic_energy(), contacts()
        if size > 1:
            ke = dem.comm.allreduce(ke)
        if rank == 0 and not quiet_log:
            rate = n * (s.step_count - step_start) / max(time.perf_counter() - t_start, 1e-9)
            msg = (f"bfcdem: t = {s.time:.5g} s, step {s.step_count}, {rate:.3g} particle-steps/s, "
                   f"kinetic energy {ke:.4g} J, {nc} contacts")
            (bar.write(msg, file=sys.stderr) if bar is not None else print(msg, flush=True))

    quiet_log = quiet
    sim.every(case.log_every, log_line)
    t0 = time.perf_counter()
    try:
        sim.run(steps=total, progress=progress)
    except RunInterrupted as exc:
        if bar is not None:
            bar.close()
        save_checkpoint(sim)        # collective: every rank stopped at the same step
        if sender is not None:
            sender.close()
        if rank == 0:
            print(f"bfcdem: {exc} by signal {stopped_by[0] if stopped_by else '?'}; checkpoint written to "
                  f"{checkpoint_path} (continue with: bfcdem run --restart {checkpoint_path})", file=sys.stderr)
        return 128 + (stopped_by[0] if stopped_by else 15)
    except SimulationError as exc:
        if bar is not None:
            bar.close()
        # a guard stops every rank at the same step: the failed state is gathered and
        # written, the message printed once; any other failure is this rank's alone
        collective = size == 1 or getattr(exc, "collective", False)
        failed = None
        if checkpoint_path is not None and collective:
            # the state at the failure, for a look; checkpoint.npz keeps the last good one
            from .checkpoint import write_checkpoint
            failed = write_checkpoint(checkpoint_path.with_name("checkpoint-failed.npz"), sim.dem,
                                      case_source=case.source)
        if sender is not None and collective:
            sender.close()
        where = f"; snapshots up to t = {writer.entries[-1][0]:.4g} s are in {folder}" if writer else ""
        if failed is not None:
            where += f"; the failed state is in {failed}"
        if rank == 0 or not collective:
            print(f"bfcdem: error: {exc}{where}", file=sys.stderr, flush=True)
        if not collective:
            from mpi4py import MPI
            MPI.COMM_WORLD.Abort(1)
        return 1
    elapsed = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    if sender is not None:
        if writer_step_pending(sim, case):
            sender.send(sim.dem)
        sender.close()
        remaining = sim.n_particles
        if rank == 0:
            ranks = f" on {size - 1} compute ranks and an output rank"
            print(f"bfcdem: {case.name}: {total} steps of {case.dt:g} s with {n} particles{ranks} in "
                  f"{elapsed:.1f} s ({n * total / elapsed:.3g} particle-steps/s)")
            _write_run_record(folder, case, total, n, size - 1, elapsed)
        return 0
    final = sim.state()
    remaining = sim.n_particles          # collective: every rank asks
    save_checkpoint(sim)
    if rank != 0:
        return 0
    if writer.entries[-1][0] != sim.time:
        writer.write(sim.time, final)
    bed_png(folder / "bed.png", final, names, drum=case.drum,
            title=f"{case.name}: t = {sim.time:.3f} s, {remaining} particles")
    if run.grid is not None:
        from grids import io as grid_io
        grid_io.write(folder / "grid.vtu", run.grid, run.coupling.fields if run.coupling else None)
        trajectories_png(folder / "trajectories.png", tracks, run.grid,
                         title=f"{case.name}: {n} particles, t = 0 to {sim.time:.3f} s")
    if run.exits is not None:
        exits = run.exits.exits
        with open(folder / "exits.csv", "w") as f:
            f.write("time,id,x,y,z,vx,vy,vz\n")
            for t_exit, pid, x, v in exits:
                f.write(f"{t_exit:.9g},{pid}," + ",".join(f"{c:.9g}" for c in (*x, *v)) + "\n")
        print(f"bfcdem: {len(exits)} of {n} particles left the grid (exits.csv); {remaining} remain")
    ranks = f" on {size} ranks" if size > 1 else ""
    print(f"bfcdem: {case.name}: {total} steps of {case.dt:g} s with {n} particles{ranks} in {elapsed:.1f} s "
          f"({n * total / elapsed:.3g} particle-steps/s)")
    print(f"bfcdem: output in {folder} (particles.pvd for ParaView, bed.png)")
    _write_run_record(folder, case, total, n, size, elapsed)
    if recorder is not None:
        recorder.flush()
        if case.drum is not None:
            draw_analysis([folder], case)
    return 0


class ContactCount:
    """The contacts in force now, particle pairs and wall contacts, over all ranks (a
    pair across a sub-block boundary counted once): the one count that the progress
    bar and the log lines show."""

    def __init__(self, sim, parallel: bool):
        self.sim = sim
        self.parallel = parallel

    def __call__(self) -> int:
        dem = self.sim.dem
        local = dem.contact_count()
        return int(dem.comm.allreduce(local)) if self.parallel else local


DEFAULT_CASE = "drum-default"


def restart_case(restart: str, case_spec: str | None):
    """(checkpoint, its case) for ``--restart``; a case named beside it must be the
    checkpoint's own, key for key."""
    from .case import parse_case
    from .checkpoint import read_checkpoint
    try:
        checkpoint = read_checkpoint(restart)
    except ValueError as exc:
        raise CaseError(f"--restart: {exc}") from None
    source = checkpoint["meta"].get("case")
    if not isinstance(source, dict) or not source:
        raise CaseError(f"--restart: {restart} holds no case to continue")
    case = parse_case(source, where=f"{restart} (its case)")
    if case_spec is not None:
        differs = first_difference(load_case(case_spec).source, source)
        if differs is not None:
            raise CaseError(f"--restart: {restart} continues case {case.name!r}, and the case given, "
                            f"{case_spec!r}, differs from it at {differs}; allowed: the checkpoint's own "
                            f"case, or --restart alone")
    return checkpoint, case


def first_difference(a, b, where: str = "") -> str | None:
    """The first key (dotted) at which two case tables differ, None if they are equal."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            inner = first_difference(a.get(key), b.get(key), f"{where}.{key}" if where else key)
            if inner is not None:
                return inner
        return None
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for k, (x, y) in enumerate(zip(a, b)):
            inner = first_difference(x, y, f"{where}[{k}]")
            if inner is not None:
                return inner
        return None
    return None if a == b and type(a) is type(b) else (where or "the top level")


def _recorder(folder, case):
    """The position-sample recorder of a case that asks for samples, else None."""
    if not case.sample_every:
        return None
    from .samples import SampleRecorder
    return SampleRecorder(folder, [s.name for s in case.species], case.drum, case.gravity,
                          case.sample_every * case.dt)


def _write_run_record(folder, case, steps, n, ranks, elapsed):
    """run.json: what ran, on how many ranks, for how long (for the results page)."""
    import json
    import platform
    record = {"case": case.name, "steps": int(steps), "dt": case.dt, "simulated_s": steps * case.dt,
              "particles": int(n), "ranks": int(ranks), "wall_clock_s": round(elapsed, 3),
              "particle_steps_per_s": n * steps / elapsed if elapsed > 0 else None,
              "machine": platform.machine(), "cpus": os.cpu_count(),
              "finished": time.strftime("%Y-%m-%d %H:%M:%S")}
    from .output import _atomic
    _atomic(folder / "run.json", lambda p: p.write_text(json.dumps(record, indent=2) + "\n"))


def report_options(case):
    """The case's [analysis] table as :class:`ReportOptions` (the defaults without a case)."""
    from .drum_report import ReportOptions
    a = dict(case.analysis) if case is not None else {}
    return ReportOptions(**a)


def draw_analysis(folders, case=None, out=None, average_from=None, average_to=None) -> dict:
    """Read the samples of ``folders`` (a run and its restarts), draw every figure into
    ``out`` (default: the last folder's ``analysis``) and print the headline numbers."""
    from .drum_report import write_report
    from .samples import read_samples
    samples = read_samples(*folders)
    options = report_options(case)
    if average_from is not None:
        options.average_from = average_from
    if average_to is not None:
        options.average_to = average_to
    if options.average_to is not None and options.average_to <= options.average_from:
        raise CaseError(f"--average-to = {options.average_to:g} is invalid; allowed: a time after "
                        f"--average-from = {options.average_from:g} s")
    target = Path(out) if out is not None else Path(folders[-1]) / "analysis"
    name = case.name if case is not None else Path(folders[-1]).name
    summary = write_report(samples, target, options, title=f"{name}:")
    for line in summary_lines(summary):
        print(f"bfcdem: {line}")
    print(f"bfcdem: analysis in {target} (maps.png, lacey.png, end_slices.png, repose.png, top_views.png, "
          f"CSV files, summary.json)")
    return summary


def summary_lines(summary: dict) -> list[str]:
    w = summary["window"]
    lines = [f"averaged over t = {w['from']:.4g} to {w['to']:.4g} s ({w['frames']} frames)"]
    lines += [f"note: {n}" for n in summary["notes"]]
    if "lacey" in summary:
        la = summary["lacey"]
        first = la["first_time_at_0.8"]
        def num(x):
            return "n/a" if x is None else f"{x:.3f}"
        lines.append(f"Lacey index of {la['species']}: {num(la['first'])} at the start, mean {num(la['window_mean'])} "
                     f"over the window, first >= 0.8 at " + (f"t = {first:.3g} s" if first is not None else "no time"))
    e = summary["end_slices"]
    ratio = f"{e['ratio']:.2f}x" if e["ratio"] is not None else "n/a"
    lines.append(f"{e['species']} in the end slices ({e['width'] * 1e3:.3g} mm): {e['fraction_in_end_slices']:.3f} "
                 f"against {e['overall_fraction']:.3f} overall ({ratio})")
    a = summary["angle_of_repose"]
    if a["frames"]:
        lines.append(f"dynamic angle of repose: {a['mean_deg']:.1f} +- {a['std_deg']:.1f} deg "
                     f"(10-90 %: {a['p10_deg']:.1f}-{a['p90_deg']:.1f} deg)")
    return lines


def run_ensemble(args) -> int:
    """``bfcdem run CASE --seeds K``: the members as separate processes, then the pooled analysis."""
    from . import ensemble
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
        case = load_case(args.case or DEFAULT_CASE)
        seeds = ensemble.member_seeds(case.source, args.seeds)
        out = Path(args.out) if args.out else Path("bfcdem-output") / f"{case.name}-ensemble-{time.strftime('%Y%m%d-%H%M%S')}"
        quiet = (lambda *a, **k: None) if args.quiet else print
        runs = ensemble.run_ensemble(case.source, out, seeds, n_ranks=args.np or 1, jobs=args.jobs,
                                     steps=args.steps, log=quiet)
    except CaseError as exc:
        print(f"bfcdem: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"bfcdem: error: {exc}", file=sys.stderr)
        return 1
    print(f"bfcdem: ensemble of {len(runs)} members in {out}")
    if case.drum is not None and case.sample_every:
        draw_ensemble(out, case)
    return 0


def draw_ensemble(folder, case=None, out=None, average_from=None, average_to=None) -> dict:
    """The pooled analysis of an ensemble folder's finished members into ``out``
    (default ``FOLDER/ensemble``); prints the headline numbers with their intervals."""
    from . import ensemble
    from .ensemble_report import write_ensemble_report
    if case is None:
        from .case import parse_case
        case = parse_case(json.loads((Path(folder) / ensemble.MANIFEST).read_text())["case"])
    options = report_options(case)
    if average_from is not None:
        options.average_from = average_from
    if average_to is not None:
        options.average_to = average_to
    runs = ensemble.members(folder)
    target = Path(out) if out is not None else Path(folder) / "ensemble"
    pooled = write_ensemble_report(runs, target, options, title=f"{case.name}:")
    for line in ensemble_lines(pooled):
        print(f"bfcdem: {line}")
    print(f"bfcdem: pooled analysis of {len(runs)} members in {target} (summary.json, lacey.png, regime.png, "
          f"circulation.png, maps.png); each member's own in its analysis/")
    return pooled


def _with_interval(x: dict | None, spec: str = ".3f") -> str:
    if not x or x.get("mean") is None:
        return "n/a"
    if x.get("low") is None:
        return f"{x['mean']:{spec}} (one member)"
    return f"{x['mean']:{spec}} [{x['low']:{spec}}, {x['high']:{spec}}]"


def ensemble_lines(pooled: dict) -> list[str]:
    """The headline numbers of a pooled summary: mean [95 % interval] over the members."""
    lines = [f"{pooled['member_count']} members; mean [95 % interval over the seeds]"]
    r = pooled["regime"]
    lines.append(f"wall layer riding with the wall: {_with_interval(r['wall_layer']['riding_fraction'])}; "
                 f"speed ratio {_with_interval(r['wall_layer']['mean_speed_ratio'])}; bed rotation ratio "
                 f"{_with_interval(r['rotation_ratio'])}; carry angle {_with_interval(r['carry_angle_deg'], '.1f')} deg")
    if "lacey" in pooled:
        la = pooled["lacey"]
        lines.append(f"Lacey index of {la['species']}: window mean {_with_interval(la['window_mean'])}, "
                     f"lowest 1 s mean {_with_interval(la['lowest_1s_mean_in_window'])}")
    e = pooled["end_slices"]
    lines.append(f"{e['species']} in the end slices over overall: {_with_interval(e['ratio'], '.2f')}")
    return lines


def analyse(args) -> int:
    """``bfcdem analyse``: the case comes from the run folder's checkpoint (its [analysis] table)."""
    case = None
    for folder in args.runs:
        if not Path(folder).is_dir():
            print(f"bfcdem: error: run folder {folder!r} does not exist", file=sys.stderr)
            return 2
    from .ensemble import is_ensemble
    if any(is_ensemble(f) for f in args.runs):
        if len(args.runs) != 1:
            print("bfcdem: error: give one ensemble folder at a time", file=sys.stderr)
            return 2
        try:
            draw_ensemble(args.runs[0], out=args.out, average_from=args.average_from, average_to=args.average_to)
        except (ValueError, KeyError) as exc:
            print(f"bfcdem: error: {exc}", file=sys.stderr)
            return 2
        return 0
    ckpt = Path(args.runs[-1]) / "checkpoint.npz"
    if ckpt.exists():
        from .case import parse_case
        from .checkpoint import read_checkpoint
        try:
            case = parse_case(read_checkpoint(ckpt)["meta"]["case"], where=str(ckpt))
        except (ValueError, KeyError):
            case = None
    try:
        draw_analysis(args.runs, case, out=args.out, average_from=args.average_from, average_to=args.average_to)
    except ValueError as exc:
        print(f"bfcdem: error: {exc}", file=sys.stderr)
        return 2
    return 0


def main(argv=None) -> int:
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
    args = parser.parse_args(argv)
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
    if args.steps is not None and args.steps <= 0:
        print(f"bfcdem: error: --steps = {args.steps} is invalid; allowed: an integer > 0", file=sys.stderr)
        return 2
    if args.seeds is not None or args.jobs is not None:
        return run_ensemble(args)
    if args.np is not None:
        if args.np < 1:
            print(f"bfcdem: error: --np = {args.np} is invalid; allowed: an integer >= 1", file=sys.stderr)
            return 2
        if mpi_world_size() > 1:
            print("bfcdem: error: --np is for starting a run; under mpiexec leave it out", file=sys.stderr)
            return 2
        if args.np > 1:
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
            rest = [a for a in (argv if argv is not None else sys.argv[1:])]
            i = rest.index("--np") if "--np" in rest else None
            if i is not None:
                del rest[i:i + 2]
            else:
                rest = [a for a in rest if not a.startswith("--np=")]
            return launch(rest, args.np)
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        return run_case(args.case, args.out, args.quiet, args.steps, args.output_rank, args.restart)
    except (CaseError, FileExistsError) as exc:
        error_line(exc)
        return 2
    finally:            # the run's own handlers end with it (main may be called in-process)
        for sig, handler in handlers.items():
            signal.signal(sig, handler)


def warn_if_oversubscribed(n_ranks: int) -> None:
    """A warning when the ranks asked for are more than the cores this process may use."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if n_ranks > cores:
        warnings.warn(f"--np {n_ranks} is more than the {cores} cores of this machine: the ranks take turns "
                      f"on the cores and wait for each other every step, so the run will be many times slower "
                      f"than on {cores} rank{'s' if cores > 1 else ''}")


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
