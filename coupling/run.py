"""A run of a case, the same from a Python script as from ``bfcdem run``.

    from coupling.run import run_case
    outcome = run_case("drum-default", out="results/run1", steps=2000, quiet=True)
    outcome.status, outcome.folder           # "finished", results/run1

:func:`run_case` builds the case (:func:`coupling.runner.build`), restores the checkpoint
it continues, if any, and steps it with observers that each do one job: snapshots,
position samples, checkpoints, stop requests (signals and the launcher's stop file), log
lines and the progress bar.  At the end it writes the final snapshot, the views, the run
record (``run.json``) and the drum analysis.  It prints nothing but its progress (none
when ``quiet``): how the run ended comes back as a :class:`RunOutcome`, for the caller
to report.  :func:`prepare_run` gives the built run before its first step, to add
observers of one's own (``prepare_run(...).sim.every(100, f)``).

Under mpiexec every rank calls it; with ``output_rank`` the last rank writes the output
while the others compute.  A failure seen by one rank alone (``outcome.collective``
false) leaves the other ranks waiting at their next exchange: end the job
(``particles.comm.abort``), as ``bfcdem run`` does.
"""
from __future__ import annotations

import os
import signal
import sys
import time
import warnings
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from particles.comm import (
    broadcast,
    install_abort_hook,
    launched_ranks,
    pin_threads,
    sum_over_ranks,
    world,
    world_rank,
)

from .case import Case, CaseError, load_case, parse_case
from .output import SnapshotWriter, _atomic, check_out_folder, new_run_folder
from .reports import Report, draw_analysis

DEFAULT_CASE = "drum-default"
STOP_FILE_VARIABLE = "BFCDEM_STOP_FILE"   # set by ``bfcdem run --np``: the ranks stop when it appears
STOP_FILE_CHECK_STEPS = 1000              # how often the ranks of a launched job look for it
STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


@dataclass
class RunOutcome:
    """How a run ended, on this rank.  ``status``: "finished"; "stopped" (by a signal,
    after a checkpoint to continue from); "failed" (a guard or another error, in
    ``error``); "output written" (the output rank's part).  The folder and the last
    snapshot's time are known on rank 0 (and everywhere with an output rank)."""

    status: str
    case: Case
    rank: int = 0
    folder: Path | None = None
    steps: int = 0                        # the steps this run was to take
    particles: int = 0                    # at the start
    remaining: int | None = None          # at the end (fewer when some left through an outlet)
    compute_ranks: int = 1
    output_rank: bool = False
    elapsed: float = 0.0                  # seconds of wall clock in the step loop
    checkpoint: Path | None = None
    failed_state: Path | None = None      # checkpoint-failed.npz: the state at the failure
    snapshots_until: float | None = None  # the time of the last snapshot written
    stopped_by: int | None = None         # the signal that stopped the run
    error: Exception | None = None
    collective: bool = True               # the failure came on every rank at the same step
    exits: int | None = None              # particles that left through an outlet (exits.csv)
    analysis: Report | None = None


# -- the case ---------------------------------------------------------------------------

def first_difference(a, b, where: str = "") -> str | None:
    """The first key (dotted) at which two case tables differ, None if they are equal."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            inner = first_difference(a.get(key), b.get(key), f"{where}.{key}" if where else key)
            if inner is not None:
                return inner
        return None
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            inner = first_difference(x, y, f"{where}[{k}]")
            if inner is not None:
                return inner
        return None
    return None if a == b and type(a) is type(b) else (where or "the top level")


def restart_case(restart, case_spec: str | Case | None = None):
    """(checkpoint, its case) for a restart; a case given beside it must be the
    checkpoint's own, key for key."""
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
        given = case_spec if isinstance(case_spec, Case) else load_case(case_spec)
        differs = first_difference(given.source, source)
        if differs is not None:
            shown = repr(given.name if isinstance(case_spec, Case) else case_spec)
            raise CaseError(f"--restart: {restart} continues case {case.name!r}, and the case given, "
                            f"{shown}, differs from it at {differs}; allowed: the checkpoint's own "
                            f"case, or --restart alone")
    return checkpoint, case


def case_and_checkpoint(case: str | Case | None, restart=None):
    """(checkpoint or None, case): the case named, or the one a restart continues."""
    if restart is not None:
        return restart_case(restart, case)
    return None, case if isinstance(case, Case) else load_case(case or DEFAULT_CASE)


def _restore(sim, checkpoint, restart):
    from .checkpoint import restore
    try:
        restore(sim.dem, checkpoint)
    except (ValueError, KeyError) as exc:
        raise CaseError(f"--restart: {restart} cannot be restored: {exc}") from None


def _recorder(folder, case):
    """The position-sample recorder of a case that asks for samples, else None."""
    if not case.sample_every:
        return None
    from .samples import SampleRecorder
    return SampleRecorder(folder, [s.name for s in case.species], case.drum, case.gravity,
                          case.sample_every * case.dt)


def _analysis(folder, case, recorder) -> Report | None:
    """The drum analysis of a finished run that recorded samples (after the last part)."""
    if recorder is None or case.drum is None:
        return None
    return draw_analysis([folder], case)


def write_run_record(folder, case, steps, n, ranks, elapsed):
    """run.json: what ran, on how many ranks, for how long (for the results page)."""
    import json
    import platform
    record = {"case": case.name, "steps": int(steps), "dt": case.dt, "simulated_s": steps * case.dt,
              "particles": int(n), "ranks": int(ranks), "wall_clock_s": round(elapsed, 3),
              "particle_steps_per_s": n * steps / elapsed if elapsed > 0 else None,
              "machine": platform.machine(), "cpus": os.cpu_count(),
              "finished": time.strftime("%Y-%m-%d %H:%M:%S")}
    _atomic(folder / "run.json", lambda p: p.write_text(json.dumps(record, indent=2) + "\n"))


def write_exits(path: Path, exits) -> int:
    """exits.csv: the time, id, position and velocity of every particle that left
    through an outlet; returns how many did."""
    with open(path, "w") as f:
        f.write("time,id,x,y,z,vx,vy,vz\n")
        for t_exit, pid, x, v in exits:
            f.write(f"{t_exit:.9g},{pid}," + ",".join(f"{c:.9g}" for c in (*x, *v)) + "\n")
    return len(exits)


# -- the job ----------------------------------------------------------------------------

@dataclass
class Job:
    """Where this process stands in the MPI job that runs the case."""

    size: int = 1                 # ranks launched, the output rank included
    rank: int = 0
    writer_rank: int | None = None    # the output rank, if the run has one
    compute: object = None            # the compute ranks' communicator, with an output rank
    sender: object = None             # a compute rank's SnapshotSender to the output rank
    folder: Path | None = None        # known on every rank with an output rank

    @property
    def compute_ranks(self) -> int:
        return self.size - 1 if self.writer_rank is not None else self.size


def join_job(case: Case, out=None, output_rank: bool = False) -> Job:
    """This rank's place in the job: one thread per rank, an uncaught error on any rank
    ends the job, only rank 0 shows warnings; with ``output_rank`` the run folder is
    made now and the last rank set apart to write."""
    job = Job(size=launched_ranks())
    if job.size > 1:
        pin_threads()
        install_abort_hook()
        job.rank = world_rank()
        if job.rank != 0:
            warnings.simplefilter("ignore")
    if not output_rank:
        return job
    if job.size < 2:
        raise CaseError("--output-rank needs at least 2 MPI ranks (compute ranks plus one writer)")
    job.folder = broadcast(world(), new_run_folder(out, case.name) if job.rank == 0 else None)  # start-up only
    job.writer_rank = job.size - 1
    job.compute = world().Split(0 if job.rank < job.writer_rank else 1, job.rank)
    if job.rank != job.writer_rank:
        from .output_rank import SnapshotSender
        job.sender = SnapshotSender(world(), job.writer_rank)
    return job


def prepare_run(case: str | Case | None = None, out=None, steps: int | None = None, restart=None,
                quiet: bool = False, output_rank: bool = False):
    """The run of ``case`` (a built-in name, a case file, a :class:`Case`; default
    drum-default) into ``out`` (a new or empty folder; default bfcdem-output/NAME-TIME),
    built on this rank and ready to :meth:`~CaseRun.run`: ``steps`` steps (default: the
    rest of the case), continuing the checkpoint file ``restart`` if given.  Bad input is a
    CaseError, an output folder that cannot be used a FileExistsError."""
    if out is not None:
        check_out_folder(out)          # on every rank, before anything is built
    checkpoint, case = case_and_checkpoint(case, restart)
    job = join_job(case, out, output_rank)
    if job.writer_rank is not None and job.rank == job.writer_rank:
        return OutputRankRun(case, job)
    return CaseRun(case, job, out=out, steps=steps, quiet=quiet, checkpoint=checkpoint, restart=restart)


def run_case(case: str | Case | None = None, out=None, steps: int | None = None, restart=None,
             quiet: bool = False, output_rank: bool = False) -> RunOutcome:
    """Run a case as ``bfcdem run`` does (the arguments as for :func:`prepare_run`)."""
    return prepare_run(case, out, steps, restart, quiet, output_rank).run()


@contextmanager
def _signals_handled_by(handler):
    """``handler`` for SIGTERM and SIGINT while the run lasts, the previous ones after."""
    previous = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    for sig in STOP_SIGNALS:
        signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


class OutputRankRun:
    """The output rank's part of a run: receive and write the compute ranks' snapshots
    and samples until they end, then draw the analysis."""

    def __init__(self, case: Case, job: Job):
        self.case, self.job = case, job

    def run(self) -> RunOutcome:
        from .output_rank import release, run_writer
        case, job = self.case, self.job
        recorder = _recorder(job.folder, case)
        # a signal stops the compute ranks, which checkpoint and then end the writer's loop
        with _signals_handled_by(lambda signum, frame: None):
            run_writer(world(), list(range(job.writer_rank)), job.folder, [s.name for s in case.species],
                       drum=case.drum, title=f"{case.name}: final snapshot", recorder=recorder)
            analysis = _analysis(job.folder, case, recorder)
            release(world(), list(range(job.writer_rank)))
        return RunOutcome("output written", case, rank=job.rank, folder=job.folder,
                          compute_ranks=job.compute_ranks, output_rank=True, analysis=analysis)


# -- the observers ----------------------------------------------------------------------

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
        return int(sum_over_ranks(dem.comm, local)) if self.parallel else local


class Snapshots:
    """Every particle at each snapshot: written by rank 0 (in a grid case each
    particle's track kept too, for trajectories.png), or sent to the output rank."""

    def __init__(self, writer, sender=None, keep_tracks: bool = False):
        self.writer, self.sender, self.keep_tracks = writer, sender, keep_tracks
        self.tracks: dict[int, list] = {}

    def __call__(self, sim):
        if self.sender is not None:       # the output rank writes; the compute ranks go on
            self.sender.send(sim.dem)
            return
        state = sim.state()               # collective in a parallel run
        if self.writer is not None:
            self.writer.write(sim.time, state)
            if self.keep_tracks:
                for pid, x in zip(state["ids"], state["position"], strict=True):
                    self.tracks.setdefault(int(pid), []).append(x.copy())


class Samples:
    """Positions for the analysis (collective in a parallel run): recorded by rank 0,
    or sent to the output rank."""

    def __init__(self, recorder, sender=None):
        self.recorder, self.sender = recorder, sender

    def __call__(self, sim):
        if self.sender is not None:
            from .output_rank import SAMPLE
            self.sender.send(sim.dem, SAMPLE)
            return
        state = sim.state()
        if self.recorder is not None:
            self.recorder.add(sim.time, state)


class Checkpoints:
    """checkpoint.npz, with the samples up to it on disk beside it (every compute rank
    takes part: the state is gathered to rank 0, which writes)."""

    def __init__(self, path: Path | None, case: Case, recorder=None, sender=None, first_compute_rank=True):
        self.path, self.case, self.recorder = path, case, recorder
        self.sender, self.first_compute_rank = sender, first_compute_rank

    def __call__(self, sim):
        from .checkpoint import write_checkpoint
        if self.recorder is not None:
            self.recorder.flush()
        if self.sender is not None and self.path is not None:
            self.sender.flush(sim.dem, first_compute_rank=self.first_compute_rank)
        if self.path is not None:
            write_checkpoint(self.path, sim.dem, case_source=self.case.source)

    def write_failed(self, sim) -> Path | None:
        """The state at a failure, for a look (checkpoint.npz keeps the last good one)."""
        from .checkpoint import write_checkpoint
        if self.path is None:
            return None
        return write_checkpoint(self.path.with_name("checkpoint-failed.npz"), sim.dem, case_source=self.case.source)


class StopRequests:
    """A signal, or in a job that ``bfcdem run --np`` launched its stop file, asks the
    run to stop: it stops at the same step on every rank, with a checkpoint."""

    def __init__(self, sim, stop_file: str | None = None):
        self.sim, self.stop_file = sim, stop_file
        self.signals: list[int] = []

    def on_signal(self, signum, frame):
        self.signals.append(signum)
        self.sim.request_stop()

    def watch_stop_file(self, sim):
        """The launcher was signalled: stop here, on every rank."""
        if os.path.exists(self.stop_file):
            try:
                self.signals.append(int(Path(self.stop_file).read_text() or 15))
            except (OSError, ValueError):
                self.signals.append(15)
            sim.request_stop()

    @property
    def signal(self) -> int | None:
        return self.signals[0] if self.signals else None


class Progress:
    """The progress bar on stderr (rank 0, unless quiet), with the rate, the time and
    the contacts in force; ``asked`` false: no bar and no contact count on any rank."""

    def __init__(self, sim, name: str, total: int, n: int, contacts, shown: bool, asked: bool):
        self.sim, self.n, self.contacts, self.asked = sim, n, contacts, asked
        self.bar = None
        if shown:
            from tqdm import tqdm
            self.bar = tqdm(total=total, unit="step", desc=name, file=sys.stderr, mininterval=0.5)

    def __call__(self, done, total_steps, elapsed):
        if not self.asked:
            return
        in_force = self.contacts()       # collective: every rank takes part
        if self.bar is not None:
            self.bar.update(done - self.bar.n)
            rate = self.n * done / elapsed if elapsed > 0 else 0.0
            self.bar.set_postfix_str(f"{rate:.3g} particle-steps/s, t={self.sim.time:.3f} s, "
                                     f"{in_force} contacts", refresh=False)

    def say(self, message: str):
        """A line above the bar (on stdout without one)."""
        if self.bar is not None:
            self.bar.write(message, file=sys.stderr)
        else:
            print(message, flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()


class LogLines:
    """Time, step, rate, kinetic energy and contacts at each log interval (collective
    in a parallel run; printed by rank 0 unless quiet)."""

    def __init__(self, n: int, contacts, say, shown: bool, parallel: bool, start_step: int):
        self.n, self.contacts, self.say, self.shown, self.parallel = n, contacts, say, shown, parallel
        self.start_step, self.t_start = start_step, time.perf_counter()

    def __call__(self, sim):
        dem = sim.dem
        ke, nc = dem.kinetic_energy(), self.contacts()
        if self.parallel:
            ke = sum_over_ranks(dem.comm, ke)
        if self.shown:
            rate = self.n * (sim.step_count - self.start_step) / max(time.perf_counter() - self.t_start, 1e-9)
            self.say(f"bfcdem: t = {sim.time:.5g} s, step {sim.step_count}, {rate:.3g} particle-steps/s, "
                     f"kinetic energy {ke:.4g} J, {nc} contacts")


# -- the run ----------------------------------------------------------------------------

class CaseRun:
    """A case built on this rank, with its output, ready to :meth:`run`."""

    def __init__(self, case: Case, job: Job, out=None, steps: int | None = None, quiet: bool = False,
                 checkpoint=None, restart=None):
        from .runner import build
        self.case, self.job, self.quiet = case, job, quiet
        if job.sender is not None:
            self.built = build(case, n_ranks=job.compute_ranks, comm=job.compute, parallel=True)
            self.folder = job.folder
        else:
            self.built = build(case, n_ranks=job.size)
            self.folder = new_run_folder(out, case.name) if job.rank == 0 else None
        self.sim = self.built.sim
        if checkpoint is not None:
            _restore(self.sim, checkpoint, restart)
        self.total = max(0, case.steps - self.sim.step_count) if steps is None else steps
        writes = job.rank == 0 and job.sender is None
        self.writer = SnapshotWriter(self.folder, [s.name for s in case.species]) if writes else None
        self.recorder = _recorder(self.folder, case) if writes else None
        first = job.compute is None or job.compute.Get_rank() == 0
        self.checkpoints = Checkpoints(self._checkpoint_path(), case, self.recorder, job.sender, first)
        self.stops = StopRequests(self.sim, os.environ.get(STOP_FILE_VARIABLE))
        self.snapshots = Snapshots(self.writer, job.sender, keep_tracks=self.built.grid is not None)
        self.progress = None
        self.n = 0

    def _checkpoint_path(self) -> Path | None:
        path = self.folder / "checkpoint.npz" if self.folder is not None else None
        if self.job.size > 1 and self.job.sender is None:
            path = broadcast(world(), path)       # start-up only
        return path

    def _observe(self):
        """The observers, in the order they act at a step they share."""
        sim, case, job = self.sim, self.case, self.job
        if case.checkpoint_every and self.checkpoints.path is not None:
            sim.every(case.checkpoint_every, self.checkpoints)
        if job.size > 1 and self.stops.stop_file:
            sim.every(STOP_FILE_CHECK_STEPS, self.stops.watch_stop_file)
        self.snapshots(sim)
        sim.every(case.snapshot_every, self.snapshots)
        if case.sample_every:
            samples = Samples(self.recorder, job.sender)
            samples(sim)
            sim.every(case.sample_every, samples)
        self.n = sim.n_particles
        contacts = ContactCount(sim, job.size > 1)
        shown = not self.quiet and job.rank == 0
        self.progress = Progress(sim, case.name, self.total, self.n, contacts, shown, asked=not self.quiet)
        sim.every(case.log_every, LogLines(self.n, contacts, self.progress.say, shown, job.size > 1,
                                           sim.step_count))

    def run(self) -> RunOutcome:
        """Step to the end, or to a stop by a signal (with a checkpoint), or to a failure
        (with the failed state in checkpoint-failed.npz)."""
        from particles.dem import SimulationError

        from .simulation import RunInterrupted
        with _signals_handled_by(self.stops.on_signal):
            self._observe()
            t0 = time.perf_counter()
            try:
                self.sim.run(steps=self.total, progress=self.progress)
            except RunInterrupted as exc:
                self.progress.close()
                return self._stopped(exc)
            except SimulationError as exc:
                self.progress.close()
                return self._failed(exc)
            elapsed = time.perf_counter() - t0
            self.progress.close()
            if self.job.sender is not None:
                return self._finished_with_output_rank(elapsed)
            return self._finished(elapsed)

    def _outcome(self, status: str, **how) -> RunOutcome:
        return RunOutcome(status, self.case, rank=self.job.rank, folder=self.folder, steps=self.total,
                          particles=self.n, compute_ranks=self.job.compute_ranks,
                          output_rank=self.job.sender is not None, checkpoint=self.checkpoints.path, **how)

    def _stopped(self, exc) -> RunOutcome:
        self.checkpoints(self.sim)        # collective: every rank stopped at the same step
        if self.job.sender is not None:
            self.job.sender.close()
        return self._outcome("stopped", error=exc, stopped_by=self.stops.signal)

    def _failed(self, exc) -> RunOutcome:
        # a guard stops every rank at the same step: the failed state is gathered and
        # written; any other failure is this rank's alone
        collective = self.job.size == 1 or getattr(exc, "collective", False)
        failed = self.checkpoints.write_failed(self.sim) if collective else None
        if self.job.sender is not None and collective:
            self.job.sender.close()
        last = self.writer.entries[-1][0] if self.writer is not None else None
        return self._outcome("failed", error=exc, collective=collective, failed_state=failed, snapshots_until=last)

    def _finished_with_output_rank(self, elapsed: float) -> RunOutcome:
        sim, sender = self.sim, self.job.sender
        if sim.step_count % self.case.snapshot_every != 0:      # the final state still to write
            sender.send(sim.dem)
        sender.close()
        outcome = self._outcome("finished", elapsed=elapsed, remaining=sim.n_particles)
        if self.job.rank == 0:
            write_run_record(self.folder, self.case, self.total, self.n, self.job.compute_ranks, elapsed)
        return outcome

    def _finished(self, elapsed: float) -> RunOutcome:
        sim, case, folder = self.sim, self.case, self.folder
        final = sim.state()
        outcome = self._outcome("finished", elapsed=elapsed, remaining=sim.n_particles)  # collective
        self.checkpoints(sim)
        if self.job.rank != 0:
            return outcome
        if self.writer.entries[-1][0] != sim.time:
            self.writer.write(sim.time, final)
        from .output import bed_png
        bed_png(folder / "bed.png", final, [s.name for s in case.species], drum=case.drum,
                title=f"{case.name}: t = {sim.time:.3f} s, {outcome.remaining} particles")
        self._write_grid_views()
        if self.built.exits is not None:
            outcome.exits = write_exits(folder / "exits.csv", self.built.exits.exits)
        write_run_record(folder, case, self.total, self.n, self.job.size, elapsed)
        outcome.analysis = _analysis(folder, case, self.recorder)
        return outcome

    def _write_grid_views(self):
        """grid.vtu (with the fluid's fields) and trajectories.png of a grid case."""
        grid = self.built.grid
        if grid is None:
            return
        from grids import io as grid_io

        from .runner import trajectories_png
        coupling = self.built.coupling
        grid_io.write(self.folder / "grid.vtu", grid, coupling.fields if coupling else None)
        trajectories_png(self.folder / "trajectories.png", self.snapshots.tracks, grid,
                         title=f"{self.case.name}: {self.n} particles, t = 0 to {self.sim.time:.3f} s")


# -- an ensemble ------------------------------------------------------------------------

@dataclass
class EnsembleOutcome:
    """An ensemble's folder, its members' run folders and, for a drum case with
    samples, the pooled analysis."""

    folder: Path
    members: list
    report: Report | None = None


def run_seeds(case: str | Case | None, count: int, out=None, n_ranks: int = 1, jobs: int | None = None,
              steps: int | None = None, log=print) -> EnsembleOutcome:
    """An ensemble of ``count`` members over fill seeds (:mod:`coupling.ensemble`), each
    a run of its own, then pooled; a finished member is not run again."""
    from . import ensemble
    from .reports import draw_ensemble
    case = case if isinstance(case, Case) else load_case(case or DEFAULT_CASE)
    seeds = ensemble.member_seeds(case.source, count)
    folder = Path(out) if out else Path("bfcdem-output") / f"{case.name}-ensemble-{time.strftime('%Y%m%d-%H%M%S')}"
    runs = ensemble.run_ensemble(case.source, folder, seeds, n_ranks=n_ranks, jobs=jobs, steps=steps, log=log)
    report = draw_ensemble(folder, case) if case.drum is not None and case.sample_every else None
    return EnsembleOutcome(folder, runs, report)
