"""Where one step's time goes on the dense drum beds: each kernel of the step timed on
its own, on one core, beside the whole step.

The beds are ``bench/drum_uniform.py``'s dense ones (cached in bench/results/cache/;
a missing one is settled first, which takes minutes), in the analytic drum or the
anchor's STL mesh drum, under the linear law.  Each repeat (round) does, in turn:

1. the whole step: a fresh ``DEM`` on the bed, 5 steps, then ``DEM.step(steps)`` timed,
   with the number of list rebuilds it made; then ``DEM.rebuild()`` timed on its end state;
2. the kernels, called from Python on one fixed state (the bed after its first 5 steps),
   interleaved call by call.  Each cycle puts that state back (positions, velocities,
   spins, force sums, springs and contact flags) and takes one step from it as the
   step loop does (``integrate.kick_drift``, ``contact.pair_forces``,
   ``walls.wall_forces``); then, on the same kicked state, it calls
   ``contact.pair_forces`` on bodies of radius zero with the contact flags cleared
   (nothing touches: the distance test of every near entry alone), a copy of the pair kernel that
   sums in floating point (a measuring device, below), and ``walls.wall_forces`` on
   bodies of radius zero (no candidate may touch: the marking pass over every candidate
   alone, ``walls.mark_wall_contacts``).  The cost of a call that does no work (no
   entries, n = 0) is subtracted from
   each: it is the dispatch from Python, which the compiled step loop does not pay.

The contacts' cost is the real kernel's time less the out-of-reach one's, per contact;
the fixed-point sums' cost is the pair kernel's time less the float-sum copy's.  Each
part's figure is the median over the rounds of the round's mean call (the statistic of
the whole step, a total over its steps), with the rounds' minimum and maximum;
differences are taken within a round.  A rebuild is charged per step as its time ×
the rebuilds of the timed run / steps.

    python bench/profile_kernels.py [--n 10000,30000] [--walls both] [--repeats 5] [--steps 1000]

Writes bench/results/profile_kernels.csv (a run replaces the rows of its own N and
walls) and prints the tables of docs/performance.md.
"""
from __future__ import annotations

import argparse
import csv
import math
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import drum_uniform as du
import numpy as np
from numba import njit

from particles import contact
from particles import contact as K  # the block's field offsets, read by the measuring device
from particles import walls as walls_mod
from particles.bundles import FORCE, SUM_COLUMNS, TORQUE
from particles.cache_hints import prefetch
from particles.contact import contact_law, contact_velocity, rolling_torque, tangential_torque
from particles.dem import DEM
from particles.integrate import kick_drift

RESULTS = Path(__file__).resolve().parent / "results"
#: interleaved calls of every kernel per round
CALLS_PER_ROUND = 100
#: steps before the timed ones (compilation, caches), as drum_uniform's
WARM_STEPS = 5
REBUILDS_PER_ROUND = 3


# -- the measuring device: the pair kernel with floating-point sums ---------------------
# A copy of ``contact.pair_forces`` (the step's version, without a report) in which the
# contact sums are plain float64 additions instead of quantised int64 ones, into rows laid
# out as ``Sums.rows``: the same
# gather (with the one species' coefficients filled once, B's float row prefetched), the same
# vectorised loop over a block (the torques kept as floats where the kernel quantises
# them), float additions.  It exists only to time the fixed-point
# conversion by difference; it is not product code.

@njit(cache=True, error_model="numpy")
def _block_laws_float(block, kind, dt):
    B = K.BLOCK
    for c in range(B):
        dx, dy, dz = block[K._DX + c], block[K._DY + c], block[K._DZ + c]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        inv = 1.0 / dist
        n = (dx * inv, dy * inv, dz * inv)
        overlap = block[K._REACH + c] - dist
        la = block[K._RA + c] - 0.5 * overlap
        lb = block[K._RB + c] - 0.5 * overlap
        v = contact_velocity(n, la, lb, (block[K._DVX + c], block[K._DVY + c], block[K._DVZ + c]),
                             (0.0, 0.0, 0.0), (block[K._WAX + c], block[K._WAY + c], block[K._WAZ + c]),
                             (block[K._WBX + c], block[K._WBY + c], block[K._WBZ + c]))
        coefficients = (block[K._KN + c], block[K._KT + c], block[K._CN + c],
                        block[K._CT + c], block[K._MU + c])
        f, ft, fn, spring = contact_law(kind, np.int64(block[K._LAW + c]), coefficients, n, overlap, v,
                                        (block[K._SX + c], block[K._SY + c], block[K._SZ + c]),
                                        dt, True)
        block[K._SX + c], block[K._SY + c], block[K._SZ + c] = spring
        block[K._NX + c], block[K._NY + c], block[K._NZ + c] = n
        block[K._OVERLAP + c] = overlap
        block[K._FN + c] = fn
        block[K._FX + c], block[K._FY + c], block[K._FZ + c] = f
        # the kernel's quantised fields hold the float force and torques here
        block[K._QFX + c], block[K._QFY + c], block[K._QFZ + c] = f
        block[K._QAX + c], block[K._QAY + c], block[K._QAZ + c] = tangential_torque(n, ft, la)
        block[K._QBX + c], block[K._QBY + c], block[K._QBZ + c] = tangential_torque(n, ft, lb)


@njit(cache=True)
def _add_block_float(rows, history, force_limit, count, block, lanes):
    n_bad = 0
    B = K.BLOCK
    for c in range(count):
        k, a, b = lanes[3 * c], lanes[3 * c + 1], lanes[3 * c + 2]
        for q in range(3):
            history[k, q] = block[K._SX + q * B + c]
        if not block[K._FN + c] <= force_limit:
            n_bad += 1
            continue
        for q in range(3):
            f = block[K._QFX + q * B + c]
            rows[a, FORCE + q] += f
            rows[b, FORCE + q] -= f
            rows[a, TORQUE + q] += block[K._QAX + q * B + c]
            rows[b, TORQUE + q] += block[K._QBX + q * B + c]
    return n_bad


@njit(cache=True, inline="always")
def prefetch_float_sums(rows, count, lanes):
    """B's row of the float sums, as the fixed-point kernel asks for its row of
    ``Sums.rows``."""
    flat = rows.reshape(rows.size)
    width = np.uint64(SUM_COLUMNS)
    for c in range(count):
        prefetch(flat, width * lanes[3 * c + 2])


@njit(cache=True)
def pair_forces_float_sums(bodies, sums, rows, pairs, table, dt):
    n_contacts = contact.find_contacts(bodies, pairs, True)
    block, lanes = contact.new_block()
    flat = contact.flat_rows(bodies, sums, pairs, table)
    n_species = np.uint64(table.kn.shape[1])
    rolling = table.mu_roll.max() > 0.0
    K.fill_shared_lanes(flat, pairs, n_species, block)
    n_bad = 0
    for first in range(0, n_contacts, K.BLOCK):
        count = min(K.BLOCK, n_contacts - first)
        K._gather_block(bodies, pairs, flat, n_species, first, count, True, block, lanes)
        prefetch_float_sums(rows, count, lanes)
        _block_laws_float(block, table.kind, dt)
        n_bad += _add_block_float(rows, pairs.history, sums.force_limit, count, block, lanes)
        if rolling:
            _add_rolling_float(bodies, rows, flat, n_species, sums.force_limit, dt, count, block, lanes)
    return n_contacts, n_bad


@njit(cache=True)
def _add_rolling_float(bodies, rows, flat, n_species, force_limit, dt, count, block, lanes):
    radius, inertia, species = bodies.radius, bodies.inertia, bodies.species
    for c in range(count):
        a, b = np.int64(lanes[3 * c + 1]), np.int64(lanes[3 * c + 2])
        roll = flat.mu_roll[np.uint64(species[a]) * n_species + np.uint64(species[b])]
        fn = block[K._FN + c]
        if roll > 0.0 and fn > 0.0 and fn <= force_limit:
            ra, rb, ia, ib = radius[a], radius[b], inertia[a], inertia[b]
            w_rel = (block[K._WAX + c] - block[K._WBX + c], block[K._WAY + c] - block[K._WBY + c],
                     block[K._WAZ + c] - block[K._WBZ + c])
            n = (block[K._NX + c], block[K._NY + c], block[K._NZ + c])
            m = rolling_torque(n, w_rel, fn, roll, ra * rb / (ra + rb), ia * ib / (ia + ib), dt)
            for q in range(3):
                rows[a, TORQUE + q] += m[q]
                rows[b, TORQUE + q] -= m[q]


# -- one fixed state and the kernels called on it ---------------------------------------

def timed(call) -> float:
    t0 = time.perf_counter()
    call()
    return time.perf_counter() - t0


class KernelProbe:
    """A DEM's state after its warm-up steps, kept so that every kernel call can be
    given exactly that state again, and the calls the rounds time on it."""

    def __init__(self, dem: DEM):
        self.dem = dem
        st, p, w = dem.state, dem.pairs, dem.wall_list
        self.kinematics = [(a, a.copy()) for a in (st.position, st.velocity, st.angular_velocity)]
        self.saved_sums = dem.sum_rows.copy()
        self.pair_contacts = np.flatnonzero(p.touching)
        self.pair_springs = (p.touching.copy(), p.history[self.pair_contacts].copy())
        self.wall_contacts = np.flatnonzero(w.touching)
        self.wall_springs = (w.touching.copy(), w.history[self.wall_contacts].copy())
        self.bodies, self.sums, self.motion = dem.bodies, dem.sums, dem.motion
        k = len(p.neighbour)
        # out of reach: r_i + r_j = 0, own flags (all clear), so nothing ever touches; a
        # bed of one size keeps its path of the test with a reach whose square is 0
        self.untouched_pairs = p._replace(touching=np.zeros(k, np.uint8),
                                          reach=np.full(1, 1e-300 if p.reach[0] > 0.0 else 0.0))
        self.pointlike_bodies = self.bodies._replace(radius=np.zeros_like(st.radius))
        self.untouched_walls = w._replace(touching=np.zeros_like(w.touching), history=np.zeros_like(w.history))
        self.float_sums = np.zeros((st.n, SUM_COLUMNS))
        # a list without entries: the call does no work (its time is the dispatch from Python)
        self.empty_list = p._replace(neighbour=p.neighbour[:0], row=p.row[:0],
                                  touching=p.touching[:0], contacts=p.contacts[:0],
                                  ghost_entries=p.ghost_entries[:0], near=p.near[:0], near_count=np.zeros(1, np.int64))
        self.no_walls = w._replace(row_start=w.row_start[:1], element=w.element[:0], particle=w.particle[:0])

    def restore(self):
        for live, saved in self.kinematics:
            live[...] = saved
        self.dem.sum_rows[...] = self.saved_sums
        self.restore_springs()

    def restore_springs(self):
        p, w = self.dem.pairs, self.dem.wall_list
        p.touching[...] = self.pair_springs[0]
        p.history[self.pair_contacts] = self.pair_springs[1]
        w.touching[...] = self.wall_springs[0]
        w.history[self.wall_contacts] = self.wall_springs[1]

    def clear_sums(self):
        self.dem.sum_rows[...] = 0
        self.float_sums[...] = 0.0

    # each returns what the kernel returns, for the counts and the sanity checks
    def kick(self, n=None):
        return kick_drift(self.bodies, self.sums, self.motion, self.dem.dt, self.dem.n_owned if n is None else n)

    def pairs(self, pairs=None, bodies=None):
        return contact.pair_forces(bodies or self.bodies, self.sums, pairs or self.dem.pairs, self.dem.pair_law,
                                   self.dem.dt)

    def pairs_float(self, pairs=None):
        return pair_forces_float_sums(self.bodies, self.sums, self.float_sums, pairs or self.dem.pairs,
                                      self.dem.pair_law, self.dem.dt)

    def walls(self, bodies=None, walls=None):
        return walls_mod.wall_forces(bodies or self.bodies, self.sums, walls or self.dem.wall_list,
                                     self.dem.wall_law, self.dem.dt)

    def cycle(self) -> dict:
        """One call of every kernel: a step from the saved state as the step loop takes it
        (kick, pairs, walls), then on the same kicked state the out-of-reach and
        float-sum variants, then the empty calls; seconds per call."""
        t = {}
        self.restore()
        t["kick"] = timed(self.kick)
        t["pairs"] = timed(self.pairs)
        t["walls"] = timed(self.walls)
        self.clear_sums()
        t["pairs_unreachable"] = timed(lambda: self.pairs(self.untouched_pairs, self.pointlike_bodies))
        self.restore_springs()
        t["pairs_float"] = timed(self.pairs_float)
        t["walls_untouched"] = timed(lambda: self.walls(self.pointlike_bodies, self.untouched_walls))
        t["kick_empty"] = timed(lambda: self.kick(0))
        t["pairs_empty"] = timed(lambda: self.pairs(self.empty_list))
        t["pairs_float_empty"] = timed(lambda: self.pairs_float(self.empty_list))
        t["walls_empty"] = timed(lambda: self.walls(walls=self.no_walls))
        return t

    def counts(self) -> dict:
        """The state the cycles see (list entries and contacts of the pair and wall
        kernels after the kick), and a check that the variants do what they are meant
        to: none touches anything; the float sums are the fixed-point ones."""
        self.restore()
        self.kick()
        contacts, _ = self.pairs()
        wall_contacts, _ = self.walls()
        self.clear_sums()
        self.restore_springs()
        pair_contacts, _ = self.pairs()
        self.restore_springs()
        float_contacts, _ = self.pairs_float()
        none_pairs, _ = self.pairs(self.untouched_pairs, self.pointlike_bodies)
        none_walls, _ = self.walls(self.pointlike_bodies, self.untouched_walls)
        if none_pairs or none_walls or float_contacts != pair_contacts:
            raise RuntimeError("a measuring variant touched something it should not")
        fixed = self.dem.force_acc * self.sums.force_quantum
        deviation = float(np.max(np.abs(fixed - self.float_sums[:, FORCE:FORCE + 3]), initial=0.0))
        self.restore()
        return dict(n=self.dem.n_owned, candidates=int(self.dem.pairs.near_count[0]), contacts=contacts,
                    wall_candidates=len(self.dem.wall_list.element), wall_contacts=wall_contacts,
                    float_sum_deviation=deviation, largest_pair_force=float(np.max(np.abs(fixed), initial=0.0)))


def _mean_less(calls: list[dict], key: str, empty: str) -> float:
    return statistics.fmean(c[key] for c in calls) - statistics.fmean(c[empty] for c in calls)


def kernel_round(probe: KernelProbe, calls: int) -> dict:
    """Seconds per call of each kernel in one round (the round's mean call, less the
    mean empty call of the same kernel: the dispatch from Python)."""
    cycles = [probe.cycle() for _ in range(calls)]
    return dict(kick=_mean_less(cycles, "kick", "kick_empty"),
                pairs=_mean_less(cycles, "pairs", "pairs_empty"),
                pairs_unreachable=_mean_less(cycles, "pairs_unreachable", "pairs_empty"),
                pairs_float=_mean_less(cycles, "pairs_float", "pairs_float_empty"),
                walls=_mean_less(cycles, "walls", "walls_empty"),
                walls_untouched=_mean_less(cycles, "walls_untouched", "walls_empty"),
                dispatch=statistics.fmean(c["pairs_empty"] for c in cycles))


# -- the whole step ---------------------------------------------------------------------

def new_dem(state, walls: str) -> DEM:
    dem = DEM(du.species_for(du.KN, False), state.take(np.arange(state.n)), walls=du.drum_walls(walls), dt=du.DT)
    dem.step(WARM_STEPS)
    return dem


def step_round(state, walls: str, steps: int) -> dict:
    """One timed ``DEM.step(steps)`` on a fresh DEM, its rebuilds, and the time of a
    rebuild on its end state (the median of a few)."""
    dem = new_dem(state, walls)
    before = dem.rebuilds
    seconds = timed(lambda: dem.step(steps))
    rebuilds = dem.rebuilds - before
    moved = np.sqrt(np.max(np.sum((dem.state.position - dem.motion.reference) ** 2, axis=1)))
    end = dict(contacts=dem.n_contacts, wall_contacts=dem.n_wall_contacts, moved=moved / (0.5 * dem.skin))
    rebuild = statistics.median(timed(dem.rebuild) for _ in range(REBUILDS_PER_ROUND))
    return dict(step=seconds / steps, rebuilds=rebuilds, rebuild=rebuild, **end)


# -- the parts, per step ----------------------------------------------------------------

#: (part, item counted, whether it is one of the parts that add up to the step)
PARTS = [
    ("pair: candidates (distance test)", "candidate", True),
    ("pair: contacts (law, history, Coulomb, torques, sums)", "contact", True),
    ("pair: fixed-point sums (within contacts)", "contact", False),
    ("wall: candidates (test for contact)", "candidate", True),
    ("wall: contacts (law, history, Coulomb, torques, sums)", "contact", True),
    ("integration (kick_drift)", "particle", True),
    ("list rebuild (DEM.rebuild, amortised)", "particle rebuilt", True),
    ("sum of the parts", "", False),
    ("whole step (DEM.step)", "particle", False),
    ("rest (whole step less the parts)", "", False),
]


def part_seconds(k: dict, s: dict, steps: int) -> dict:
    """Seconds per step of each part in one round (kernel round k, step round s)."""
    parts = {
        PARTS[0][0]: k["pairs_unreachable"],
        PARTS[1][0]: k["pairs"] - k["pairs_unreachable"],
        PARTS[2][0]: k["pairs"] - k["pairs_float"],
        PARTS[3][0]: k["walls_untouched"],
        PARTS[4][0]: k["walls"] - k["walls_untouched"],
        PARTS[5][0]: k["kick"],
        PARTS[6][0]: s["rebuild"] * s["rebuilds"] / steps,
    }
    parts[PARTS[7][0]] = sum(parts[name] for name, _, adds in PARTS if adds)
    parts[PARTS[8][0]] = s["step"]
    parts[PARTS[9][0]] = s["step"] - parts[PARTS[7][0]]
    return parts


def items_per_step(state: dict, rebuilds: int, steps: int) -> dict:
    n = state["n"]
    counts = [state["candidates"], state["contacts"], state["contacts"], state["wall_candidates"],
              state["wall_contacts"], n, n * rebuilds / steps, None, n, None]
    return {name: c for (name, _, _), c in zip(PARTS, counts, strict=True)}


def profile_bed(bed, walls: str, steps: int, repeats: int, calls: int = CALLS_PER_ROUND, log=print) -> list[dict]:
    """The rows of one bed (a ``ParticleState``) in one drum: ``repeats`` rounds."""
    probe = KernelProbe(new_dem(bed, walls))
    for _ in range(3):                   # compile the variants, warm the caches
        probe.cycle()
    state = probe.counts()
    log(f"  float-sum copy against the fixed-point sums: largest difference {state['float_sum_deviation']:.3g} N "
        f"(largest pair force {state['largest_pair_force']:.3g} N, quantum {probe.sums.force_quantum:.3g} N)")
    rounds = []
    for r in range(repeats):
        s = step_round(bed, walls, steps)
        k = kernel_round(probe, calls)
        rounds.append((k, s))
        log(f"  round {r + 1}: step {1e3 * s['step']:.3f} ms, pairs {1e3 * k['pairs']:.3f} ms "
            f"(out of reach {1e3 * k['pairs_unreachable']:.3f}), walls {1e3 * k['walls']:.3f} ms, "
            f"kick {1e3 * k['kick']:.3f} ms, rebuild {1e3 * s['rebuild']:.1f} ms x {s['rebuilds']}, "
            f"dispatch {1e6 * k['dispatch']:.1f} us")
    return part_rows(bed.n, walls, steps, state, rounds)


def part_rows(n: int, walls: str, steps: int, state: dict, rounds: list) -> list[dict]:
    rebuilds = statistics.median(s["rebuilds"] for _, s in rounds)
    samples = [part_seconds(k, s, steps) for k, s in rounds]
    items = items_per_step(state, rebuilds, steps)
    whole = statistics.median(p[PARTS[8][0]] for p in samples)
    rebuild_time = statistics.median(s["rebuild"] for _, s in rounds)
    rows = []
    for name, item, adds in PARTS:
        values = [p[name] for p in samples]
        seconds = statistics.median(values)
        if name == PARTS[9][0]:          # the rest of the medians, so the column adds up; spread per round
            seconds = whole - statistics.median(p[PARTS[7][0]] for p in samples)
        count = items[name]
        per_call, calls = (rebuild_time, rebuilds / steps) if name == PARTS[6][0] else (seconds, 1.0)
        rows.append(dict(
            n=n, walls=walls, part=name, in_sum=adds, seconds_per_step=f"{seconds:.4g}",
            share_of_step=round(seconds / whole, 4), item=item,
            ns_per_item=_ns_per_item(name, seconds, count, rebuild_time, n),
            items_per_step=f"{count:.6g}" if count is not None else "", seconds_per_call=f"{per_call:.4g}",
            calls_per_step=f"{calls:.4g}", repeats=len(rounds), min=f"{min(values):.4g}", max=f"{max(values):.4g}",
            candidates_per_particle=round(state["candidates"] / n, 4),
            contacts_per_particle=round(state["contacts"] / n, 4),
            wall_candidates_per_particle=round(state["wall_candidates"] / n, 4),
            wall_contacts_per_particle=round(state["wall_contacts"] / n, 4),
            contacts_per_particle_end=round(statistics.median(s["contacts"] for _, s in rounds) / n, 4),
            rebuilds=rebuilds, steps=steps,
            largest_move_over_half_skin=round(statistics.median(s["moved"] for _, s in rounds), 4),
            dispatch_us_subtracted=round(1e6 * statistics.median(k["dispatch"] for k, _ in rounds), 2)))
    return rows


def _ns_per_item(name: str, seconds: float, count, rebuild_time: float, n: int) -> str:
    """ns per item; a rebuild's per particle rebuilt, even in a run that made none."""
    if name == PARTS[6][0]:
        return f"{1e9 * rebuild_time / n:.4g}"
    return f"{1e9 * seconds / count:.4g}" if count else ""


# -- tables -----------------------------------------------------------------------------

def merged(path: Path, rows: list[dict]) -> list[dict]:
    """The table at ``path`` with ``rows`` in place of its rows of the same (n, walls)."""
    new = {(str(r["n"]), r["walls"]) for r in rows}
    old = []
    if path.exists():
        with open(path, newline="") as f:
            old = [r for r in csv.DictReader(f) if (r["n"], r["walls"]) not in new and set(r) == set(rows[0])]
    return sorted(old + rows, key=lambda r: (int(r["n"]), r["walls"]))


def write_table(path: Path, rows: list[dict]) -> list[dict]:
    rows = merged(path, rows)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return rows


def markdown(rows: list[dict]) -> str:
    """The long table: every part of every bed, ms per step with its spread, share, ns per item."""
    lines = ["| N | drum | part | ms per step (min–max) | share of step | ns per item | items per step |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        ns = f"{float(r['ns_per_item']):.1f} per {r['item']}" if r["ns_per_item"] else ""
        items = f"{float(r['items_per_step']):,.0f}" if r["items_per_step"] else ""
        lines.append(f"| {int(r['n']):,} | {r['walls']} | {r['part']} | {1e3 * float(r['seconds_per_step']):.3f} "
                     f"({1e3 * float(r['min']):.3f}–{1e3 * float(r['max']):.3f}) | "
                     f"{100 * float(r['share_of_step']):.1f} % | {ns} | {items} |")
    return "\n".join(lines)


def state_markdown(rows: list[dict]) -> str:
    """One line per bed: the state the kernels saw."""
    lines = ["| N | drum | pair candidates / particle | pair contacts / particle (end of run) | "
             "wall candidates / particle | wall contacts / particle | rebuilds in the run | dispatch subtracted |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["part"] != PARTS[0][0]:
            continue
        lines.append(f"| {int(r['n']):,} | {r['walls']} | {float(r['candidates_per_particle']):.2f} | "
                     f"{float(r['contacts_per_particle']):.3f} ({float(r['contacts_per_particle_end']):.3f}) | "
                     f"{float(r['wall_candidates_per_particle']):.2f} | {float(r['wall_contacts_per_particle']):.3f} | "
                     f"{float(r['rebuilds']):g} in {r['steps']} steps | {float(r['dispatch_us_subtracted']):.1f} µs |")
    return "\n".join(lines)


# -- command line -----------------------------------------------------------------------

def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", default="10000,30000", help="comma-separated bed sizes (dense_bed's)")
    ap.add_argument("--walls", choices=("analytic", "mesh", "both"), default="both",
                    help="the analytic drum, the anchor's STL mesh drum, or both")
    ap.add_argument("--repeats", type=int, default=5, help="rounds of every measurement")
    ap.add_argument("--steps", type=int, default=1000, help="steps of each timed DEM.step")
    args = ap.parse_args(argv)
    try:
        args.n = [int(x) for x in args.n.split(",")]
    except ValueError:
        ap.error(f"--n takes comma-separated integers; got {args.n!r}")
    if min(args.n) < 2:
        ap.error(f"--n takes bed sizes of at least 2 particles; got {args.n}")
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1; got {args.repeats}")
    if args.steps < 1:
        ap.error(f"--steps must be >= 1; got {args.steps}")
    args.walls = ["analytic", "mesh"] if args.walls == "both" else [args.walls]
    return args


def main(argv=None):
    args = parse_args(argv)
    rows = []
    for n in args.n:
        for walls in args.walls:
            soft = 20000 if n >= 100000 else 30000
            print(f"N={n}, {walls} drum", flush=True)
            bed = du.dense_bed(n, False, soft, print, walls)
            rows += profile_bed(bed, walls, args.steps, args.repeats)
    out = RESULTS / "profile_kernels.csv"
    table = write_table(out, rows)
    print(state_markdown(table))
    print()
    print(markdown(table))
    print(f"wrote {out}")


if __name__ == "__main__":
    sys.exit(main())
