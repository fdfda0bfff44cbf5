"""The drum analysis of a run or of an ensemble, drawn from its folders, and the
headline lines that ``bfcdem`` prints of it.

    report = draw_analysis([run, restart], case)     # figures into restart/analysis
    report = draw_ensemble(ensemble_folder)          # pooled into ensemble_folder/ensemble
    report.summary["lacey"], report.lines()
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from .case import CaseError, parse_case

ANALYSIS_FILES = "maps.png, lacey.png, end_slices.png, repose.png, top_views.png, CSV files, summary.json"
ENSEMBLE_FILES = "summary.json, lacey.png, regime.png, circulation.png, maps.png"


@dataclass
class Report:
    """A drawn analysis: its summary (what ``summary.json`` holds) and its folder;
    ``members`` is an ensemble's member count (None for a run and its restarts)."""

    summary: dict
    folder: Path
    members: int | None = None

    def lines(self) -> list[str]:
        """The headline numbers and where the figures are."""
        if self.members is None:
            return summary_lines(self.summary) + [f"analysis in {self.folder} ({ANALYSIS_FILES})"]
        return ensemble_lines(self.summary) + [
            f"pooled analysis of {self.members} members in {self.folder} ({ENSEMBLE_FILES}); "
            f"each member's own in its analysis/"]


def report_options(case, average_from: float | None = None, average_to: float | None = None):
    """The case's [analysis] table as :class:`ReportOptions` (the defaults without a
    case), with the ends of the averaging window given here in place of the case's."""
    from .drum_report import ReportOptions
    options = ReportOptions(**(dict(case.analysis) if case is not None else {}))
    if average_from is not None:
        options.average_from = average_from
    if average_to is not None:
        options.average_to = average_to
    if options.average_to is not None and options.average_to <= options.average_from:
        raise CaseError(f"--average-to = {options.average_to:g} is invalid; allowed: a time after "
                        f"--average-from = {options.average_from:g} s")
    return options


def draw_analysis(folders, case=None, out=None, average_from=None, average_to=None) -> Report:
    """Read the samples of ``folders`` (a run and its restarts) and draw every figure
    into ``out`` (default: the last folder's ``analysis``)."""
    from .drum_report import write_report
    from .samples import read_samples
    samples = read_samples(*folders)
    options = report_options(case, average_from, average_to)
    target = Path(out) if out is not None else Path(folders[-1]) / "analysis"
    name = case.name if case is not None else Path(folders[-1]).name
    return Report(write_report(samples, target, options, title=f"{name}:"), target)


def draw_ensemble(folder, case=None, out=None, average_from=None, average_to=None) -> Report:
    """The pooled analysis of an ensemble folder's finished members into ``out``
    (default ``FOLDER/ensemble``); the case defaults to the folder's own."""
    from . import ensemble
    from .ensemble_report import write_ensemble_report
    if case is None:
        case = parse_case(json.loads((Path(folder) / ensemble.MANIFEST).read_text())["case"])
    options = report_options(case, average_from, average_to)
    runs = ensemble.members(folder)
    target = Path(out) if out is not None else Path(folder) / "ensemble"
    pooled = write_ensemble_report(runs, target, options, title=f"{case.name}:")
    return Report(pooled, target, members=len(runs))


def case_of_run(folder):
    """The case that a run folder's checkpoint holds (its [analysis] table included);
    None without a readable one."""
    ckpt = Path(folder) / "checkpoint.npz"
    if not ckpt.exists():
        return None
    from .checkpoint import read_checkpoint
    try:
        return parse_case(read_checkpoint(ckpt)["meta"]["case"], where=str(ckpt))
    except (ValueError, KeyError):
        return None


def summary_lines(summary: dict) -> list[str]:
    """The headline numbers of one run's analysis."""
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
                 f"{_with_interval(r['rotation_ratio'])}; carry angle "
                 f"{_with_interval(r['carry_angle_deg'], '.1f')} deg")
    if "lacey" in pooled:
        la = pooled["lacey"]
        lines.append(f"Lacey index of {la['species']}: window mean {_with_interval(la['window_mean'])}, "
                     f"lowest 1 s mean {_with_interval(la['lowest_1s_mean_in_window'])}")
    e = pooled["end_slices"]
    lines.append(f"{e['species']} in the end slices over overall: {_with_interval(e['ratio'], '.2f')}")
    return lines
