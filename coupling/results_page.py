"""docs/results.md from the pooled summaries of ``bfcdem results`` (:mod:`coupling.results`).

Every number on the page is read from an ensemble's ``ensemble/summary.json``; each is
given as the mean over the seeds with its 95 % interval in brackets.  Each section is
one function; the page is their lines joined.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

from . import calibration
from .output import _atomic


def _ci(x, spec: str = ".2f", scale: float = 1.0, fraction: bool = False) -> str:
    """mean [low, high] of a pooled number; the mean alone for one member; a dash for none.
    A ``fraction``'s interval is shown within [0, 1]."""
    if not isinstance(x, dict) or x.get("mean") is None:
        return "—"
    if x.get("low") is None:
        return format(x["mean"] * scale, spec)
    low, high = x["low"], x["high"]
    if fraction:
        low, high = max(low, 0.0), min(high, 1.0)
    return f"{x['mean'] * scale:{spec}} [{low * scale:{spec}}, {high * scale:{spec}}]"


def _yes(ok) -> str:
    return "—" if ok is None else ("yes" if ok else "no")


def _get(pooled: dict, *path):
    for key in path:
        if not isinstance(pooled, dict) or key not in pooled:
            return None
        pooled = pooled[key]
    return pooled


def _mean(pooled, *path):
    x = _get(pooled, *path)
    return x.get("mean") if isinstance(x, dict) else None


def _low(pooled, *path):
    x = _get(pooled, *path)
    return x.get("low") if isinstance(x, dict) else None


def _verdict(ok) -> str:
    return "—" if ok is None else ("met" if ok else "**not met**")


def _figure(folder: Path, name: str, img: Path, study: str, alt: str) -> list[str]:
    """A figure of a study copied beside the page, and its line (none if it was not drawn)."""
    src = folder / name
    if not src.exists():
        return []
    as_name = f"{study.replace('/', '_')}_{name}"
    img.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, img / as_name)
    return [f"![{alt}](img/results/{as_name})", ""]


def write_page(pooled: dict, folders: dict, studies, runs: Path, docs: Path, shortened: bool) -> Path:
    """docs/results.md and its figures."""
    img = docs / "img" / "results"
    img.mkdir(parents=True, exist_ok=True)
    lines = _header(shortened) + _timing(runs, folders) + _methods()
    for section in (_conclusion, _screen, _case1, _case2, _walls, _axial_and_uniform):
        lines += section(pooled, folders, img)
    page = docs / "results.md"
    _atomic(page, lambda p: p.write_text("\n".join(lines) + "\n"))
    return page


def _header(shortened: bool) -> list[str]:
    lines = [
        "# Results: the paper's drum studies, as ensembles over fill seeds",
        "",
        "Regenerate this page (runs what is missing, then redraws):",
        "",
        "    bfcdem results                 # everything",
        "    bfcdem results --screen-only   # the calibration screen alone",
        "",
        "The runs go into `bfcdem-results/`, one ensemble folder per study (`bfcdem analyse FOLDER` draws one",
        "again).  The drum's flows are chaotic — two runs that differ by round-off part within seconds — so every",
        "number below is the mean over the members (different fill seeds) with its **95 % interval** in",
        "brackets (Student's t over the members).  Coordinates are the paper's: x along the axis, y across, z up;",
        "the drum turns +0.93 rev/s about +x, so its wall rises on the +y side.",
        "",
    ]
    if shortened:
        lines += ["**These runs are shortened** (`--steps`): the numbers below are not the study's.", ""]
    return lines


def _timing(runs: Path, folders: dict) -> list[str]:
    """Run time of the members, and the wall clock from the first member's start to the
    last one's end (the members run two at a time, so the span is about half the sum)."""
    import datetime as dt
    members = [m for f in folders.values() for m in sorted(Path(f).glob("seed-*/run.json"))]
    records = [json.loads(m.read_text()) for m in members]
    if not records:
        return []
    compute = sum(r["wall_clock_s"] for r in records)
    ends = [dt.datetime.strptime(r["finished"], "%Y-%m-%d %H:%M:%S") for r in records]
    starts = [e - dt.timedelta(seconds=r["wall_clock_s"]) for e, r in zip(ends, records, strict=True)]
    span = (max(ends) - min(starts)).total_seconds()
    by_length = {}
    for r in records:
        by_length.setdefault(round(r["simulated_s"], 6), []).append(r["wall_clock_s"])
    return [
        "## How long it took",
        "",
        f"{len(records)} member runs: {compute / 60:.0f} minutes of run time in all, {span / 60:.0f} minutes of wall "
        f"clock from the first start to the last end on {records[0]['cpus']} CPUs ({records[0]['machine']}), two "
        "members at a time; the analysis and this page take a few minutes more.",
        "",
        "| simulated | members | run time each (min–max) |",
        "|---|---|---|",
        *[f"| {t:g} s | {len(w)} | {min(w) / 60:.1f}–{max(w) / 60:.1f} min |" for t, w in sorted(by_length.items())],
        "",
    ]


def _methods() -> list[str]:
    return [
        "## The regime diagnostics",
        "",
        "- **Wall layer**: the particles whose centres lie within 0.6 of their diameters of the side wall.  Their "
        "speed around the axis over that of solid-body rotation, v_θ/(Ω r) (r the centre's distance from the "
        "axis): 1 moving with the wall, 0 still while the wall slides under them.  **Riding fraction**: the share "
        f"with v_θ/(Ω r) ≥ {0.8:g}.",
        "- **Carry angle**: the angle from the bottom, toward the rising wall, below which 95 % of the riding "
        "wall-layer particles are: how far the wall carries the bed before it leaves it.",
        "- **Bed angle**: the angle of the bed's centroid from the bottom.  A single sphere on the wall of this "
        "drum (Ω²R/g = 0.087) can be held by Coulomb friction up to sin θ = μ_w (cos θ + Ω²R/g), 23.7° for the "
        "paper's μ_w = 0.4; a sheet of spheres along the wall, pressed together along its length, also presses "
        "on the curved wall and is held higher (a capstan), so a high bed angle alone does not mean a riding bed.",
        "- **Rotation ratio**: the bed's angular momentum about the axis over that of the same particles turning "
        "with the drum (1 solid-body, 0 still; a circulating bed, up with the wall and down its surface, between).",
        "- **Mobile fraction**: the share of particles that move more than one diameter in a second.",
        f"- **Circulating** (the paper's experiment: the bed rises along the wall and falls back from near the top "
        f"at its dynamic angle of repose): the mean riding fraction ≥ {calibration.CIRCULATING_RIDING_FRACTION:g}.",
        "- **Lacey index** M over cubic bins of 10 mm (0 separated, about 1 random); **map noise ratio**: the "
        "total-variation distance between the two species' time-averaged top-view maps over the mean distance "
        "between the same species' maps of the two halves of the window (the sampling noise).",
        "",
    ]


def _conclusion(pooled: dict, folders: dict, img: Path) -> list[str]:
    """What the screen says about the regime, read from its rows."""
    rows = [(calibration.point_of(name.split("/", 1)[1]), s) for name, s in pooled.items()
            if name.startswith("screen/")]
    rows = [(p, s) for p, s in rows if _mean(s, "regime", "rotation_ratio") is not None]
    if not rows:
        return []
    circulating = [p for p, s in rows if calibration.circulates(s)]
    best, best_s = max(rows, key=lambda r: _mean(r[1], "regime", "rotation_ratio"))
    paper = [s for p, s in rows if p.paper_values_only]

    def most(key_path):
        values = [v for v in (_mean(s, *key_path) for s in paper) if v is not None]
        return f"{max(values):.3f}" if values else "—"

    lines = ["## In short", ""]
    if circulating:
        lines.append(f"{len(circulating)} of the {len(rows)} screened sets circulate: "
                     + ", ".join(p.name for p in circulating) + ".")
    else:
        lines.append(
            f"**No screened set reaches the circulating regime** of the paper's experiment ({len(rows)} sets, "
            f"{calibration.SCREEN_SEEDS} seeds each).  At the paper's wall friction 0.4, whatever k_t and rolling "
            "resistance, the wall slides under a bed that hardly moves (riding fraction at most "
            f"{most(('regime', 'wall_layer', 'riding_fraction'))}, rotation ratio at most "
            f"{most(('regime', 'rotation_ratio'))}).  More grip lifts the bed as a sheet "
            "along the rising wall, but the sheet still slides: the strongest, "
            f"`{best.name}`, gives a riding fraction of "
            f"{_ci(_get(best_s, 'regime', 'wall_layer', 'riding_fraction'), '.3f', fraction=True)} "
            f"and a rotation ratio of {_ci(_get(best_s, 'regime', 'rotation_ratio'), '.3f')} (1 would be turning with "
            "the drum).  The sweep's table below is therefore the result; `drum-case1-high-grip` and "
            "`drum-case2-high-grip` carry that strongest set to 40 s, as the nearest approach, not as a calibration "
            "that reproduces the paper's regime.")
    return lines + [""]


def _screen(pooled: dict, folders: dict, img: Path) -> list[str]:
    rows = [(calibration.point_of(name.split("/", 1)[1]), summary) for name, summary in pooled.items()
            if name.startswith("screen/")]
    if not rows:
        return []
    lines = [
        "## The calibration screen",
        "",
        "The paper fixes k_n = 5.0e4 N/m, μ = 0.4 between particles **and between particles and walls**, e, Δt and "
        "the geometry.  It leaves open the tangential stiffness k_t and any resistance to rolling.  Its k_n "
        "stands for a rubber-like material with E = 1.5 MPa and ν = 0.46, which gives k_t from ν: Mindlin's "
        "2(1−ν)/(2−ν) k_n = 0.70 k_n, or k_n/(2(1+ν)) = 0.34 k_n, rather than bfcdem's default 2/7 k_n.  "
        "Each point: case-1 for "
        f"{calibration.SCREEN_SECONDS:g} s, {calibration.SCREEN_SEEDS} seeds, averaged from "
        f"{calibration.SCREEN_AVERAGE_FROM:g} s.  The first rows change only what the paper leaves open; the last "
        "rows also raise the wall friction, a departure from the paper's stated 0.4.",
        "",
        "| k_t / k_n | μ_wall | μ_r | paper's values only | riding fraction | rotation ratio | bed angle [°] | "
        "carry angle [°] | mobile fraction | Lacey M | circulates |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for point, s in rows:
        lines.append(
            f"| {calibration.KT_RATIOS[point.kt]:.2f} ({point.kt}) | {point.wall_friction:g} | {point.rolling:g} | "
            f"{'yes' if point.paper_values_only else 'no'} | "
            f"{_ci(_get(s, 'regime', 'wall_layer', 'riding_fraction'), fraction=True)} | "
            f"{_ci(_get(s, 'regime', 'rotation_ratio'))} | {_ci(_get(s, 'regime', 'bed_angle_deg'), '.1f')} | "
            f"{_ci(_get(s, 'regime', 'carry_angle_deg'), '.0f')} | "
            f"{_ci(_get(s, 'regime', 'mobile_fraction'), fraction=True)} | "
            f"{_ci(_get(s, 'lacey', 'window_mean'))} | {_yes(calibration.circulates(s))} |")
    lines += [""]
    first = next(name for name in pooled if name.startswith("screen/"))
    return lines + _figure(folders[first] / "ensemble", "circulation.png", img, "screen-paper",
                           "end view of the paper-literal point of the screen")


def _regime_rows(pooled: dict, names: list[str]) -> list[str]:
    lines = ["| study | riding fraction | rotation ratio | bed angle [°] | carry angle [°] | mobile fraction | "
             "circulates |", "|---|---|---|---|---|---|---|"]
    for name in names:
        s = pooled.get(name)
        if s is None:
            continue
        lines.append(f"| {name} | {_ci(_get(s, 'regime', 'wall_layer', 'riding_fraction'), fraction=True)} | "
                     f"{_ci(_get(s, 'regime', 'rotation_ratio'))} | {_ci(_get(s, 'regime', 'bed_angle_deg'), '.1f')} | "
                     f"{_ci(_get(s, 'regime', 'carry_angle_deg'), '.0f')} | "
                     f"{_ci(_get(s, 'regime', 'mobile_fraction'), fraction=True)} | "
                     f"{_yes(calibration.circulates(s))} |")
    return lines + [""]


def _case1_row(name: str, s: dict) -> str:
    mean, low = _mean(s, "lacey", "window_mean"), _low(s, "lacey", "window_mean")
    smooth = _get(s, "lacey_of_mean") or {}
    stays = smooth.get("lowest_1s_mean")
    band = smooth.get("lowest_1s_low95")
    ratio = _mean(s, "maps", "noise_ratio")
    return (f"| {name} | {_ci(_get(s, 'lacey', 'window_mean'))} | "
            f"{_verdict(mean is not None and mean >= 0.8 and low is not None and low >= 0.75)} | "
            f"{'—' if stays is None else f'{stays:.2f}'} / {'—' if band is None else f'{band:.2f}'} | "
            f"{_verdict(stays is not None and stays >= 0.8 and band is not None and band >= 0.75)} | "
            f"{_ci(_get(s, 'maps', 'noise_ratio'))} | {_verdict(ratio is not None and ratio <= 2.0)} | "
            f"{_ci(_get(s, 'cross_section', 'A3', 'middle', 'toward_rising_wall'), '.1f', 1e3)} / "
            f"{_ci(_get(s, 'cross_section', 'N3', 'middle', 'toward_rising_wall'), '.1f', 1e3)} |")


def _case_section(pooled: dict, folders: dict, img: Path, studies, heading: str, paper: str, table: list[str],
                  row, shown) -> list[str]:
    """The section of a case: its heading, what the paper found, the regime rows, the
    table of its targets (``table``: the lines above the rows; ``row(study, summary)``)
    and the figures ``shown`` of each study (none of the ``studies`` run: no section)."""
    names = [n for n in studies if n in pooled]
    if not names:
        return []
    lines = [heading, "", paper, "", *_regime_rows(pooled, names), *table, *[row(n, pooled[n]) for n in names], ""]
    return lines + _figures(folders, img, names, shown)


def _case1(pooled: dict, folders: dict, img: Path) -> list[str]:
    return _case_section(
        pooled, folders, img, ("case1-high-grip", "case1", "case1-grid-walls"),
        "## case-1: same size, different density (150 N3 + 150 A3)",
        "Paper: started from a fully separated state, the two kinds mix gradually and are nearly uniform after "
        "about 20 s; the averaged maps of N3 and A3 show no marked difference.  Start: separated across the drum "
        "(N3 at −y, A3 at +y).  Averaged over t = 20–40 s.",
        ["Targets: the ensemble-mean Lacey index ≥ 0.8 from 20 s on with the lower end of its interval ≥ 0.75 "
         "(over the window, and as the lowest one-second mean of the members' mean curve / of the lower end of "
         "its band); the N3–A3 map distance at most twice the sampling noise.",
         "",
         "| study | Lacey M, 20–40 s | mean ≥ 0.8, low ≥ 0.75 | lowest 1 s mean / its low end | stays | "
         "map noise ratio | ≤ 2 | mean y of A3 / N3, middle third [mm] |",
         "|---|---|---|---|---|---|---|---|"],
        _case1_row,
        (("ensemble", "lacey.png", "Lacey index of {} over the seeds"),
         ("ensemble", "circulation.png", "end view of {}"),
         ("ensemble", "regime.png", "wall-layer speeds of {}"),
         ("ensemble", "maps.png", "time-averaged maps of {} (the paper's Figs. 8, 9)"),
         ("seed-1/analysis", "top_views.png", "top views of {}, seed 1 (the paper's Figs. 6, 7)")))


def _figures(folders: dict, img: Path, names: list[str], shown) -> list[str]:
    """Each study's heading and figures: (subfolder, file, alt text with {} for the study)."""
    lines = []
    for name in names:
        lines += [f"### {name}", ""]
        for sub, file, alt in shown:
            lines += _figure(folders[name] / sub, file, img, name, alt.format(name))
    return lines


def _case2_row(name: str, s: dict) -> str:
    ratio, low = _mean(s, "end_slices", "ratio"), _low(s, "end_slices", "ratio")
    a3 = _mean(s, "cross_section", "A3", "middle", "toward_rising_wall")
    n6 = _mean(s, "cross_section", "N6", "middle", "toward_rising_wall")
    n6_end = _mean(s, "cross_section", "N6", "ends", "toward_rising_wall")
    return (f"| {name} | {_ci(_get(s, 'end_slices', 'ratio'))} | "
            f"{_verdict(ratio is not None and ratio >= 1.5 and low is not None and low >= 1.5)} | "
            f"{_ci(_get(s, 'cross_section', 'A3', 'middle', 'toward_rising_wall'), '.1f', 1e3)} / "
            f"{_ci(_get(s, 'cross_section', 'N6', 'middle', 'toward_rising_wall'), '.1f', 1e3)} | "
            f"{_verdict(None if a3 is None or n6 is None else a3 > n6)} | "
            f"{_ci(_get(s, 'cross_section', 'N6', 'ends', 'toward_rising_wall'), '.1f', 1e3)} | "
            f"{_verdict(None if n6 is None or n6_end is None else n6 < n6_end)} |")


def _case2(pooled: dict, folders: dict, img: Path) -> list[str]:
    return _case_section(
        pooled, folders, img, ("case2-high-grip", "case2"),
        "## case-2: different size and density (50 N6 + 250 A3)",
        "Paper: segregation starts right after the rotation begins and persists; A3 gathers in about one layer "
        "rising along the wall, N6 behind it and near both end walls; toward the axial middle the N6 distribution "
        "shifts to −y.  Start: random, at rest.  Averaged over t = 20–40 s.",
        ["| study | N6 in the end slices over overall | ≥ 1.5, low ≥ 1.5 | mean y of A3 / N6, middle [mm] | "
         "A3 up the rising wall | mean y of N6 in the end slices [mm] | N6 toward −y in the middle |",
         "|---|---|---|---|---|---|---|"],
        _case2_row,
        (("seed-1/analysis", "top_views.png", "top views of {}, seed 1 (the paper's Fig. 10)"),
         ("ensemble", "maps.png", "maps of {} (the paper's Figs. 11, 12)"),
         ("ensemble", "circulation.png", "end view of {}"),
         ("seed-1/analysis", "end_slices.png", "N6 near the end walls, {}")))


def _walls(pooled: dict, folders: dict, img: Path) -> list[str]:
    if "case1-grid-walls" not in pooled or "case1" not in pooled:
        return []
    return [
        "## The paper's walls: the drum grid's faces against the analytic cylinder",
        "",
        "`[drum] walls = \"grid\"` takes the drum's walls from the wall faces of the BFC drum grid (24 flat "
        "facets around, 24 along, and the end faces; static, with the wall's surface velocity), the paper's "
        "method; the analytic drum is an exact cylinder.  Both at the paper's values (case-1):",
        "",
        *_regime_rows(pooled, ["case1", "case1-grid-walls"]),
        "| study | Lacey M, 20–40 s | bed angle [°] |",
        "|---|---|---|",
        *[f"| {n} | {_ci(_get(pooled[n], 'lacey', 'window_mean'))} | "
          f"{_ci(_get(pooled[n], 'regime', 'bed_angle_deg'), '.1f')} |" for n in ("case1", "case1-grid-walls")],
        "",
        *_figure(folders["case1-grid-walls"] / "ensemble", "circulation.png", img, "case1-grid-walls-walls",
                 "end view against the grid walls"),
    ]


def _axial_and_uniform(pooled: dict, folders: dict, img: Path) -> list[str]:
    lines = []
    if "case1-axial" in pooled:
        s = pooled["case1-axial"]
        lines += ["## case-1 started separated along the axis (one run)", "",
                  f"`drum-case1-axial` (N3 in x < 0, A3 in x > 0): M = {_ci(_get(s, 'lacey', 'first'))} at the start "
                  f"and {_ci(_get(s, 'lacey', 'window_mean'))} over 20–40 s: the thin bed hardly disperses along "
                  "the axis.", ""]
    if "uniform" in pooled:
        s = pooled["uniform"]
        bound = calibration.block_angle(0.4, 0.0870155)
        lines += ["## The uniform bed (10,000 spheres of 1 mm, one run)", "",
                  f"Dynamic angle of repose {_ci(_get(s, 'angle_of_repose', 'mean_deg'), '.1f')}° "
                  f"(10–90 %: {_ci(_get(s, 'angle_of_repose', 'p10_deg'), '.1f')}–"
                  f"{_ci(_get(s, 'angle_of_repose', 'p90_deg'), '.1f')}°) over the window after the start-up "
                  "avalanche.  A bed deeper than the mixtures' one-layer beds, at the paper's wall friction 0.4:",
                  "", *_regime_rows(pooled, ["uniform"]),
                  f"The deep bed, too, slides on the wall: its centroid sits at "
                  f"{_ci(_get(s, 'regime', 'bed_angle_deg'), '.1f')}°, against {bound:.1f}°, the highest angle at "
                  "which a wall of friction 0.4 in this drum holds a block (sin θ = μ_w (cos θ + Ω²R/g), "
                  "`calibration.block_angle`): the wall friction, not the contact law, sets where the bed stops.", ""]
        lines += _figure(folders["uniform"] / "ensemble", "circulation.png", img, "uniform",
                         "end view of the uniform bed")
    return lines
