"""The linear contact against its closed forms, particle–particle and particle–wall."""
import math

import numpy as np
import pytest

from particles.dem import DEM
from particles.species import Species, damping_ratio
from particles.state import ParticleState
from particles.walls import Plane

R = 1.65e-3
RHO = 1140.0
KN = 5.0e4


def closed_form(e, m_eff, kn=KN, v0=1.0):
    """(duration, peak overlap) of the clipped linear contact."""
    z = damping_ratio(e)
    w0 = math.sqrt(kn / m_eff)
    beta = z * w0
    wd = w0 * math.sqrt(1 - z * z)
    theta = math.pi - math.atan2(2 * z * math.sqrt(1 - z * z), 1 - 2 * z * z)
    duration = theta / wd
    tp = math.atan2(wd, beta) / wd
    peak = v0 / wd * math.exp(-beta * tp) * math.sin(wd * tp)
    return duration, peak


def run_collision(dem, n_steps):
    """Step one at a time; return (forced-step count, peak overlap)."""
    peak, forced = 0.0, 0
    for _ in range(n_steps):
        dem.step()
        c = dem.contacts()
        overlaps = np.concatenate([c.overlap, c.wall_overlap])
        forces = np.concatenate([c.force, c.wall_force])
        if len(overlaps):
            peak = max(peak, overlaps.max())
            if np.any(np.linalg.norm(forces, axis=1) > 0):
                forced += 1
    return forced, peak


@pytest.mark.parametrize("e", [0.3, 0.5, 0.77, 0.9, 1.0])
def test_particle_particle_head_on(e):
    sp = [Species("s", 2 * R, RHO, e, 0.4, KN)]
    m = sp[0].mass
    duration, peak = closed_form(e, m / 2, v0=1.0)
    dt = duration / 2000
    gap = 0.37 * dt * 1.0           # contact starts part-way through a step
    st = ParticleState.from_species(sp, [0, 0], [[0, 0, 0], [2 * R + gap, 0, 0]],
                                    velocity=[[0.5, 0, 0], [-0.5, 0, 0]])
    dem = DEM(sp, st, dt=dt, gravity=(0, 0, 0))
    forced, peak_sim = run_collision(dem, 2200)
    v, _ = dem.synchronized_velocities()
    order = np.argsort(dem.state.ids)
    v = v[order]
    restitution = (v[1, 0] - v[0, 0]) / 1.0
    assert restitution == pytest.approx(e, rel=5e-3)
    assert forced * dt == pytest.approx(duration, rel=5e-3)
    assert peak_sim == pytest.approx(peak, rel=5e-3)


@pytest.mark.parametrize("e", [0.3, 0.5, 0.77, 0.9, 1.0])
def test_particle_wall_head_on(e):
    sp = [Species("s", 2 * R, RHO, 0.5, 0.4, KN, wall_restitution=e)]
    m = sp[0].mass
    duration, peak = closed_form(e, m, v0=0.8)
    dt = duration / 2000
    st = ParticleState.from_species(sp, [0], [[0, 0, R + 0.61 * dt * 0.8]], velocity=[[0, 0, -0.8]])
    dem = DEM(sp, st, walls=[Plane((0, 0, 0), (0, 0, 1))], dt=dt, gravity=(0, 0, 0))
    forced, peak_sim = run_collision(dem, 2200)
    v, _ = dem.synchronized_velocities()
    assert v[0, 2] / 0.8 == pytest.approx(e, rel=5e-3)
    assert forced * dt == pytest.approx(duration, rel=5e-3)
    assert peak_sim == pytest.approx(peak, rel=5e-3)


def test_resting_sphere_settles_at_weight_over_stiffness():
    sp = [Species("s", 2 * R, RHO, 0.3, 0.4, KN)]
    st = ParticleState.from_species(sp, [0], [[0, 0, R]])
    dem = DEM(sp, st, walls=[Plane((0, 0, 0), (0, 0, 1))], dt=2e-6)
    dem.step(20000)
    overlap = R - dem.state.position[0, 2]
    assert overlap == pytest.approx(sp[0].mass * 9.81 / KN, rel=1e-6)


@pytest.mark.parametrize("e", [0.5, 0.77])
def test_fully_sliding_oblique_wall_impact(e):
    mu = 0.3
    kn = 5e6          # stiff: the lever r - δ stays within 1e-4 of r
    sp = [Species("s", 2 * R, RHO, e, mu, kn)]
    vn, vt = 0.5, 3.0   # vt > 7/2 μ (1+e) vn: the contact slides throughout
    duration, _ = closed_form(e, sp[0].mass, kn=kn, v0=vn)
    dt = duration / 1000
    st = ParticleState.from_species(sp, [0], [[0, 0, R + 0.3 * dt * vn]], velocity=[[vt, 0, -vn]])
    dem = DEM(sp, st, walls=[Plane((0, 0, 0), (0, 0, 1))], dt=dt, gravity=(0, 0, 0))
    dem.step(1200)
    v, w = dem.synchronized_velocities()
    assert v[0, 2] == pytest.approx(e * vn, rel=5e-3)
    assert v[0, 0] - vt == pytest.approx(-mu * (1 + e) * vn, rel=5e-3)
    assert np.linalg.norm(w[0]) == pytest.approx(2.5 * mu * (1 + e) * vn / R, rel=5e-3)
    # friction −x at the contact point −R z: torque (−R z) × (−F x) = +R F y
    assert w[0, 1] > 0


@pytest.mark.parametrize("mu_roll", [0.02, 0.1])
def test_rolling_resistance_stops_a_rolling_sphere_where_the_closed_form_says(mu_roll):
    """A sphere rolling without slip on a plane under a constant resisting torque
    μ_r r F_n decelerates at a = (5/7) μ_r g (the friction that keeps it rolling takes
    2/7 of the torque's effect): it stops after v₀²/(2a) and then stays still."""
    kn = 5e5          # the lever r - δ is r within 1e-6
    sp = [Species("s", 2 * R, RHO, 0.5, 0.5, kn, rolling_friction=mu_roll)]
    g, v0 = 9.81, 0.1
    m = sp[0].mass
    rest = m * g / kn
    st = ParticleState.from_species(sp, [0], [[0, 0, R - rest]], velocity=[[v0, 0, 0]],
                                    angular_velocity=[[0, v0 / (R - rest), 0]])
    dem = DEM(sp, st, walls=[Plane((0, 0, 0), (0, 0, 1))], dt=1e-6)
    a = 5.0 / 7.0 * mu_roll * g
    stop_time = v0 / a
    dem.step(int(0.5 * stop_time / dem.dt))
    v, _ = dem.synchronized_velocities()
    assert v[0, 0] == pytest.approx(0.5 * v0, rel=0.01)        # half the speed at half the time
    dem.step(int(0.6 * stop_time / dem.dt))
    v, w = dem.synchronized_velocities()
    assert dem.state.position[0, 0] == pytest.approx(v0 ** 2 / (2 * a), rel=0.01)
    assert abs(v[0, 0]) < 1e-4 * v0 and abs(w[0, 1]) * R < 1e-4 * v0
    x = dem.state.position[0, 0]
    dem.step(20000)                                             # at rest it stays at rest
    assert dem.state.position[0, 0] == pytest.approx(x, abs=1e-9)


def test_rolling_resistance_between_particles_is_equal_and_opposite():
    """Two touching spheres spinning against each other: the rolling torques cancel, so
    the pair's total angular momentum is kept (no gravity, no walls)."""
    sp = [Species("a", 2 * R, RHO, 0.9, 0.0, 5e4, rolling_friction=0.1),
          Species("b", 4 * R, 3 * RHO, 0.9, 0.0, 5e4, rolling_friction=0.3)]
    st = ParticleState.from_species(sp, [0, 1], [[0, 0, 0], [3 * R - 1e-5, 0, 0]],
                                    angular_velocity=[[0, 50.0, 0], [0, -20.0, 0]])
    dem = DEM(sp, st, dt=1e-6, gravity=(0, 0, 0))
    before = (dem.state.inertia[:, None] * dem.state.angular_velocity).sum(axis=0)
    dem.step(20)
    _, w = dem.synchronized_velocities()
    after = (dem.state.inertia[:, None] * w).sum(axis=0)
    assert np.abs(w[:, 1] - [50.0, -20.0]).max() > 1e-3            # the torque acted
    assert after == pytest.approx(before, abs=1e-6 * np.abs(before).max())


def test_contact_law_is_chosen_by_name_and_an_unknown_name_is_refused():
    from particles.laws import LAWS

    sp = [Species("a", 2 * R, RHO, 0.77, 0.4, KN)]
    st = ParticleState.from_species(sp, [0, 0], np.array([[0.0, 0.0, R], [2 * R - 1e-5, 0.0, R]]))
    with pytest.raises(ValueError, match=r"contact law 'hertz' is unknown; allowed: hertz-mindlin, linear"):
        DEM(sp, st, walls=[Plane((0, 0, 0), (0, 0, 1))], dt=1e-6, law="hertz")
    named = DEM(sp, ParticleState.from_species(sp, [0, 0], st.position), walls=[Plane((0, 0, 0), (0, 0, 1))],
                dt=1e-6, law="linear")
    default = DEM(sp, ParticleState.from_species(sp, [0, 0], st.position), walls=[Plane((0, 0, 0), (0, 0, 1))],
                  dt=1e-6)
    assert (named.pair_law.law == LAWS["linear"].code).all() and (default.pair_law.law == LAWS["linear"].code).all()
    assert named.n_contacts == 1
    named.step(50)
    default.step(50)
    assert np.array_equal(named.state.position, default.state.position)
    assert not np.array_equal(named.state.position, st.position)       # they have pushed apart


def test_a_collision_from_beyond_the_near_skin_is_caught_on_time():
    """Two spheres start half the Verlet skin apart, outside the near skin: the near
    entries must be listed anew as they close in, before they touch, or the collision
    starts late and overshoots the closed form's peak overlap."""
    e = 0.77
    sp = [Species("s", 2 * R, RHO, e, 0.4, KN)]
    duration, peak = closed_form(e, sp[0].mass / 2, v0=1.0)
    dt = duration / 2000
    skin = 0.3 * 2 * R                                     # the default skin
    gap = 0.5 * skin + 0.37 * dt * 1.0
    st = ParticleState.from_species(sp, [0, 0], [[0, 0, 0], [2 * R + gap, 0, 0]],
                                    velocity=[[0.5, 0, 0], [-0.5, 0, 0]])
    dem = DEM(sp, st, dt=dt, gravity=(0, 0, 0))
    assert len(dem.pairs.neighbour) == 1 and dem.pairs.near_count[0] == 0
    before = int(gap / dt) - 20
    dem.step(before)
    assert dem.rebuilds == 1 and dem.pairs.near_count[0] == 1
    forced, peak_sim = run_collision(dem, 2200)
    v, _ = dem.synchronized_velocities()
    v = v[np.argsort(dem.state.ids)]
    assert (v[1, 0] - v[0, 0]) / 1.0 == pytest.approx(e, rel=5e-3)
    assert forced * dt == pytest.approx(duration, rel=5e-3)
    assert peak_sim == pytest.approx(peak, rel=5e-3)
