"""The drum analysis of an ensemble: every member analysed alike, pooled over the seeds.

Into ``OUT/ensemble`` (or the folder given) go:

* ``summary.json`` — every number of the members' summaries as its mean over the
  members with a 95 % interval and the members' own values
  (:func:`coupling.ensemble.pool`), the members' folders and seeds;
* ``lacey.png``, ``lacey.csv`` — the Lacey index over time: each member, the mean and
  its 95 % band;
* ``regime.png``, ``regime.csv`` — the wall layer's speed ratio, the members' mean share
  per bin and their spread;
* ``circulation.png``, ``circulation.csv`` — the end view averaged over the members;
* ``maps.png``, ``maps_<species>.csv`` — the top-view maps averaged over the members.

Each member is analysed from its samples with the same options, so an ensemble drawn
again with another window is consistent; the members' own ``analysis/`` folders are
redrawn too.
"""
from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np

from . import analysis, drum_report
from .drum_report import ReportOptions, _csv, _savefig
from .ensemble import interval, pool
from .output import _atomic
from .samples import read_samples


def analyse_members(runs: list[Path], options: ReportOptions, title: str = "") -> list[tuple]:
    """(summary, series, samples) of every member, each also drawn into its own ``analysis/``."""
    out = []
    for run in runs:
        samples = read_samples(run)
        member_options = copy.deepcopy(options)
        summary, series = drum_report.analyse(samples, member_options)
        drum_report.draw_report(samples, Path(run) / "analysis", member_options, summary, series,
                                title=f"{title} {Path(run).name}:".strip())
        out.append((summary, series, samples))
    return out


def write_ensemble_report(runs: list[Path], folder, options: ReportOptions | None = None, title: str = "") -> dict:
    """Analyse every member, pool them, draw the figures; returns the pooled summary."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not runs:
        raise ValueError("the ensemble has no finished member yet")
    options = options or ReportOptions()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    members = analyse_members(runs, options, title)
    summaries = [m[0] for m in members]
    pooled = pool(summaries)
    pooled["members"] = [str(r) for r in runs]
    pooled["member_count"] = len(runs)
    frame = analysis.DrumFrame.of(members[0][2])
    stays = _lacey_figure(plt, folder, members, title)
    if stays is not None:
        pooled["lacey_of_mean"] = stays
    _regime_figure(plt, folder, summaries, title)
    _circulation_figure(plt, folder, members, frame, title)
    _maps_figure(plt, folder, members, frame, options, title)
    _atomic(folder / "summary.json", lambda p: p.write_text(json.dumps(pooled, indent=2) + "\n"))
    return pooled


def _lacey_figure(plt, folder: Path, members, title: str) -> dict | None:
    """lacey.png and lacey.csv; returns the lowest one-second means, over the averaging
    window, of the members' mean index and of the lower end of its 95 % interval."""
    if not all("lacey" in m[1] for m in members):
        return None
    n = min(len(m[1]["lacey"][1.0][0]) for m in members)
    t = members[0][1]["lacey"][1.0][0][:n]
    curves = np.array([m[1]["lacey"][1.0][1][:n] for m in members])
    mean, low, high = band(curves)
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for c in curves:
        ax.plot(t, c, lw=0.4, color="0.6")
    ax.fill_between(t, low, high, color="C0", alpha=0.25, lw=0, label="95 % interval of the mean")
    ax.plot(t, mean, lw=1.0, color="C0", label=f"mean of {len(curves)} seeds")
    ax.axhline(0.8, color="r", lw=0.6, ls="--")
    ax.set_ylim(-0.1, 1.3)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("Lacey index M")
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(f"{title} Lacey index over {len(curves)} seeds".strip(), fontsize=10)
    fig.tight_layout()
    _savefig(fig, folder / "lacey.png")
    plt.close(fig)
    _csv(folder / "lacey.csv", ["time_s", "mean", "low95", "high95"] + [f"member_{k}" for k in range(len(curves))],
         [t, mean, low, high, *curves])
    summary = members[0][0]
    in_window = t >= summary["window"]["from"] - 1e-9
    width = max(1, int(round(1.0 / members[0][2].interval))) if members[0][2].interval > 0 else 1

    def lowest(series):
        smooth = drum_report.running_mean(series, width)[in_window]
        return float(np.nanmin(smooth)) if np.isfinite(smooth).any() else None
    return {"window_from": summary["window"]["from"], "lowest_1s_mean": lowest(mean),
            "lowest_1s_low95": lowest(low) if len(curves) > 1 else None}


def band(curves: np.ndarray):
    """Mean and 95 % interval of each column of ``curves`` (members × frames), as
    :func:`coupling.ensemble.interval` gives them one by one; NaN where undefined."""
    from scipy.stats import t as student
    finite = np.isfinite(curves)
    k = finite.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(k > 0, np.nansum(curves, axis=0) / k, np.nan)
        sd = np.sqrt(np.nansum((curves - mean) ** 2, axis=0) / (k - 1))
        half = np.where(k > 1, student.ppf(0.975, np.maximum(k - 1, 1)) * sd / np.sqrt(k), np.nan)
    return mean, mean - half, mean + half


def _regime_figure(plt, folder: Path, summaries: list[dict], title: str):
    riding = interval([s["regime"]["wall_layer"]["riding_fraction"] for s in summaries])["mean"]
    drum_report.draw_speed_ratios(plt, folder, [s["regime"]["wall_layer"]["histogram"] for s in summaries],
                                  riding, f"{title} wall layer")


def _circulation_figure(plt, folder: Path, members, frame, title: str):
    views = [m[1]["end_view"] for m in members]
    h_edges, v_edges = views[0][0], views[0][1]
    counts = np.array([v[2] for v in views])
    density = counts.mean(axis=0)
    # velocities weighted by each member's counts, so that empty cells do not dilute them
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_h, mean_v = (np.sum([np.nan_to_num(v[k]) * c for v, c in zip(views, counts, strict=True)], axis=0)
                          / counts.sum(axis=0) for k in (3, 4))
    drum_report.draw_circulation(plt, folder, (h_edges, v_edges, density, mean_h, mean_v), frame,
                                 f"{title} {len(views)} seeds:".strip())


def _maps_figure(plt, folder: Path, members, frame, options: ReportOptions, title: str):
    s_edges, h_edges, _ = members[0][1]["maps"]
    names = [n for n in members[0][1]["maps"][2] if all(n in m[1]["maps"][2] for m in members)]
    maps = {n: np.mean([m[1]["maps"][2][n] for m in members], axis=0) for n in names}
    drum_report.draw_maps(plt, folder, s_edges, h_edges, maps, frame, options,
                          f"{title} mean of {len(members)} seeds:".strip(), "")
