"""Conservation laws, completeness of contact detection and order independence."""
import math
import warnings

import numpy as np
import pytest

from particles import neighbours
from particles.dem import DEM
from particles.species import Species
from particles.state import ParticleState
from particles.timestep import ContactResolutionWarning, TimeStepError
from particles.walls import Drum, Plane

R = 1.0e-3


def box_walls(half):
    return [Plane((-half, 0, 0), (1, 0, 0)), Plane((half, 0, 0), (-1, 0, 0)),
            Plane((0, -half, 0), (0, 1, 0)), Plane((0, half, 0), (0, -1, 0)),
            Plane((0, 0, -half), (0, 0, 1)), Plane((0, 0, half), (0, 0, -1))]


def random_gas(n, half, r, rng):
    pos = []
    while len(pos) < n:
        p = rng.uniform(-half + r, half - r, 3)
        if all(np.linalg.norm(p - q) > 2 * r for q in pos):
            pos.append(p)
    return np.array(pos)


def total_energy(dem):
    return dem.kinetic_energy() + dem.spring_energy()


def test_elastic_box_conserves_energy():
    rng = np.random.default_rng(1)
    sp = [Species("s", 2 * R, 1140.0, 1.0, 0.0, 5e4)]
    half = 6 * R
    st = ParticleState.from_species(sp, 0, random_gas(24, half, R, rng),
                                    velocity=rng.normal(0, 0.3, (24, 3)))
    m = sp[0].mass
    t_contact = math.pi / math.sqrt(5e4 / (m / 2))
    dt = t_contact / 60                        # 60 steps per particle–particle contact
    dem = DEM(sp, st, walls=box_walls(half), dt=dt, gravity=(0, 0, 0))
    e0 = total_energy(dem)
    samples = []
    for _ in range(100):
        dem.step(1000)
        samples.append(total_energy(dem))
    samples = np.array(samples) / e0 - 1.0
    assert dem.step_count == 100_000
    assert np.max(np.abs(samples)) < 1e-3
    # no systematic growth: the trend over the run is far below the bound
    slope = np.polyfit(np.arange(len(samples)), samples, 1)[0] * len(samples)
    assert abs(slope) < 2e-4


def test_pair_collision_conserves_momenta():
    sp = [Species("a", 2 * R, 1140.0, 0.6, 0.5, 5e4), Species("b", 4 * R, 3600.0, 0.8, 0.3, 8e4)]
    st = ParticleState.from_species(sp, [0, 1], [[0, 0, 0], [3 * R + 1e-6, 0.8 * R, 0.3 * R]],
                                    velocity=[[0.4, 0.1, -0.2], [-0.3, 0.0, 0.1]],
                                    angular_velocity=[[50, -20, 10], [0, 30, -40]])
    dem = DEM(sp, st, dt=1e-7, gravity=(0, 0, 0))

    def momenta():
        v, w = dem.synchronized_velocities()
        s = dem.state
        p = (s.mass[:, None] * v).sum(0)
        L = (s.mass[:, None] * np.cross(s.position, v)).sum(0) + (s.inertia[:, None] * w).sum(0)
        return p, L

    p0, L0 = momenta()
    touched = 0
    for _ in range(60):
        dem.step(50)
        touched += dem.n_contacts
    p1, L1 = momenta()
    assert touched > 0
    scale_p = np.abs(dem.state.mass[:, None] * dem.state.velocity).sum()
    assert np.max(np.abs(p1 - p0)) < 1e-13 * scale_p
    scale_L = np.abs(L0).max()
    assert np.max(np.abs(L1 - L0)) < 1e-9 * scale_L


@pytest.mark.parametrize("ratio", [1, 2, 4])
def test_half_list_equals_brute_force(ratio):
    rng = np.random.default_rng(ratio)
    n = 1500
    radius = np.where(rng.random(n) < 0.5, R, ratio * R)
    if ratio == 1:
        radius[:] = R
    position = rng.uniform(0, 0.04, (n, 3))
    skin = 0.3 * R
    row_start, neighbour, _ = neighbours.build_half_list(position, radius, skin)
    got = {tuple(p) for p in neighbours.list_pairs(row_start, neighbour)}
    want = {tuple(p) for p in neighbours.brute_force_pairs(position, radius, skin)}
    assert len(got) == len(neighbour)          # no pair listed twice
    assert got == want


def test_rows_by_lower_id_keep_the_pairs_and_put_each_in_its_lower_ids_row():
    rng = np.random.default_rng(5)
    n = 800
    radius = np.full(n, R)
    position = rng.uniform(0, 0.02, (n, 3))
    ids = rng.permutation(n).astype(np.int64) * 3 + 7     # not the memory order
    row_start, neighbour, _ = neighbours.build_half_list(position, radius, 0.3 * R)
    start, oriented = neighbours.rows_by_lower_id(row_start, neighbour, ids)
    assert start[-1] == len(oriented) == len(neighbour)
    assert ({tuple(p) for p in neighbours.list_pairs(start, oriented)}
            == {tuple(p) for p in neighbours.list_pairs(row_start, neighbour)})
    rows = np.repeat(np.arange(n), np.diff(start))
    assert np.all(ids[rows] < ids[oriented])
    assert np.any(ids[np.repeat(np.arange(n), np.diff(row_start))] > ids[neighbour])   # the test means something


def test_the_engines_list_keeps_every_pair_in_its_lower_ids_row():
    sp, drum, st = drum_bed()
    dem = DEM(sp, st, walls=[drum], dt=2e-6)
    dem.step(1000)
    dem.rebuild()                 # (renumbers the particles)
    p, ids = dem.pairs, dem.state.ids
    assert dem.rebuilds > 1 and len(p.neighbour) > 0
    assert np.array_equal(p.row, np.repeat(np.arange(len(ids)), np.diff(p.row_start)))
    assert np.all(ids[p.row] < ids[p.neighbour])


def test_size_levels_split_by_ratio():
    level, rmax = neighbours.size_levels(np.array([1.0, 1.2, 3.3, 6.4, 1.4]))
    assert rmax.tolist() == [1.4, 3.3, 6.4]
    assert level.tolist() == [0, 0, 1, 2, 0]


def drum_bed(seed=3, n=250):
    from coupling.fill import fill_drum
    sp = [Species("n3", 3.3e-3, 1140.0, 0.77, 0.4, 5e4), Species("a3", 3.3e-3, 3600.0, 0.82, 0.4, 5e4)]
    drum = Drum(0.05, 0.09, angular_velocity=0.93 * 2 * math.pi)
    st = fill_drum(drum, sp, [n // 2, n - n // 2], seed=seed)
    return sp, drum, st


def sorted_state(dem):
    o = np.argsort(dem.state.ids)
    s = dem.state
    return s.position[o], s.velocity[o], s.angular_velocity[o]


def test_result_independent_of_memory_order_and_rebuilds():
    sp, drum, st = drum_bed()
    shuffled = st.take(np.random.default_rng(0).permutation(st.n))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContactResolutionWarning)
        a = DEM(sp, st, walls=[drum], dt=1e-5)
        b = DEM(sp, shuffled, walls=[drum], dt=1e-5)
    a.step(3000)
    for _ in range(300):          # b rebuilds (and renumbers) every 10 steps
        b.step(10)
        b.rebuild()
    assert b.rebuilds > a.rebuilds
    for x, y in zip(sorted_state(a), sorted_state(b), strict=True):
        assert np.array_equal(x, y)


def test_one_species_steps_as_two_identical_species():
    """A bed of one species (the pair kernel takes its coefficients once for every
    contact) steps to the bit as the same bed split into two species of the same
    material (the coefficients gathered contact by contact)."""
    from coupling.fill import fill_drum
    one = [Species("n3", 3.3e-3, 1140.0, 0.77, 0.4, 5e4)]
    two = one + [Species("n3-copy", 3.3e-3, 1140.0, 0.77, 0.4, 5e4)]
    drum = Drum(0.05, 0.09, angular_velocity=0.93 * 2 * math.pi)
    st = fill_drum(drum, one, [250], seed=5)
    split = st.take(np.arange(st.n))
    split.species[:] = np.random.default_rng(1).integers(0, 2, st.n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContactResolutionWarning)
        a = DEM(one, st, walls=[drum], dt=1e-5)
        b = DEM(two, split, walls=[drum], dt=1e-5)
    a.step(10000)         # the grains have landed: a hundred contacts
    b.step(10000)
    assert a.n_contacts > 50
    for x, y in zip(sorted_state(a), sorted_state(b), strict=True):
        assert np.array_equal(x, y)


def test_bed_of_one_size_steps_as_the_per_particle_path(monkeypatch):
    """A bed of one size and one mass, whose kernels take r_A + r_B (``PairList.reach``)
    and the kick's 1/m and 1/I (``Motion.uniform_mass``, ``uniform_inertia``) once,
    steps to the bit as the same bed with the radii, masses and moments of inertia read
    particle by particle."""
    import particles.dem as dem_module
    from coupling.fill import fill_drum
    one = [Species("n3", 3.3e-3, 1140.0, 0.77, 0.4, 5e4)]
    drum = Drum(0.05, 0.09, angular_velocity=0.93 * 2 * math.pi)
    st = fill_drum(drum, one, [250], seed=5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContactResolutionWarning)
        shared = DEM(one, st.take(np.arange(st.n)), walls=[drum], dt=1e-5)
        shared.step(10000)
        monkeypatch.setattr(dem_module, "common_value", lambda values: 0.0)
        per_particle = DEM(one, st.take(np.arange(st.n)), walls=[drum], dt=1e-5)
        per_particle.step(10000)
    assert shared.pairs.reach[0] == 3.3e-3 and shared.motion.uniform_mass == st.mass[0]
    assert per_particle.pairs.reach[0] == 0.0 and per_particle.motion.uniform_inertia == 0.0
    assert shared.n_contacts > 50 and shared.rebuilds > 1
    for x, y in zip(sorted_state(shared), sorted_state(per_particle), strict=True):
        assert np.array_equal(x, y)


def test_a_mixture_reads_its_radii_and_masses_per_particle():
    from particles.state import common_value
    assert common_value(np.array([2e-3, 2e-3])) == 2e-3
    assert common_value(np.array([2e-3, 2e-3 * (1 + 1e-15)])) == 0.0 and common_value(np.zeros(0)) == 0.0
    sp = [Species("a", 1e-3, 1140.0, 0.77, 0.4, 5e4), Species("b", 1e-3, 2500.0, 0.77, 0.4, 5e4)]
    st = ParticleState.from_species(sp, [0, 1, 0], [[0, 0, 0], [0.01, 0, 0], [0.02, 0, 0]])
    dem = DEM(sp, st, dt=1e-7)
    assert dem.pairs.reach[0] == 1e-3            # one size (two radii of 0.5 mm),
    assert dem.motion.uniform_mass == 0.0 and dem.motion.uniform_inertia == 0.0   # two densities


def test_particle_on_turning_drum_wall_is_dragged_up():
    sp = [Species("n3", 3.3e-3, 1140.0, 0.77, 0.4, 5e4)]
    omega = 0.93 * 2 * math.pi
    drum = Drum(0.05, 0.09, angular_velocity=omega)
    r = sp[0].radius
    st = ParticleState.from_species(sp, [0], [[0, 0, -0.025 + r]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContactResolutionWarning)
        dem = DEM(sp, st, walls=[drum], dt=1e-5)
    dem.step(3000)
    y, z = dem.state.position[0, 1:]
    v, _ = dem.synchronized_velocities()
    # the wall at the bottom moves along +y (Ω x × −R z = +ΩR y); friction carries the
    # sphere that way and up the rising side
    assert y > 3e-4
    assert v[0, 1] > 0
    assert z > -0.025 + r + 1e-5
    assert dem.n_wall_contacts >= 1


def test_time_step_beyond_stability_is_an_error():
    sp = [Species("s", 1e-3, 1140.0, 0.77, 0.4, 5e4)]
    st = ParticleState.from_species(sp, [0], [[0, 0, 0]])
    with pytest.raises(TimeStepError, match=r"largest allowed step: [0-9.e-]+ s"):
        DEM(sp, st, dt=1e-5)


def test_paper_mixture_step_runs_with_warning():
    sp = [Species("n3", 3.3e-3, 1140.0, 0.77, 0.4, 5e4)]
    st = ParticleState.from_species(sp, [0], [[0, 0, 0]])
    with pytest.warns(ContactResolutionWarning, match=r"only 4\.\d steps per n3-n3 contact.*restitution of a "
                                                      r"collision will be between 0\.7\d\d and 0\.8\d\d"):
        DEM(sp, st, dt=1e-5)


@pytest.mark.parametrize("field, value, allowed", [
    ("diameter", -1.0, "> 0"), ("density", 0.0, "> 0"), ("restitution", 1.5, "0 < e <= 1"),
    ("restitution", 0.0, "0 < e <= 1"), ("friction", -0.1, ">= 0"), ("normal_stiffness", float("nan"), "> 0"),
])
def test_species_rejects_bad_values(field, value, allowed):
    kw = dict(name="x", diameter=1e-3, density=1000.0, restitution=0.5, friction=0.3, normal_stiffness=1e4)
    kw[field] = value
    with pytest.raises(ValueError, match=rf"species 'x': {field} = .* is invalid; allowed: .*{allowed}"):
        Species(**kw)


def test_wall_record_of_a_particle_now_a_ghost_is_skipped():
    """After a migration the sender still holds the wall record of a particle that is now
    a ghost on it; ghosts have no wall rows, so the record must be left alone (it went
    with the particle) and nothing outside the owned rows may be touched."""
    from particles import walls as walls_mod

    ids = np.array([10, 11, 12], np.int64)           # 12 is a ghost: one owned row fewer
    index = np.full(13, -1, np.int64)
    index[ids] = np.arange(3)
    row_start = np.array([0, 1, 2], np.int64)        # wall rows of the 2 owned particles
    element = np.array([0, 0], np.int64)
    history = np.zeros((2, 3))
    touching = np.zeros(2, np.uint8)
    keys = np.array([[11, 0], [12, 0]], np.int64)
    hist = np.array([[1.0, 2.0, 3.0], [7.0, 8.0, 9.0]])
    kept = walls_mod.restore_wall_records(keys, hist, index, row_start, element, history, touching)
    assert kept == 1
    assert history[1].tolist() == [1.0, 2.0, 3.0] and history[0].tolist() == [0.0, 0.0, 0.0]
    assert touching.tolist() == [0, 1]


def test_every_overlapping_pair_of_the_list_is_a_near_entry_at_every_step():
    sp, drum, st = drum_bed()
    dem = DEM(sp, st, walls=[drum], dt=2e-6)
    relisted = 0
    for _ in range(1000):                # the bed falls: 10 ms of free fall cover a near skin thrice
        moved = dem.pairs.near_moved[0]
        dem.step(5)
        p, x = dem.pairs, dem.state.position
        relisted += dem.pairs.near_moved[0] < moved
        r = dem.state.radius
        gap = np.linalg.norm(x[p.neighbour] - x[p.row], axis=1) - r[p.neighbour] - r[p.row]
        near = p.near[: p.near_count[0]]
        assert set(np.flatnonzero(gap < 0)) <= set(near)
        assert set(np.flatnonzero(p.touching)) <= set(near)
        assert len(near) < len(p.neighbour)
    assert relisted >= 3                 # the near entries were listed anew along the way


def lone_sphere(speed, gravity=(0.0, 0.0, 0.0)):
    sp = [Species("a", 2 * R, 1000.0, 0.8, 0.3, 1e3)]
    st = ParticleState.from_species(sp, np.zeros(1, int), np.zeros((1, 3)), velocity=np.array([[speed, 0.0, 0.0]]))
    return DEM(sp, st, dt=1e-5, gravity=gravity)


@pytest.mark.parametrize("speed", [0.37, 3.1])
def test_lists_are_rebuilt_at_the_first_step_past_half_the_skin(speed):
    # the displacements are measured only when the bound from the fastest speed may be
    # past the limit: the rebuilds must fall on the steps that measuring every step gives
    dem = lone_sphere(speed)
    start, half = dem.state.position[0, 0], 0.5 * dem.skin
    builds = []
    for step in range(1, 400):
        before = dem.rebuilds
        dem.step(1)
        if dem.rebuilds > before:
            builds.append(step)
            start = dem.state.position[0, 0]
        else:
            assert dem.state.position[0, 0] - start < half
    x = dem.state.position[0, 0]
    assert len(builds) >= 3 and x - start < half
    # each rebuild on the first step whose drift from the last build reaches half the skin
    steps = np.diff([0] + builds)
    first = math.ceil(half / (speed * dem.dt) - 1e-9)
    assert set(steps.tolist()) <= {first, first + 1}


@pytest.mark.parametrize("python_step", [False, True])
@pytest.mark.parametrize("field, named", [("velocity", "position"), ("angular_velocity", "angular velocity")])
def test_a_non_finite_velocity_or_spin_stops_the_run(python_step, field, named):
    # a NaN velocity turns the position NaN in the same drift; a NaN spin of a particle
    # touching nothing would change no position at all
    from particles.dem import SimulationError
    dem = lone_sphere(0.1, gravity=(0.0, 0.0, -9.81))
    dem.step(3)
    getattr(dem.state, field)[0, 1] = np.nan
    with pytest.raises(SimulationError, match=f"particle id 0 has a non-finite {named}"):
        for _ in range(5):
            dem._python_step() if python_step else dem.step(1)
