"""``bfcdem results``: the paper's drum studies rerun as ensembles, analysed and written up.

    bfcdem results                 # the screen, the ensembles, the page (about 2 hours on 2 cores)
    bfcdem results --screen-only   # the calibration screen alone (about 40 minutes)

Runs go into ``--runs`` (default ``bfcdem-results``), one folder per study, each an
ensemble folder (:mod:`coupling.ensemble`): ``RUNS/<study>/seed-<s>/``.  The studies:

* ``screen/<point>`` — case-1 for 10 s at every point of the calibration screen
  (:mod:`coupling.calibration`), three seeds each;
* ``case1``, ``case2`` — the paper-literal cases, 40 s, five and three seeds;
* ``case1-high-grip``, ``case2-high-grip`` — case-1 and case-2 at the strongest grip of
  the screen, 40 s, three seeds;
* ``case1-grid-walls`` — case-1 against the drum grid's wall faces (the paper's walls),
  three seeds;
* ``case1-axial`` — case-1 started separated along the axis (one run);
* ``uniform`` — the 10,000-sphere bed, 1 s (one run; the answer is the same on any
  number of ranks, and one rank per run keeps both cores busy).

Members run as separate processes, one per core; a finished member is used again, so
the page can be redrawn from existing runs in a minute, and an interrupted call goes
on where it stopped.  The page goes to ``DOCS/results.md``, its figures to
``DOCS/img/results/``; ``RUNS/timings.json`` records how long each call took.
"""
from __future__ import annotations

import json
import sys
import time
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from . import calibration, ensemble
from .output import _atomic
from .results_page import write_page

SEEDS = 3          # members of an ensemble (Student's t at 2 degrees of freedom: 4.30)


@dataclass(frozen=True)
class Study:
    """One ensemble of the page: a built-in case, its overrides, its members."""

    name: str
    case: str
    changes: dict = field(default_factory=dict)
    seeds: int = SEEDS
    ranks: int = 1


# in the order they are started: the longest first, so that the cores stay busy to the end
STUDIES = (
    Study("uniform", "drum-uniform", seeds=1),
    Study("case1", "drum-case1", seeds=5),
    Study("case2", "drum-case2"),
    Study("case1-high-grip", "drum-case1-high-grip"),
    Study("case2-high-grip", "drum-case2-high-grip"),
    Study("case1-grid-walls", "drum-case1", {"drum.walls": "grid", "grid.walls": True}),
    Study("case1-axial", "drum-case1-axial", seeds=1),
)


def case_data(name: str) -> dict:
    return tomllib.loads(resources.files("coupling").joinpath("cases", f"{name}.toml").read_text())


def screen_studies() -> tuple[Study, ...]:
    data = case_data("drum-case1")
    return tuple(Study(f"screen/{p.name}", "drum-case1", calibration.screen_changes(data, p),
                       seeds=calibration.SCREEN_SEEDS) for p in calibration.POINTS)


def run_studies(runs: Path, studies, seeds: int | None, steps: int | None, jobs: int | None,
                log=print) -> dict:
    """Run every member that is missing, one process per core; returns {study: folder}."""
    folders, by_ranks = {}, {}
    for study in studies:
        data = case_data(study.case)
        folder = runs / study.name
        ensemble.claim(folder, data, study.changes, steps)
        count = study.seeds if seeds is None else min(seeds, study.seeds)
        _, todo = ensemble.prepare(data, folder, ensemble.member_seeds(data, count), study.changes)
        by_ranks.setdefault(study.ranks, []).extend(todo)
        folders[study.name] = folder
    started, ran = time.perf_counter(), sum(len(t) for t in by_ranks.values())
    for ranks, todo in sorted(by_ranks.items()):
        log(f"bfcdem: results: {len(todo)} member run(s) on {ranks} rank(s) each")
        ensemble.run_members(todo, n_ranks=ranks, jobs=jobs, steps=steps, log=log)
    _record_timing(runs, ran, time.perf_counter() - started)
    return folders


def _record_timing(runs: Path, members: int, seconds: float):
    path = runs / "timings.json"
    held = json.loads(path.read_text()) if path.exists() else []
    held.append({"finished": time.strftime("%Y-%m-%d %H:%M:%S"), "members_run": members,
                 "wall_clock_s": round(seconds, 1)})
    _atomic(path, lambda p: p.write_text(json.dumps(held, indent=1) + "\n"))


def analyse_studies(folders: dict, studies, log=print) -> dict:
    """Every study's members analysed anew and pooled; returns {study: pooled summary}."""
    from .case import parse_case
    from .reports import draw_ensemble
    pooled = {}
    for study in studies:
        folder = folders[study.name]
        log(f"bfcdem: results: {study.name}: analysing {folder}")
        report = draw_ensemble(folder, parse_case(ensemble.override(case_data(study.case), study.changes)))
        for line in report.lines():
            log(f"bfcdem: {line}")
        pooled[study.name] = report.summary
    return pooled


def main(args) -> int:
    runs, docs = Path(args.runs), Path(args.docs)
    for flag, value in (("--seeds", args.seeds), ("--jobs", args.jobs), ("--steps", args.steps)):
        if value is not None and value < 1:
            print(f"bfcdem: error: {flag} = {value} is invalid; allowed: an integer >= 1", file=sys.stderr)
            return 2
    studies = screen_studies() + (() if args.screen_only else STUDIES)
    try:
        folders = run_studies(runs, studies, args.seeds, args.steps, args.jobs)
        pooled = analyse_studies(folders, studies)
        page = write_page(pooled, folders, studies, runs, docs, shortened=args.steps is not None)
    except (ValueError, RuntimeError, FileNotFoundError) as exc:
        print(f"bfcdem: error: {exc}", file=sys.stderr)
        return 2
    print(f"bfcdem: results: wrote {page} and {docs / 'img' / 'results'}")
    return 0
