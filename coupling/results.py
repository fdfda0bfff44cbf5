"""``bfcdem results``: the paper's drum studies rerun, analysed and written up.

    bfcdem results --np 2                 # run what is missing, then write docs/results.md

Runs (each into its own folder under ``--runs``, default ``bfcdem-results``):

* ``case1`` — drum-case1, 40 s: do N3 and A3 (same size) mix?
* ``case1-axial`` — drum-case1-axial, 40 s: the same mixture started separated along the axis;
* ``case1-rolling-0.02``, ``case1-rolling-0.1`` — case-1 with rolling resistance (not in the paper);
* ``case2`` — drum-case2, 40 s: do N6 segregate to the end walls?
* ``uniform`` — drum-uniform, 1 s: the dynamic angle of repose of the benchmark bed.

A folder that holds a finished run (``run.json``) is used again, so the page can be
redrawn from existing runs in seconds; a folder with an unfinished run is an error
(remove it, or continue it with ``bfcdem run --restart``).  The page goes to
``DOCS/results.md``, its figures to ``DOCS/img/results/``.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

from .output import _atomic

STUDIES = (("case1", "drum-case1"), ("case1-axial", "drum-case1-axial"),
           ("case1-rolling-0.02", "drum-case1-rolling-0.02"), ("case1-rolling-0.1", "drum-case1-rolling-0.1"),
           ("case2", "drum-case2"), ("uniform", "drum-uniform"))
ROLLING = (("case1", 0.0), ("case1-rolling-0.02", 0.02), ("case1-rolling-0.1", 0.1))
# the figures each study puts on the page, in order, with their alt texts
FIGURES = {
    "case1": (("lacey.png", "Lacey index of case-1 over time"),
              ("maps.png", "time-averaged top-view maps of N3 and A3, case-1"),
              ("axial_profiles.png", "axial profiles, case-1"),
              ("top_views.png", "top views of case-1")),
    "case1-rolling-0.1": (("lacey.png", "Lacey index of case-1 with rolling resistance 0.1"),
                          ("top_views.png", "top views of case-1 with rolling resistance 0.1")),
    "case1-axial": (("lacey.png", "Lacey index, case-1 from an axial separation"),),
    "case2": (("top_views.png", "top views of case-2 (the paper's Fig. 10)"),
              ("maps.png", "time-averaged top-view maps of N6 and A3, case-2 (the paper's Figs. 11, 12)"),
              ("end_slices.png", "N6 fraction near the end walls over time"),
              ("axial_profiles.png", "axial profiles, case-2")),
    "uniform": (("repose.png", "angle of repose of the uniform bed over time"),
                ("top_views.png", "top views of the uniform bed")),
}


def run_studies(runs: Path, n_ranks: int, steps: int | None, log=print) -> dict:
    """Run every study that has no finished run in ``runs``; returns {study: folder}."""
    runs.mkdir(parents=True, exist_ok=True)
    folders = {}
    for study, case in STUDIES:
        folder = runs / study
        if (folder / "run.json").exists():
            log(f"bfcdem: results: {study}: using the finished run in {folder}")
        elif folder.exists() and any(folder.iterdir()):
            raise ValueError(f"{folder} holds an unfinished run (no run.json); remove it, or finish it with "
                             f"bfcdem run --restart {folder}/checkpoint.npz --out NEW and point --runs elsewhere")
        else:
            cmd = [sys.executable, "-m", "coupling.cli", "run", case, "--out", str(folder), "--quiet"]
            if n_ranks > 1:
                cmd += ["--np", str(n_ranks)]
            if steps is not None:
                cmd += ["--steps", str(steps)]
            log(f"bfcdem: results: {study}: running {case} on {n_ranks} rank(s) into {folder}")
            t0 = time.perf_counter()
            with open(runs / f"{study}.log", "w") as out:
                code = subprocess.call(cmd, stdout=out, stderr=subprocess.STDOUT)
            if code != 0:
                raise RuntimeError(f"{case} failed (exit code {code}); its output is in {runs / f'{study}.log'}")
            log(f"bfcdem: results: {study}: done in {time.perf_counter() - t0:.0f} s")
        folders[study] = folder
    return folders


def analyse_studies(folders: dict, log=print):
    """Draw every run's analysis anew from its samples (so the page never shows figures of
    an older analysis)."""
    from .case import load_case
    from .cli import draw_analysis
    cases = dict(STUDIES)
    for study, folder in folders.items():
        log(f"bfcdem: results: {study}: analysing {folder}")
        draw_analysis([folder], load_case(cases[study]))


def _load(folder: Path) -> tuple[dict, dict]:
    summary = json.loads((folder / "analysis" / "summary.json").read_text())
    record = json.loads((folder / "run.json").read_text())
    return summary, record


def _f(x, spec: str = ".2f") -> str:
    """A number for the page, or a dash where a shortened run has none."""
    return "—" if x is None else format(x, spec)


def _verdict(ok) -> str:
    return "met" if ok else "**not met**"


def write_page(folders: dict, docs: Path) -> Path:
    """docs/results.md and its figures, from the analysed runs."""
    img = docs / "img" / "results"
    img.mkdir(parents=True, exist_ok=True)
    data = {study: _load(folder) for study, folder in folders.items()}
    for study, shown in FIGURES.items():
        for name, _ in shown:
            src = folders[study] / "analysis" / name
            if src.exists():
                shutil.copyfile(src, img / f"{study}_{name}")

    def figures(study) -> list[str]:
        """The study's figures on the page, each followed by a blank line."""
        return [line for name, alt in FIGURES[study] for line in (f"![{alt}](img/results/{study}_{name})", "")]

    c1, r1 = data["case1"]
    ca, ra = data["case1-axial"]
    c2, r2 = data["case2"]
    cu, ru = data["uniform"]
    la = c1["lacey"]
    noise = max(c1["maps"]["difference_between_half_windows"].values(), default=0.0)
    reached = la["first_time_at_0.8"]
    stays = la["min_from_20s"]
    c1_ok = reached is not None and reached <= 20.0 and stays is not None and stays >= 0.8
    e2 = c2["end_slices"]
    c2_ok = e2["ratio"] is not None and e2["ratio"] >= 1.5
    a3 = c2["cross_section"]["A3"]["middle"]
    n6 = c2["cross_section"]["N6"]["middle"]
    n6_end = c2["cross_section"]["N6"].get("ends")
    full = all(abs(rec["simulated_s"] - (1.0 if study == "uniform" else 40.0)) < 1e-6
               for study, (_, rec) in data.items())
    lines = [
        "# Results: the paper's drum studies",
        "",
        "Regenerate this page (runs what is missing, then redraws; about 35 minutes on a 2-core machine):",
        "",
        "    bfcdem results --np 2",
        "",
        "It runs the built-in cases `drum-case1`, `drum-case1-axial`, `drum-case2` and `drum-uniform`",
        "into `bfcdem-results/`, analyses each from its position samples (`bfcdem analyse RUN` draws",
        "one run's figures again) and writes this page and `docs/img/results/`.  Every number below",
        "comes from those runs' `analysis/summary.json`; the CSV behind each figure is in the same",
        "folder.  Coordinates are the paper's: x along the axis (x/L from one end wall), y across,",
        "z up; the drum turns +0.93 rev/s about +x, so its wall rises on the +y side.",
        "",
    ]
    if not full:
        lines += ["**These runs are shortened** (`--steps`): the numbers below are not the study's.", ""]
    lines += [
        "## Run times",
        "",
        "| run | particles | simulated | ranks | wall clock | particle-steps/s |",
        "|---|---|---|---|---|---|",
    ]
    for study, (_, rec) in data.items():
        lines.append(f"| {study} | {rec['particles']} | {rec['simulated_s']:g} s ({rec['steps']} steps of "
                     f"{rec['dt']:g} s) | {rec['ranks']} | {rec['wall_clock_s'] / 60:.1f} min | "
                     f"{rec['particle_steps_per_s']:.3g} |")
    lines += [
        "",
        f"Target: under 10 minutes for each 40 s case on 2 ranks of a 2-core machine — "
        f"{_verdict(max(r1['wall_clock_s'], r2['wall_clock_s']) < 600 and r1['ranks'] == 2 and r2['ranks'] == 2)} "
        f"(case-1 {r1['wall_clock_s'] / 60:.1f} min, case-2 {r2['wall_clock_s'] / 60:.1f} min; wall clock of the time "
        "loop, with the sampling and the VTU output; start-up and the analysis add about 20 s).",
        "",
        "## What is measured, and how",
        "",
        f"- **Maps** (the paper's Figs. 8, 9, 11, 12): every sample (each {c1['samples']['interval'] * 1e3:g} ms, "
        "the paper's 1,000 steps) in the averaging window, projected on the x–y plane, counted in "
        f"{c1['cells']['map'] * 1e3:g} mm × {c1['cells']['map'] * 1e3:g} mm cells and normalised per species "
        "(each map sums to 1).  Two maps are compared by their total-variation distance ½Σ|a − b| (0 alike, "
        "1 disjoint); the same species' maps of the two halves of the window give the sampling noise.",
        f"- **Lacey index** M = (σ₀² − σ²)/(σ₀² − σᵣ²) of the number fraction of the first species over cubic bins "
        f"of {c1['cells']['lacey'] * 1e3:g} mm (about three small diameters; σ² weighted by the bins' counts, "
        "σᵣ² = σ₀²/n̄ with n̄ the mean count of the occupied bins): 0 separated, about 1 random.",
        "- **End slices**: the number fraction of the large species among the particles whose centres are "
        "within 1.5 of its diameters of an end wall, pooled over the window, against its fraction in the drum.",
        "- **Dynamic angle of repose**: away from the end walls (three diameters), the cross-section is cut into "
        "columns two diameters wide; a column's surface is the top of its highest particle; a straight line is "
        "fitted to the middle 60 % of the surface; its slope against the horizontal, averaged over the window.",
        "",
        "## case-1: same size, different density (150 N3 + 150 A3)",
        "",
        "Paper: started from a fully separated state, the two kinds mix gradually and are nearly uniform "
        "after about 20 s; the averaged maps of N3 and A3 show no marked difference and are nearly uniform "
        "along the axis.",
        "",
        f"Start: separated across the drum (N3 at −y, A3 at +y, along the whole length: why, in "
        f"`coupling/cases/drum-case1.toml`).  Averaged over t = {c1['window']['from']:.3g}–{c1['window']['to']:.3g} s.",
        "",
        "| | measured | target | |",
        "|---|---|---|---|",
        f"| Lacey index at the start | {la['first']:.2f} | near 0 | |",
        f"| first time M ≥ 0.8 | " + (f"{reached:.2f} s" if reached is not None else "never") + " | ≤ 20 s | "
        + _verdict(reached is not None and reached <= 20.0) + " |",
        f"| lowest M from t = 20 s on | " + (f"{stays:.2f}" if stays is not None else "—") + " | ≥ 0.8 | "
        + _verdict(stays is not None and stays >= 0.8) + " |",
        f"| mean M over the window | {la['window_mean']:.2f} | | |",
        f"| N3–A3 map distance | {c1['maps']['difference_between_species']:.3f} | (noise: N3 "
        f"{c1['maps']['difference_between_half_windows'].get('N3', float('nan')):.3f}, A3 "
        f"{c1['maps']['difference_between_half_windows'].get('A3', float('nan')):.3f}) | |",
        f"| N3 number fraction over the axial slices | {c1['axial']['N3']['fraction_min']:.2f}–"
        f"{c1['axial']['N3']['fraction_max']:.2f} | 0.5 everywhere if uniform | |",
        f"| mean distance from the axis, middle third: N3 / A3 | "
        f"{c1['cross_section']['N3']['middle']['distance_from_axis'] * 1e3:.1f} / "
        f"{c1['cross_section']['A3']['middle']['distance_from_axis'] * 1e3:.1f} mm | | |",
        f"| mean y toward the rising wall, middle third: N3 / A3 | "
        f"{c1['cross_section']['N3']['middle']['toward_rising_wall'] * 1e3:.1f} / "
        f"{c1['cross_section']['A3']['middle']['toward_rising_wall'] * 1e3:.1f} mm | | |",
        "",
        f"case-1 as the issue states it (M ≥ 0.8 by 20 s and staying there): {_verdict(c1_ok)}.",
        "",
        "What the run shows instead: the circulation mixes the two halves quickly (M "
        + (f"passes 0.8 at {reached:.2f} s" if reached is not None else "never reaches 0.8")
        + f" and peaks at {la['max']:.2f} at {la['time_of_max']:.1f} s), and then the mixture slowly separates "
        "by density: the heavy A3 drifts up the rising wall "
        f"(mean y {c1['cross_section']['A3']['middle']['toward_rising_wall'] * 1e3:.1f} mm against "
        f"{c1['cross_section']['N3']['middle']['toward_rising_wall'] * 1e3:.1f} mm for N3), as A3 does in case-2, "
        f"and M settles near {la['window_mean']:.2f}.  The bin size does not change this (window means "
        + ", ".join(f"{v:.2f} for {k}" for k, v in la["window_mean_by_bin"].items()) + ").  "
        "The bed is one to two particles deep (the centres sit "
        f"{c1['cross_section']['N3']['middle']['distance_from_axis'] * 1e3:.1f}–"
        f"{c1['cross_section']['A3']['middle']['distance_from_axis'] * 1e3:.1f} mm from the axis; a particle on the "
        "wall is at 23.35 mm): a thin layer that rides a little way up the rising wall, with no resistance to "
        "rolling in the contact model (the paper states none), not the lifted bed falling back at its angle of "
        "repose that the paper's experiment describes (whether rolling resistance changes that: below).  "
        "The paper's \"no marked difference\" is a visual judgement of its Figs. 8 and 9; here the N3 and A3 "
        f"maps differ by {c1['maps']['difference_between_species']:.2f}, " + (
            f"{c1['maps']['difference_between_species'] / noise:.1f}× the larger of the two species' half-window "
            "differences." if noise else "(too few samples for a half-window comparison)."),
        "",
        *figures("case1"),
        "### The same mixture with rolling resistance",
        "",
        "The paper's contact model has no resistance to rolling, nor has bfcdem's by default.  Real nylon and "
        "alumina beads on acrylic do resist rolling; `drum-case1-rolling-0.02` and `-0.1` add a constant "
        "rolling torque μ_r R* F_n (README, *The physics*) and are otherwise case-1:",
        "",
        "| μ_r | mean M, 20–40 s | lowest M from 20 s | first M ≥ 0.8 | M ≥ 0.8 from 20 s on | mean y toward the rising wall, A3 / N3 | angle of repose, 10–90 % |",
        "|---|---|---|---|---|---|---|",
    ]
    for study, mu_r in ROLLING:
        c, _ = data[study]
        lr = c["lacey"]
        first_08 = lr["first_time_at_0.8"]
        cs = c["cross_section"]
        ang = c["angle_of_repose"]
        lines.append(
            f"| {mu_r:g} | {_f(lr['window_mean'])} | {_f(lr['min_from_20s'])} | "
            + (f"{first_08:.2f} s" if first_08 is not None else "never") + " | "
            + _verdict(lr["min_from_20s"] is not None and lr["min_from_20s"] >= 0.8) + " | "
            f"{cs['A3']['middle']['toward_rising_wall'] * 1e3:.1f} / {cs['N3']['middle']['toward_rising_wall'] * 1e3:.1f} mm | "
            f"{_f(ang['p10_deg'], '.1f')}–{_f(ang['p90_deg'], '.1f')}° |")
    lines += [
        "",
        "Rolling resistance does not make the mixture stay mixed in these runs.  Note also how much one run "
        "tells: two runs that differ only by round-off part after a few seconds (the flow is chaotic), and the "
        "20–40 s means of the index of two such case-1 runs differed by about 0.1; differences between the rows "
        "of this table of that size are chance.  A firmer answer needs several runs per row (different fill "
        "seeds) and a longer averaging window.",
        "",
        *figures("case1-rolling-0.1"),
        "### The same mixture started separated along the axis",
        "",
        f"`drum-case1-axial` (N3 in x < 0, A3 in x > 0): M = {ca['lacey']['first']:.2f} at the start and "
        f"{ca['lacey']['window_mean']:.2f} on average over t = {ca['window']['from']:.3g}–{ca['window']['to']:.3g} s; "
        "first M ≥ 0.8: " + (f"{ca['lacey']['first_time_at_0.8']:.2f} s" if ca['lacey']['first_time_at_0.8'] is not None
                            else "never") + ".  The bed is one to two particles deep and hardly disperses along "
        "the axis, so a separation along the axis outlives the run.",
        "",
        *figures("case1-axial"),
        "## case-2: different size and density (50 N6 + 250 A3)",
        "",
        "Paper: segregation starts right after the rotation begins and persists; A3 gathers in about one "
        "layer rising along the wall, N6 behind it and near both end walls; toward the axial middle the N6 "
        "distribution shifts to −y.",
        "",
        f"Start: random, at rest.  Averaged over t = {c2['window']['from']:.3g}–{c2['window']['to']:.3g} s.",
        "",
        "| | measured | target | |",
        "|---|---|---|---|",
        f"| N6 fraction in the end slices ({e2['width'] * 1e3:.3g} mm) | {e2['fraction_in_end_slices']:.3f} "
        f"(first end {e2['first_end']:.3f}, second {e2['second_end']:.3f}) | | |",
        f"| N6 fraction in the drum | {e2['overall_fraction']:.3f} | | |",
        f"| ratio | {e2['ratio']:.2f} | ≥ 1.5 | {_verdict(c2_ok)} |",
        f"| mean distance from the axis, middle third: A3 / N6 | {a3['distance_from_axis'] * 1e3:.1f} / "
        f"{n6['distance_from_axis'] * 1e3:.1f} mm | A3 nearer the wall | "
        f"{_verdict(a3['distance_from_axis'] > n6['distance_from_axis'])} |",
        f"| mean y toward the rising wall, middle third: A3 / N6 | {a3['toward_rising_wall'] * 1e3:.1f} / "
        f"{n6['toward_rising_wall'] * 1e3:.1f} mm | A3 up the rising wall | "
        f"{_verdict(a3['toward_rising_wall'] > n6['toward_rising_wall'])} |",
    ]
    if n6_end is not None:
        lines.append(f"| mean y of N6: end slices / middle third | {n6_end['toward_rising_wall'] * 1e3:.1f} / "
                     f"{n6['toward_rising_wall'] * 1e3:.1f} mm | shifts to −y toward the middle | "
                     f"{_verdict(n6['toward_rising_wall'] < n6_end['toward_rising_wall'])} |")
    lines += [
        f"| Lacey index of N6 at the start / over the window | {c2['lacey']['first']:.2f} / "
        f"{c2['lacey']['window_mean']:.2f} | | |",
        "",
        *figures("case2"),
        "## The dynamic angle of repose of the uniform bed",
        "",
        f"`drum-uniform` (10,000 nylon spheres of 1 mm, k_n = 5e4 N/m, Δt = 5e-7 s, 0.93 rev/s), over "
        f"t = {cu['window']['from']:.3g}–{cu['window']['to']:.3g} s ({cu['window']['frames']} samples): "
        f"**{cu['angle_of_repose']['mean_deg']:.1f}° ± {cu['angle_of_repose']['std_deg']:.1f}°** "
        "(mean ± standard deviation of the samples), the window starting after the start-up, in which the "
        "resting bed tilts with the wall past its angle of repose and one large avalanche flattens it.  In the "
        f"window the angle moves between {cu['angle_of_repose']['p10_deg']:.1f}° and "
        f"{cu['angle_of_repose']['p90_deg']:.1f}° (10th and 90th percentiles) as avalanches run down the surface.  "
        "For comparison, the mixtures' thin beds: case-1 "
        f"{c1['angle_of_repose']['mean_deg']:.1f}°, case-2 {c2['angle_of_repose']['mean_deg']:.1f}° (their beds are "
        "one or two particles deep, so this is more the slope of the wall they ride on than a bed surface).",
        "",
        *figures("uniform"),
        "## Machine",
        "",
        f"{r1['cpus']} CPUs ({r1['machine']}); runs finished {r1['finished']} (case-1) to {ru['finished']} (uniform).",
        "",
    ]
    page = docs / "results.md"
    _atomic(page, lambda p: p.write_text("\n".join(lines)))
    return page


def main(args) -> int:
    runs, docs = Path(args.runs), Path(args.docs)
    if args.np < 1:
        print(f"bfcdem: error: --np = {args.np} is invalid; allowed: an integer >= 1", file=sys.stderr)
        return 2
    if args.steps is not None and args.steps <= 0:
        print(f"bfcdem: error: --steps = {args.steps} is invalid; allowed: an integer > 0", file=sys.stderr)
        return 2
    try:
        folders = run_studies(runs, args.np, args.steps)
        analyse_studies(folders)
        page = write_page(folders, docs)
    except (ValueError, RuntimeError, FileNotFoundError) as exc:
        print(f"bfcdem: error: {exc}", file=sys.stderr)
        return 2
    print(f"bfcdem: results: wrote {page} and {docs / 'img' / 'results'}")
    return 0
