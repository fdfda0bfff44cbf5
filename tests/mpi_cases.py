"""Runs a test case on 1..N MPI ranks and writes the final state (run by test_mpi.py).

    mpiexec -n 4 python -m mpi4py tests/mpi_cases.py drum OUT.npz [--steps 2000] [--serial]

Every step it checks on rank 0 that the global particle count and the set of ids are
unchanged; it writes the final particle states (sorted by id), the number of
migrations seen and, for the belt case, the tangential springs.
"""
import argparse
import dataclasses
import math
import sys
import warnings

import numpy as np

from particles.comm import install_abort_hook, pin_threads, world

pin_threads()
install_abort_hook()

from coupling.fill import fill_drum  # noqa: E402
from particles import parallel  # noqa: E402
from particles.dem import DEM  # noqa: E402
from particles.parallel import ParallelDEM, SlabLayout  # noqa: E402
from particles.species import Species  # noqa: E402
from particles.state import ParticleState  # noqa: E402
from particles.timestep import ContactResolutionWarning  # noqa: E402
from particles.walls import Drum, Plane  # noqa: E402

warnings.simplefilter("ignore", ContactResolutionWarning)


def drum_case():
    """A dense, agitated and turning bed of two species across the axial sub-blocks."""
    sp = [Species("N3", 3.3e-3, 1140.0, 0.77, 0.4, 5e4), Species("A3", 3.3e-3, 3600.0, 0.82, 0.4, 5e4)]
    drum = Drum(0.05, 0.09, angular_velocity=3 * 2 * math.pi)
    st = fill_drum(drum, sp, [300, 300], method="lattice", seed=7, gap=0.01, jitter=0.004)
    rng = np.random.default_rng(7)
    st.velocity[:] = rng.normal(0, 0.3, st.velocity.shape)      # agitated: crossings all the time

    def layout_for(ranks):
        return SlabLayout.drum(drum, ranks)

    return sp, [drum], st, 1e-5, layout_for, (0.0, 0.0, -9.81), "linear"


def belt_case():
    """Two spheres carried across the cuts by a belt and a side wall moving with it, under
    gravity tilted against the motion: the lower sphere sits on the belt against the wall,
    the upper one on top of it against the wall, both held by friction, so the
    particle–wall and particle–particle springs stay stretched while they cross."""
    sp = [Species("s", 2e-3, 2500.0, 0.5, 0.9, 1e5)]
    r = 1e-3
    v = (0.5, 0.0, 0.0)
    walls = [Plane((0, 0, 0), (0, 0, 1), velocity=v), Plane((0, -r, 0), (0, 1, 0), velocity=v)]
    st = ParticleState.from_species(sp, [0, 0], [[-1.0e-3, -1e-7, r - 1e-7], [-1.0e-3, -1e-7, 3 * r - 3e-7]],
                                    velocity=[v, v])
    g = 9.81
    gravity = (-0.3 * g, -0.3 * g, -0.9 * g)

    def layout_for(ranks):
        return SlabLayout.equal(-4e-3, 4e-3, ranks)

    return sp, walls, st, 2e-6, layout_for, gravity, "linear"


def stream_case():
    """Nine lanes of spheres along x, bumping into one another as they pass the cut at
    x = 0 from far behind it: the exchange regions grow from none as they come."""
    sp = [Species("s", 2e-3, 2500.0, 0.5, 0.9, 1e5)]
    lane = 2.1e-3 * np.arange(3)
    x = -0.02 - 2.1e-3 * np.arange(20)
    position = np.stack([a.ravel() for a in np.meshgrid(x, lane, lane, indexing="ij")], axis=1)
    velocity = np.random.default_rng(7).uniform(-0.2, 0.2, position.shape)
    velocity[:, 0] += 10.0
    st = ParticleState.from_species(sp, [0] * len(position), position, velocity=velocity)

    def layout_for(ranks):
        return SlabLayout.equal(-0.1, 0.1, ranks)

    return sp, [], st, 2e-6, layout_for, (0.0, 0.0, 0.0), "linear"


def mixer_case():
    """A paddle mesh (a closed box, its triangles turning at 3 rev/s about the axis and
    reaching across every cut) stirring an agitated bed in the drum."""
    import grids
    from particles.walls import Triangles
    sp = [Species("N3", 3.3e-3, 1140.0, 0.77, 0.4, 5e4)]
    drum = Drum(0.05, 0.09, angular_velocity=-0.93 * 2 * math.pi)
    paddle = grids.box_surface((-0.04, -0.001, -0.02), (0.04, 0.001, 0.02))
    wall = Triangles(paddle.vertices, angular_velocity=(6 * math.pi, 0, 0), origin=(0, 0, 0), name="paddle",
                     moves=True)
    st = fill_drum(drum, sp, [600], method="lattice", seed=7, gap=0.01, jitter=0.004)
    st = st.take(np.flatnonzero(np.abs(st.position[:, 1]) > 0.001 + 0.6 * 3.3e-3))
    st.velocity[:] = np.random.default_rng(7).normal(0, 0.3, st.velocity.shape)

    def layout_for(ranks):
        return SlabLayout.drum(drum, ranks)

    return sp, [drum, wall], st, 1e-5, layout_for, (0.0, 0.0, -9.81), "linear"


def hertz_case():
    """The agitated two-species drum with Hertz–Mindlin contacts, except the unlike pairs,
    which keep the linear law, and Hertz–Mindlin walls of their own material."""
    from particles.laws import ContactLaws, WallMaterial
    sp = [Species("N3", 3.3e-3, 1140.0, 0.77, 0.4, 5e4, youngs_modulus=5e7, poisson_ratio=0.3),
          Species("A3", 3.3e-3, 3600.0, 0.82, 0.4, 5e4, youngs_modulus=2e8, poisson_ratio=0.25)]
    laws = ContactLaws("hertz-mindlin", pair_laws=(("N3", "A3", "linear"),), wall_material=WallMaterial(1e8, 0.3),
                       impact_speed=2.0)
    _, walls, st, dt, layout_for, gravity, _ = drum_case()
    return sp, walls, st, dt, layout_for, gravity, laws


CASES = {"drum": drum_case, "belt": belt_case, "stream": stream_case, "mixer": mixer_case, "hertz": hertz_case}


def run_serial(case, steps, out):
    """The plain serial DEM: the reference every parallel run is compared with."""
    sp, walls, st, dt, _, gravity, law = case
    dem = DEM(sp, st, walls=walls, dt=dt, gravity=gravity, law=law)
    contacts = 0
    for _ in range(steps):
        dem.step(1)
        contacts += dem.n_contacts
    v, w = dem.synchronized_velocities()
    s = dem.state
    o = np.argsort(s.ids)
    pair_keys, pair_hist, wall_keys, wall_hist = dem.contact_records()
    np.savez(out, migrations=0, contacts=contacts, contact_count=dem.contact_count(),
             pair_keys=pair_keys, pair_hist=pair_hist, wall_keys=wall_keys, wall_hist=wall_hist,
             ids=s.ids[o], position=s.position[o], velocity=v[o], angular_velocity=w[o])


def step_checking_ids(dem, comm, steps, ids0):
    """Step one at a time; every step rank 0 checks that the owned ids over all ranks
    are those of the start. Returns (migrations, contacts) summed over the ranks."""
    migrations = 0
    contacts = 0
    prev_owned = None
    for step in range(steps):
        dem.step(1)
        contacts += dem.n_contacts      # boundary pairs are counted on both sides
        owned_ids = np.sort(dem.state.ids[: dem.n_owned])
        all_ids = comm.gather(owned_ids, root=0)
        if comm.Get_rank() == 0:
            got = np.sort(np.concatenate(all_ids))
            if not np.array_equal(got, ids0):
                raise SystemExit(f"step {step + 1}: particle ids changed: {len(got)} of {len(ids0)}")
        if prev_owned is not None:
            migrations += int(np.setdiff1d(owned_ids, prev_owned).size)
        prev_owned = owned_ids
    return comm.allreduce(migrations), comm.allreduce(contacts)


def run_parallel(case, steps, out, balance):
    sp, walls, st, dt, layout_for, gravity, law = case
    comm = world()
    ids0 = np.sort(st.ids)
    layout = layout_for(comm.Get_size())
    if balance:
        layout = dataclasses.replace(layout, balance=True)
    dem = ParallelDEM(sp, st, layout, walls=walls, dt=dt, gravity=gravity, law=law)
    migrations, contacts = step_checking_ids(dem, comm, steps, ids0)
    final = dem.gather()
    owned_counts = comm.gather(dem.n_owned)
    near_moved = comm.gather(float(dem.pairs.near_moved[0]))
    contact_count = comm.allreduce(dem.contact_count())     # each pair once over the ranks
    all_recs = comm.gather(dem.contact_records(), root=0)
    if comm.Get_rank() == 0:
        pk, ph, wk, wh = (np.concatenate([r[k] for r in all_recs]) for k in range(4))
        np.savez(out, ids=final.ids, position=final.position, velocity=final.velocity,
                 angular_velocity=final.angular_velocity, migrations=migrations, contacts=contacts,
                 contact_count=contact_count,
                 pair_keys=pk, pair_hist=ph, wall_keys=wk, wall_hist=wh,
                 compiled_mpi=dem._mpi is not None, cuts=np.array(dem.layout.cuts),
                 equal_cuts=np.array(layout.cuts), owned_counts=np.array(owned_counts),
                 near_moved=np.array(near_moved), ghost_refresh=dem.ghost_refresh,
                 window_allocations=dem.window_allocations)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("case", choices=sorted(CASES))
    ap.add_argument("out")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--serial", action="store_true", help="plain serial DEM (no MPI layer)")
    ap.add_argument("--balance", action="store_true", help="count-balanced sub-blocks")
    ap.add_argument("--window-headroom", type=float, default=parallel.WINDOW_HEADROOM,
                    help="room in a new ghost window beyond the largest need (0: a new one whenever it grows)")
    args = ap.parse_args()
    parallel.WINDOW_HEADROOM = args.window_headroom
    case = CASES[args.case]()
    if args.serial:
        run_serial(case, args.steps, args.out)
    else:
        run_parallel(case, args.steps, args.out, args.balance)


if __name__ == "__main__":
    sys.exit(main())
