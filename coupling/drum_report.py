"""The drum analysis written out: PNG figures, the CSV behind each, and summary.json.

``bfcdem analyse RUN [RUN ...]`` and the end of a run that recorded samples call
:func:`write_report`.  Into the report folder (``RUN/analysis`` unless told) go:

* ``maps.png``, ``maps_<species>.csv`` — time-averaged top-view maps (cells of
  ``map_cell``, each species normalised to sum 1);
* ``axial_profiles.png``, ``axial_profiles.csv`` — share and number fraction per
  axial slice;
* ``lacey.png``, ``lacey.csv`` — Lacey's index over time (bins of ``lacey_cell``, and of
  half and 1.5 times that for the sensitivity to the bin size);
* ``end_slices.png``, ``end_slices.csv`` — the large species' fraction near the end walls;
* ``repose.png``, ``repose.csv`` — the dynamic angle of repose over time;
* ``top_view_tNNN.NNs.png`` — top views of the bed at chosen times (the paper's
  Figs. 6, 7 and 10), ``top_views.png`` — all of them on one page;
* ``regime.png``, ``regime.csv`` — the wall layer's speed around the axis over the
  wall's (is the bed carried or does the wall slide under it);
* ``circulation.png``, ``circulation.csv`` — the time-averaged end view: density and
  mean velocity in the cross-section (does the bed rise with the wall and fall back);
* ``summary.json`` — the numbers (averaging window, indices, fractions, angles, regime).

The folder only ever holds files derived from the samples, so drawing again replaces
them; the samples themselves are never touched.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import analysis
from .output import _atomic
from .samples import Samples


@dataclass
class ReportOptions:
    """What the report averages over and how it bins (the [analysis] table of a case)."""

    average_from: float = 20.0          # s: start of the time-averaging window
    average_to: float | None = None     # s: its end (default: the last sample)
    map_cell: float = 2.5e-3            # m: the paper's 2.5 mm cells
    lacey_cell: float = 1.0e-2          # m: cubic bins of the mixing index
    axial_bin: float = 2.5e-3           # m: slices of the axial profiles
    end_slice_diameters: float = 1.5    # end-slice width in diameters of the largest species
    snapshot_times: tuple = (0.0, 1.0, 5.0, 20.0, 40.0)   # s: top views (the nearest samples)
    notes: list = field(default_factory=list)


def _atomic_text(path: Path, text: str):
    _atomic(path, lambda p: p.write_text(text))


def _savefig(fig, path: Path):
    _atomic(path, lambda p: fig.savefig(p, dpi=110, format="png"))


def _csv(path: Path, header: list[str], columns: list[np.ndarray]):
    rows = np.column_stack([np.asarray(c, float) for c in columns]) if columns else np.zeros((0, 0))
    lines = [",".join(header)]
    lines += [",".join(f"{v:.9g}" for v in row) for row in rows]
    _atomic_text(path, "\n".join(lines) + "\n")


def averaging_window(samples: Samples, options: ReportOptions) -> tuple[float, float]:
    """The window [t0, t1] of the time averages; if the run ends before ``average_from``,
    its second half (with a note saying so)."""
    t_first, t_last = float(samples.time[0]), float(samples.time[-1])
    t1 = t_last if options.average_to is None else min(options.average_to, t_last)
    t0 = options.average_from
    if t0 > t1 or samples.window(t0, t1).n_frames == 0:
        t0 = t_first + 0.5 * (t_last - t_first)
        t1 = t_last
        options.notes.append(f"the run ends at t = {t_last:.4g} s, before the averaging window "
                             f"starts ({options.average_from:g} s): its second half, "
                             f"t = {t0:.4g} to {t1:.4g} s, is averaged instead")
    return t0, t1


def _large_species(samples: Samples) -> int:
    """The species of the largest diameter (the one that gathers at the end walls)."""
    sizes = [samples.radius[samples.species == k].max() if np.any(samples.species == k) else 0.0
             for k in range(len(samples.species_names))]
    return int(np.argmax(sizes))


def _finite(reduce, x: np.ndarray) -> float | None:
    """``reduce`` over the finite values of x; None when there are none (an index that
    is undefined in every frame: bins that hold one particle each)."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(reduce(x)) if x.size else None


def running_mean(x: np.ndarray, width: int) -> np.ndarray:
    """The centred running mean of ``width`` frames (NaN where the window is not full)."""
    out = np.full(len(x), np.nan)
    if width > len(x):
        return out
    c = np.concatenate([[0.0], np.cumsum(np.nan_to_num(x))])
    lo = width // 2
    out[lo:lo + len(x) - width + 1] = (c[width:] - c[:-width]) / width
    return out


LACEY_BIN_FACTORS = (0.5, 1.0, 1.5)     # the bin sizes shown, in units of lacey_cell


def analyse(samples: Samples, options: ReportOptions) -> tuple[dict, dict]:
    """Every series of the report, computed once, and the numbers drawn from them.

    Returns (summary, series): ``series`` holds the window's maps and axial profiles and
    the whole run's Lacey index (per bin size), end-slice fractions and angles; the
    summary's window figures are taken from those frame by frame."""
    t0, t1 = averaging_window(samples, options)
    window = samples.window(t0, t1)
    in_window = (samples.time >= t0 - 1e-9) & (samples.time <= t1 + 1e-9)
    names = samples.species_names
    counts = {n: int(np.sum(samples.species == k)) for k, n in enumerate(names)}
    series = {}
    out = {"samples": {"first": float(samples.time[0]), "last": float(samples.time[-1]),
                       "frames": samples.n_frames, "interval": samples.interval},
           "window": {"from": t0, "to": t1, "frames": window.n_frames},
           "counts": counts, "cells": {"map": options.map_cell, "lacey": options.lacey_cell,
                                       "axial": options.axial_bin}}
    present = [n for n in names if counts[n] > 0]
    series["maps"], out["maps"] = _maps(window, options.map_cell, present, 0.5 * (t0 + t1))
    series["axial"] = analysis.axial_profiles(window, options.axial_bin)
    _, share, fraction = series["axial"]
    out["axial"] = {n: {"share_cv": float(np.std(share[n]) / np.mean(share[n])),
                        "fraction_min": float(np.nanmin(fraction[n])), "fraction_max": float(np.nanmax(fraction[n]))}
                    for n in share}
    if len(present) >= 2:
        series["lacey"] = {factor: analysis.lacey_index(samples, factor * options.lacey_cell,
                                                        species=names.index(present[0]))
                           for factor in LACEY_BIN_FACTORS}
        out["lacey"] = _lacey_summary(series["lacey"], present[0], options.lacey_cell, in_window, samples.interval)
    large = _large_species(samples)
    width = options.end_slice_diameters * 2.0 * float(samples.radius[samples.species == large].max())
    series["ends"] = analysis.end_slice_fraction(samples, width, large)
    out["end_slices"] = _end_slices_summary(series["ends"], in_window, names[large], width)
    series["angle"] = analysis.angle_of_repose(samples)
    out["angle_of_repose"] = _angle_summary(series["angle"][1][in_window])
    out["cross_section"] = {n: {region: {"distance_from_axis": d, "toward_rising_wall": h}
                                for region, (d, h) in where.items()}
                            for n, where in analysis.cross_section_position(window, width).items()}
    out["regime"] = analysis.regime(window)
    series["end_view"] = analysis.end_view(window, options.map_cell)
    out["notes"] = list(options.notes)
    return out, series


def _maps(window: Samples, cell: float, present: list[str], half: float) -> tuple:
    """The window's top-view maps, and how they differ: between the species, and each
    species' between the two half-windows (the sampling noise)."""
    maps_series = analysis.top_view_maps(window, cell)
    maps = maps_series[2]
    _, _, first = analysis.top_view_maps(window.window(None, half), cell)
    _, _, second = analysis.top_view_maps(window.window(half, None), cell)
    between = analysis.map_difference(maps[present[0]], maps[present[1]]) if len(present) >= 2 else None
    halves = {n: analysis.map_difference(first[n], second[n]) for n in present if n in first and n in second}
    summary = {"difference_between_species": between, "difference_between_half_windows": halves}
    noise = list(halves.values())
    # the species' difference in units of the half-window difference (the sampling noise)
    summary["noise_ratio"] = (between / float(np.mean(noise)) if between is not None and noise
                              and np.mean(noise) > 0 else None)
    return maps_series, summary


def _lacey_summary(lacey: dict, species: str, lacey_cell: float, in_window, interval: float) -> dict:
    """The Lacey index's figures: at the start, over the window (per bin size), its
    maximum, when it first reaches 0.8, and its low points."""
    t, m, n_bar = lacey[1.0]
    out = {"species": species, "first": _finite(lambda x: x[0], m[:1]),
           "mean_particles_per_bin": float(np.mean(n_bar)),
           "window_mean": _finite(np.mean, m[in_window]), "window_min": _finite(np.min, m[in_window])}
    out["window_mean_by_bin"] = {f"{factor * lacey_cell * 1e3:g} mm": _finite(np.mean, lacey[factor][1][in_window])
                                 for factor in LACEY_BIN_FACTORS}
    out["max"] = _finite(np.max, m)
    out["time_of_max"] = float(t[int(np.nanargmax(m))]) if np.isfinite(m).any() else None
    reached = np.flatnonzero(m >= 0.8)
    out["first_time_at_0.8"] = float(t[reached[0]]) if len(reached) else None
    out["min_from_20s"] = _finite(np.min, m[t >= 20.0 - 1e-9])
    # a single frame's index of a few hundred particles jumps by about 0.1: the lowest
    # one-second mean is the index's low point without that noise
    smooth = running_mean(m, max(1, int(round(1.0 / interval))) if interval > 0 else 1)
    out["lowest_1s_mean_in_window"] = (float(np.nanmin(smooth[in_window]))
                                       if np.isfinite(smooth[in_window]).any() else None)
    return out


def _end_slices_summary(ends_series: dict, in_window, species: str, width: float) -> dict:
    """The large species' fraction in the end slices over the window, pooled and per end."""
    ends = {k: v[in_window] for k, v in ends_series.items()}
    pooled = float(ends["species_in_ends"].sum() / max(ends["in_ends"].sum(), 1))
    overall = float(np.mean(ends["overall"]))
    return {"species": species, "width": width, "fraction_in_end_slices": pooled,
            "overall_fraction": overall, "ratio": pooled / overall if overall > 0 else None,
            "first_end": float(np.nanmean(ends["first_end"])),
            "second_end": float(np.nanmean(ends["second_end"]))}


def _angle_summary(angle: np.ndarray) -> dict:
    """The angle of repose over the window's frames where the bed surface has one.

    A slumping bed swings between the angle an avalanche leaves and the one that starts
    the next: the 10th and 90th percentiles bound that swing."""
    finite = angle[np.isfinite(angle)]
    return {"mean_deg": float(np.mean(finite)) if len(finite) else None,
            "std_deg": float(np.std(finite)) if len(finite) else None,
            "p10_deg": float(np.percentile(finite, 10)) if len(finite) else None,
            "p90_deg": float(np.percentile(finite, 90)) if len(finite) else None,
            "frames": int(len(finite))}


def write_report(samples: Samples, folder, options: ReportOptions | None = None, title: str = "") -> dict:
    """Every figure, its CSV and summary.json into ``folder``; returns the summary."""
    options = options or ReportOptions()
    summary, series = analyse(samples, options)
    draw_report(samples, folder, options, summary, series, title)
    return summary


def draw_report(samples: Samples, folder, options: ReportOptions, summary: dict, series: dict, title: str = ""):
    """The figures, CSV files and summary.json of an analysis already made (:func:`analyse`)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    t0, t1 = summary["window"]["from"], summary["window"]["to"]
    present = [n for n in samples.species_names if summary["counts"][n] > 0]
    frame = analysis.DrumFrame.of(samples)
    span = f"t = {t0:.3g} to {t1:.3g} s, {samples.window(t0, t1).n_frames} frames"

    s_edges, h_edges, maps = series["maps"]
    draw_maps(plt, folder, s_edges, h_edges, {n: maps[n] for n in present}, frame, options, title, span)
    draw_axial_profiles(plt, folder, series["axial"], present, frame, f"{title} axial profiles ({span}; "
                        f"slices {options.axial_bin * 1e3:g} mm)".strip())
    if "lacey" in series:
        draw_lacey(plt, folder, series["lacey"], options.lacey_cell,
                   f"{title} mixing of {present[0]} (cubic bins)".strip())
    draw_end_slices(plt, folder, series["ends"], summary, title)
    draw_repose(plt, folder, series["angle"], summary, title)
    draw_speed_ratios(plt, folder, summary["regime"]["wall_layer"]["histogram"],
                      summary["regime"]["wall_layer"]["riding_fraction"], f"{title} wall layer ({span})")
    draw_circulation(plt, folder, series["end_view"], frame, title)
    draw_top_views(plt, folder, samples, options.snapshot_times, frame, title)
    _atomic_text(folder / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


def _finish(plt, fig, path: Path, **layout):
    """Lay the figure out, write it to path and free it."""
    fig.tight_layout(**layout)
    _savefig(fig, path)
    plt.close(fig)


def draw_axial_profiles(plt, folder: Path, axial, present: list[str], frame, title: str):
    """axial_profiles.png and .csv: each species' share and number fraction per axial slice."""
    edges, share, fraction = axial
    centres = 0.5 * (edges[1:] + edges[:-1]) / frame.length
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for name in present:
        a1.plot(centres, share[name] / (edges[1] - edges[0]) * frame.length, label=name)
        a2.plot(centres, fraction[name], label=name)
    a1.axhline(1.0, color="k", lw=0.6, ls=":")
    a1.set_ylabel("share per slice / uniform")
    a1.legend()
    a2.set(ylabel="number fraction in slice", xlabel="x / L", ylim=(0, 1))
    fig.suptitle(title)
    _finish(plt, fig, folder / "axial_profiles.png")
    header, cols = ["x_over_L"], [centres]
    for name in present:
        header += [f"share_{name}", f"fraction_{name}"]
        cols += [share[name], fraction[name]]
    _csv(folder / "axial_profiles.csv", header, cols)


def draw_lacey(plt, folder: Path, lacey: dict, lacey_cell: float, title: str):
    """lacey.png and .csv: Lacey's index over the whole run, with half and 1.5 times the
    bin size for the sensitivity to it (``lacey`` maps the factor to (t, M, mean count))."""
    t, m, n_bar = lacey[1.0]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    header, cols = ["time_s", "lacey_index", "mean_particles_per_bin"], [t, m, n_bar]
    for factor, style in ((0.5, ":"), (1.5, "--")):
        cell = factor * lacey_cell
        other = lacey[factor][1]
        ax.plot(t, other, lw=0.6, ls=style, color="0.45", label=f"{cell * 1e3:g} mm bins")
        header.append(f"lacey_index_{cell * 1e3:g}mm")
        cols.append(other)
    ax.plot(t, m, lw=0.9, color="C0", label=f"{lacey_cell * 1e3:g} mm bins")
    ax.axhline(0.8, color="r", lw=0.6, ls="--")
    ax.set(xlabel="t [s]", ylabel="Lacey index M", ylim=(-0.1, 1.3), title=title)
    ax.legend(fontsize=8, loc="lower right")
    _finish(plt, fig, folder / "lacey.png")
    _csv(folder / "lacey.csv", header, cols)


def draw_end_slices(plt, folder: Path, ends: dict, summary: dict, title: str):
    """end_slices.png and .csv: the large species' number fraction near the end walls."""
    name, width = summary["end_slices"]["species"], summary["end_slices"]["width"]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(ends["time"], ends["both_ends"], lw=0.8, label="both end slices")
    ax.plot(ends["time"], ends["overall"], "k--", lw=0.8, label="whole drum")
    ax.axvspan(summary["window"]["from"], summary["window"]["to"], color="0.9", zorder=0, label="averaging window")
    ax.set(xlabel="t [s]", ylabel=f"{name} number fraction", ylim=(0, 1),
           title=f"{title} {name} within {width * 1e3:.3g} mm of the end walls".strip())
    ax.legend()
    _finish(plt, fig, folder / "end_slices.png")
    _csv(folder / "end_slices.csv", ["time_s", "first_end", "second_end", "both_ends", "overall"],
         [ends["time"], ends["first_end"], ends["second_end"], ends["both_ends"], ends["overall"]])


def draw_repose(plt, folder: Path, angle_series, summary: dict, title: str):
    """repose.png and .csv: the dynamic angle of repose over the whole run."""
    t, angle = angle_series
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(t, angle, lw=0.8)
    ax.axvspan(summary["window"]["from"], summary["window"]["to"], color="0.9", zorder=0)
    ax.set(xlabel="t [s]", ylabel="dynamic angle of repose [deg]")
    a = summary["angle_of_repose"]
    if a["frames"]:
        for key, style in (("p10_deg", ":"), ("p90_deg", ":")):
            ax.axhline(a[key], color="0.4", lw=0.6, ls=style)
        ax.set_title(f"{title} bed surface slope: mean {a['mean_deg']:.1f} deg over the window, "
                     f"10-90 % {a['p10_deg']:.1f}-{a['p90_deg']:.1f} deg".strip(), fontsize=10)
    _finish(plt, fig, folder / "repose.png")
    _csv(folder / "repose.csv", ["time_s", "angle_deg"], [t, angle])


def draw_top_views(plt, folder: Path, samples: Samples, snapshot_times, frame, title: str):
    """top_view_tNNN.NNs.png at the samples nearest the times asked for (the last one if
    none is in the run), and top_views.png with all of them (the paper's Figs. 6, 7, 10)."""
    picked = sorted({int(np.argmin(np.abs(samples.time - ts))) for ts in snapshot_times
                     if ts <= samples.time[-1] + 0.5 * max(samples.interval, 1e-12)})
    picked = picked or [samples.n_frames - 1]
    for k in picked:
        fig, ax = plt.subplots(figsize=(7.5, 4.4))
        _top_view(ax, samples, k, frame)
        _finish(plt, fig, folder / f"top_view_t{samples.time[k]:07.2f}s.png")
    fig, axes = plt.subplots(len(picked), 1, figsize=(7.5, 3.4 * len(picked)), squeeze=False)
    for ax, k in zip(axes[:, 0], picked, strict=True):
        _top_view(ax, samples, k, frame)
    fig.suptitle(f"{title} seen from above".strip())
    _finish(plt, fig, folder / "top_views.png", rect=(0, 0, 1, 1 - 0.35 / (3.4 * len(picked))))


def draw_maps(plt, folder: Path, s_edges, h_edges, maps: dict, frame, options: ReportOptions, title: str,
              span: str):
    """maps.png and maps_<species>.csv: the time-averaged top views (Figs. 8, 9, 11, 12)."""
    top = max(m.max() for m in maps.values())
    fig, axes = plt.subplots(len(maps), 1, figsize=(7.5, 2.6 * len(maps) + 0.6), squeeze=False)
    for ax, (name, share) in zip(axes[:, 0], maps.items(), strict=True):
        mesh = ax.pcolormesh(s_edges / frame.length, h_edges * 1e3, share.T, cmap="viridis", vmin=0.0, vmax=top)
        ax.set_title(f"{name}: share of its positions per {options.map_cell * 1e3:g} mm cell")
        ax.set(xlabel="x / L", ylabel="y [mm]")
        fig.colorbar(mesh, ax=ax, label="share")
        ss = 0.5 * (s_edges[1:] + s_edges[:-1])
        hh = 0.5 * (h_edges[1:] + h_edges[:-1])
        S, H = np.meshgrid(ss, hh, indexing="ij")
        _csv(folder / f"maps_{name}.csv", ["x_over_L", "y_m", "share"],
             [S.ravel() / frame.length, H.ravel(), share.ravel()])
    fig.suptitle(f"{title} time-averaged top view" + (f" ({span})" if span else ""))
    _finish(plt, fig, folder / "maps.png", rect=(0, 0, 1, 1 - 0.3 / (2.6 * len(maps) + 0.6)))


def draw_speed_ratios(plt, folder: Path, shares, riding: float | None, title: str):
    """regime.png and regime.csv: the wall layer's share per bin of its speed around the
    axis over the wall's; ``shares`` one row per run (several: their mean and range)."""
    edges = analysis.SPEED_RATIO_EDGES
    shares = np.atleast_2d(np.asarray(shares, float))
    centres, mean = 0.5 * (edges[1:] + edges[:-1]), shares.mean(axis=0)
    several = len(shares) > 1
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.bar(centres, mean, width=np.diff(edges), color="C0", edgecolor="k", lw=0.3,
           label=f"mean of {len(shares)} seeds" if several else None)
    if several:
        ax.errorbar(centres, mean, yerr=[mean - shares.min(axis=0), shares.max(axis=0) - mean],
                    fmt="none", ecolor="k", lw=0.6, label="members' range")
    ax.axvline(analysis.RIDING_RATIO, color="r", lw=0.8, ls="--", label="riding with the wall")
    ax.axvline(0.0, color="k", lw=0.6, ls=":")
    ax.set(xlabel=r"wall layer: $v_\theta / (\Omega\, r)$  (0 still, 1 with the wall)", ylabel="share")
    ax.set_title(f"{title}: riding fraction " + ("—" if riding is None else f"{riding:.2f}"), fontsize=10)
    ax.legend(fontsize=8)
    _finish(plt, fig, folder / "regime.png")
    if several:
        _csv(folder / "regime.csv", ["speed_ratio_low", "speed_ratio_high", "mean_share", "min_share", "max_share"],
             [edges[:-1], edges[1:], mean, shares.min(axis=0), shares.max(axis=0)])
    else:
        _csv(folder / "regime.csv", ["speed_ratio_low", "speed_ratio_high", "share"], [edges[:-1], edges[1:], mean])


def draw_circulation(plt, folder: Path, end_view, frame, title: str):
    """circulation.png and circulation.csv: the end view with the mean velocities, the
    view that shows whether the bed rises with the wall and falls back down its surface."""
    h_edges, v_edges, density, mean_h, mean_v = end_view
    fig, ax = plt.subplots(figsize=(5.6, 5.0))
    mesh = ax.pcolormesh(h_edges * 1e3, v_edges * 1e3, density.T, cmap="Greys")
    hh, vv = 0.5 * (h_edges[1:] + h_edges[:-1]), 0.5 * (v_edges[1:] + v_edges[:-1])
    H, V = np.meshgrid(hh, vv, indexing="ij")
    shown = density > 0.05 * max(density.max(), 1e-30)
    ax.quiver(1e3 * H[shown], 1e3 * V[shown], mean_h[shown], mean_v[shown], color="C3", scale_units="xy",
              angles="xy", scale=abs(frame.angular_velocity) * 4e-3, width=0.004)
    R = 500 * frame.diameter
    t = np.linspace(0, 2 * np.pi, 200)
    ax.plot(R * np.cos(t), R * np.sin(t), "k-", lw=1)
    ax.set(aspect="equal", xlabel="y [mm] (the wall rises at +y)" if frame.rising_side > 0 else "y [mm]",
           ylabel="z [mm]")
    fig.colorbar(mesh, ax=ax, label="particles per cell (mean)", shrink=0.8)
    # scale: the wall speed draws an arrow a quarter of the radius long
    ax.set_title(f"{title} end view: density and mean velocity\n(arrow of R/4: the wall speed)".strip(), fontsize=10)
    _finish(plt, fig, folder / "circulation.png")
    _csv(folder / "circulation.csv", ["y_m", "z_m", "particles_per_cell", "mean_vy", "mean_vz"],
         [H.ravel(), V.ravel(), density.ravel(), mean_h.ravel(), mean_v.ravel()])


def _top_view(ax, samples: Samples, k: int, frame):
    """The bed at frame k seen from above; the highest particles drawn last, as a camera sees them."""
    import matplotlib.pyplot as plt
    from matplotlib.collections import EllipseCollection

    s, h, v = frame.coordinates(samples.position[k])
    ok = np.isfinite(s)
    order = np.flatnonzero(ok)[np.argsort(v[ok])]
    colours = plt.get_cmap("tab10")(samples.species % 10)
    d = 2e3 * samples.radius[order]
    ax.add_collection(EllipseCollection(d, d, 0, units="xy", offsets=np.column_stack([1e3 * s[order], 1e3 * h[order]]),
                                        offset_transform=ax.transData, facecolors=colours[order],
                                        edgecolors="k", linewidths=0.3))
    L, R = 1e3 * frame.length, 500 * frame.diameter
    ax.plot([0, L, L, 0, 0], [-R, -R, R, R, -R], "k-", lw=1)
    ax.set(xlim=(-0.02 * L, 1.02 * L), ylim=(-1.05 * R, 1.05 * R), aspect="equal",
           xlabel="x from the end wall [mm]", ylabel="y [mm]", title=f"t = {samples.time[k]:.2f} s")
    handles = [plt.Line2D([], [], marker="o", ls="", color=plt.get_cmap("tab10")(j % 10), label=nm)
               for j, nm in enumerate(samples.species_names) if np.any(samples.species == j)]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
