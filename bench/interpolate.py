"""Benchmark: locate and interpolate the fluid at 100,000 particles in the drum grid.

    python bench/interpolate.py [--particles 100000] [--steps 50]

The paper's drum (D = 50 mm, L = 90 mm, 4 axial sub-blocks of 5 O-grid blocks each),
air turning as a solid body at 0.93 rev/s. Particles start uniformly in the drum and,
as in a time loop, move a little each step (turning with the drum by Ω·Δt with
Δt = 1e-4 s, plus a random axial jitter of 10 µm). Each step calls
``ParticleSampler.sample`` with a persistent :class:`grids.LocationCache`, so the
KD-tree is used only for the cold start. Single thread (numba kernels are serial).

Cases: random particle order vs cell-sorted order (what a DEM that bins particles for
its neighbour search sees), and the mapped-space procedure vs physical-space
interpolation. Writes bench/results/interpolate.csv and interpolate.png.
"""
from __future__ import annotations

import argparse
import csv
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np

import grids
from grids import LocationCache, NodeFields, ParticleSampler

HERE = Path(__file__).resolve().parent
TARGET = 5e6  # particle interpolations per second on one core


def initial_positions(n, rng, radius, half_length, margin=1e-3):
    r = (radius - margin) * np.sqrt(rng.random(n))
    th = 2 * np.pi * rng.random(n)
    x = rng.uniform(-half_length + margin, half_length - margin, n)
    return np.stack([x, r * np.cos(th), r * np.sin(th)], 1)


def step_positions(pos, rng, omega, dt, half_length, margin=1e-3):
    a = omega * dt
    rot = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    out = pos @ rot.T
    out[:, 0] += rng.normal(scale=1e-5, size=len(pos))
    np.clip(out[:, 0], -half_length + margin, half_length - margin, out=out[:, 0])
    return np.ascontiguousarray(out)


def run_case(sampler, pos0, steps, method, order, rng_seed, omega, half_length):
    rng = np.random.default_rng(rng_seed)
    pos = pos0.copy()
    cache = LocationCache.cold(len(pos))
    t0 = time.perf_counter()
    u, w, inside = sampler.sample(pos, cache, method=method)
    cold = time.perf_counter() - t0
    if order == "sorted":  # sort once by (block, cell), as a DEM's binning would
        key = sampler.offset[cache.block] + (cache.cell[:, 0] * sampler.dims[cache.block, 1]
                                             + cache.cell[:, 1]) * sampler.dims[cache.block, 2] + cache.cell[:, 2]
        perm = np.argsort(key, kind="stable")
        pos, cache = np.ascontiguousarray(pos[perm]), cache.take(perm)
    times, crossed = [], 0
    for _ in range(steps):
        pos = step_positions(pos, rng, omega, 1e-4, half_length)
        before = cache.cell.copy()
        t0 = time.perf_counter()
        u, w, inside = sampler.sample(pos, cache, method=method)
        times.append(time.perf_counter() - t0)
        crossed += int(np.count_nonzero((cache.cell != before).any(axis=1)))
        if not inside.all():
            raise RuntimeError(f"{np.count_nonzero(~inside)} particles left the drum")
    exact = np.cross([omega, 0, 0], pos)
    err = float(np.abs(u - exact).max() / np.abs(exact).max())
    t = float(np.median(times))
    return dict(method=method, order=order, particles=len(pos), steps=steps, cold_start_s=round(cold, 5),
                step_median_s=round(t, 6), step_min_s=round(min(times), 6),
                particles_per_s=round(len(pos) / t), cell_changes_per_step=round(crossed / steps / len(pos), 5),
                max_rel_velocity_error=f"{err:.2e}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--particles", type=int, default=100_000)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--out", type=Path, default=HERE / "results")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    grid = grids.drum()  # paper's drum, 4 axial sub-blocks
    omega = grids.builders.DRUM_ANGULAR_VELOCITY
    t0 = time.perf_counter()
    fields = NodeFields.from_function(grid, lambda x: np.cross([omega, 0.0, 0.0], x))
    sampler = ParticleSampler(grid, fields)
    setup = time.perf_counter() - t0
    half = 0.5 * grids.builders.DRUM_LENGTH
    pos0 = initial_positions(args.particles, np.random.default_rng(0), 0.5 * grids.builders.DRUM_DIAMETER, half)
    sampler.sample(pos0[:1000], LocationCache.cold(1000))  # compile / load the numba cache
    sampler.sample(pos0[:1000], LocationCache.cold(1000), method="physical")

    rows = []
    for method in ("mapped", "physical"):
        for order in ("random", "sorted"):
            row = run_case(sampler, pos0, args.steps, method, order, 1, omega, half)
            row.update(grid_blocks=len(grid.blocks), grid_cells=grid.n_cells, setup_s=round(setup, 3),
                       cpu=platform.processor() or platform.machine())
            rows.append(row)
            print(f"{method:9s} {order:7s} {row['particles_per_s'] / 1e6:6.2f} M particles/s "
                  f"(step {row['step_median_s'] * 1e3:.1f} ms, cold start {row['cold_start_s'] * 1e3:.0f} ms, "
                  f"cell changes/step {row['cell_changes_per_step']:.3f})")
    csv_path = args.out / "interpolate.csv"
    with csv_path.open("w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=list(rows[0]))
        wr.writeheader()
        wr.writerows(rows)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 3.6), constrained_layout=True)
    labels = [f"{r['method']}\n{r['order']} order" for r in rows]
    vals = [r["particles_per_s"] / 1e6 for r in rows]
    cold = [args.particles / r["cold_start_s"] / 1e6 for r in rows]
    xs = np.arange(len(rows))
    ax.bar(xs - 0.2, vals, 0.4, label="time loop (warm cache)")
    ax.bar(xs + 0.2, cold, 0.4, label="cold start (KD-tree)")
    ax.axhline(TARGET / 1e6, color="k", ls="--", lw=1, label="target 5 M/s")
    ax.set_xticks(xs, labels)
    ax.set_ylabel("particle interpolations per second [M/s]")
    ax.set_title(f"locate + interpolate, {args.particles:,} particles, drum grid "
                 f"({len(grid.blocks)} blocks, {grid.n_cells:,} cells), 1 thread", fontsize=9)
    ax.legend(fontsize=8)
    fig.savefig(args.out / "interpolate.png", dpi=120)
    print(f"wrote {csv_path} and {args.out / 'interpolate.png'}")


if __name__ == "__main__":
    main()
