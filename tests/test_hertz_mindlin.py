"""The Hertz–Mindlin law against Hertz's closed forms and the benchmark tests of Chung &
Ooi (Granular Matter 13, 2011), particle–particle and particle–wall.

Chung & Ooi's tests 1–3 (normal impacts) are checked against Hertz's closed forms and the
restitution given; tests 4–8 (oblique impacts and spin) in the regime where the contact
slides throughout, against the rigid-body impulse relations, and at small angles against
what Mindlin's tangential compliance must give (``docs/hertz_mindlin.md`` tabulates the
whole range beside the published curves)."""
import math

import numpy as np
import pytest

from particles.dem import DEM
from particles.laws import ContactLaws, WallMaterial, hertz_collision, hertz_damping, liggghts_damping
from particles.species import Species
from particles.state import ParticleState
from particles.timestep import ContactResolutionWarning, TimeStepError
from particles.walls import Plane

#: Chung & Ooi's materials: (E [Pa], ν, ρ [kg/m³])
GLASS = (4.8e10, 0.20, 2800.0)
LIMESTONE = (2.0e10, 0.25, 2500.0)
ALUMINIUM_ALLOY = (7.0e10, 0.33, 2700.0)
MAGNESIUM_ALLOY = (4.0e10, 0.35, 1800.0)
ALUMINA = (3.8e11, 0.23, 4000.0)
CAST_IRON = (1.0e11, 0.25, 7000.0)
NYLON = (2.5e9, 0.40, 1000.0)
#: a wall 1000 times stiffer than the sphere stands for their rigid plane
RIGID = 1000.0
STEPS_PER_CONTACT = 1000


def sphere(name, radius, material, restitution=1.0, friction=0.0, **kw):
    E, nu, rho = material
    return Species(name, 2.0 * radius, rho, restitution, friction, youngs_modulus=E, poisson_ratio=nu, **kw)


def effective_modulus(*materials):
    return 1.0 / sum((1.0 - nu * nu) / E for E, nu, _ in materials)


def hertz_figures(m, r, E, v):
    """(duration, peak overlap, peak force) of an elastic Hertz impact at speed v."""
    duration = 2.868 * (m * m / (r * E * E * v)) ** 0.2
    peak = (15.0 * m * v * v / (16.0 * E * math.sqrt(r))) ** 0.4
    return duration, peak, 4.0 / 3.0 * E * math.sqrt(r) * peak**1.5


def wall_of(material):
    E, nu, _ = material
    return WallMaterial(RIGID * E, nu)


def collide(dem, n_steps, record=False):
    """Step the collision through; with ``record`` step one at a time and return
    (steps with a force, peak overlap, peak force)."""
    if not record:
        dem.step(n_steps)
        return None
    forced, peak, force = 0, 0.0, 0.0
    for _ in range(n_steps):
        dem.step()
        c = dem.contacts()
        overlaps = np.concatenate([c.overlap, c.wall_overlap])
        forces = np.linalg.norm(np.concatenate([c.force, c.wall_force]), axis=1)
        if len(forces) and forces.max() > 0:
            forced += 1
            peak, force = max(peak, overlaps.max()), max(force, forces.max())
    return forced, peak, force


def velocities(dem):
    v, w = dem.synchronized_velocities()
    order = np.argsort(dem.state.ids)
    return v[order], w[order]


def pair_run(sa, sb, xa, xb, va, vb, wa=(0, 0, 0), wb=(0, 0, 0), duration=None, record=False, **laws):
    sp = [sa] if sb is sa else [sa, sb]
    st = ParticleState.from_species(sp, [0, 0 if sb is sa else 1], [xa, xb], velocity=[va, vb],
                                    angular_velocity=[wa, wb])
    dem = DEM(sp, st, dt=duration / STEPS_PER_CONTACT, gravity=(0, 0, 0), law=ContactLaws("hertz-mindlin", **laws))
    return dem, collide(dem, int(1.3 * STEPS_PER_CONTACT), record)


def wall_run(s, material, v, w=(0, 0, 0), duration=None, record=False):
    """A sphere of ``s`` just above the plane z = 0, moving at v (v_z < 0)."""
    dt = duration / STEPS_PER_CONTACT
    st = ParticleState.from_species([s], [0], [[0, 0, s.radius + 0.37 * dt * -v[2]]], velocity=[v],
                                    angular_velocity=[w])
    laws = ContactLaws("hertz-mindlin", wall_material=wall_of(material))
    dem = DEM([s], st, walls=[Plane((0, 0, 0), (0, 0, 1))], dt=dt, gravity=(0, 0, 0), law=laws)
    return dem, collide(dem, int(1.3 * STEPS_PER_CONTACT), record)


# ------------------------------------------------------------------ tests 1–3: normal impacts


def test_damping_restores_e_at_every_speed_and_liggghts_form_restores_it_only_unclipped():
    assert hertz_collision(0.0).duration == pytest.approx(3.2181, abs=1e-4)
    assert hertz_collision(0.0).peak_overlap == pytest.approx(1.25**0.4, rel=1e-9)
    for e in (0.1, 0.5, 0.77, 0.98):
        assert hertz_collision(hertz_damping(e)).restitution == pytest.approx(e, rel=1e-9)
        # LIGGGHTS's coefficient: exact while the force may turn attractive, too large a
        # restitution once it is clipped at zero
        assert hertz_collision(liggghts_damping(e), clipped=False).restitution == pytest.approx(e, rel=1e-6)
        assert hertz_collision(liggghts_damping(e)).restitution > e * (1 + 1e-5)


@pytest.mark.parametrize("material", [GLASS, LIMESTONE], ids=["glass", "limestone"])
@pytest.mark.parametrize("speed", [0.1, 1.0, 10.0])
def test_1_elastic_impact_of_two_identical_spheres(material, speed):
    """Chung & Ooi test 1 (r = 10 mm, 10 m/s each way there), over two decades of speed."""
    r = 0.010
    s = sphere("s", r, material)
    duration, peak, force = hertz_figures(s.mass / 2, r / 2, effective_modulus(material, material), speed)
    gap = 0.37 * speed * duration / STEPS_PER_CONTACT
    dem, (forced, peak_sim, force_sim) = pair_run(s, s, [0, 0, 0], [2 * r + gap, 0, 0], [speed / 2, 0, 0],
                                                  [-speed / 2, 0, 0], duration=duration, record=True)
    v, _ = velocities(dem)
    assert (v[1, 0] - v[0, 0]) / speed == pytest.approx(1.0, abs=1e-4)
    assert forced * dem.dt == pytest.approx(duration, rel=5e-3)
    assert peak_sim == pytest.approx(peak, rel=5e-3)
    assert force_sim == pytest.approx(force, rel=5e-3)


@pytest.mark.parametrize("material", [ALUMINIUM_ALLOY, MAGNESIUM_ALLOY], ids=["aluminium", "magnesium"])
@pytest.mark.parametrize("speed", [0.02, 0.2, 2.0])
def test_2_elastic_impact_of_a_sphere_on_a_rigid_plane(material, speed):
    """Chung & Ooi test 2 (r = 0.1 m at 0.2 m/s there)."""
    r = 0.10
    s = sphere("s", r, material)
    E = effective_modulus(material, (RIGID * material[0], material[1], 0.0))
    duration, peak, force = hertz_figures(s.mass, r, E, speed)
    dem, (forced, peak_sim, force_sim) = wall_run(s, material, [0, 0, -speed], duration=duration, record=True)
    v, _ = velocities(dem)
    assert v[0, 2] / speed == pytest.approx(1.0, abs=1e-4)
    assert forced * dem.dt == pytest.approx(duration, rel=5e-3)
    assert peak_sim == pytest.approx(peak, rel=5e-3)
    assert force_sim == pytest.approx(force, rel=5e-3)


@pytest.mark.parametrize("material", [ALUMINA, CAST_IRON], ids=["alumina", "cast-iron"])
@pytest.mark.parametrize("e", [0.2, 0.4, 0.6, 0.8])
@pytest.mark.parametrize("speed", [0.39, 3.9, 39.0])
def test_3_restitution_of_a_normal_impact_on_a_plane_is_the_one_given(material, e, speed):
    """Chung & Ooi test 3 (r = 2.5 mm at 3.9 m/s there): the restitution is e at every speed."""
    r = 0.0025
    s = sphere("s", r, material, restitution=e)
    E = effective_modulus(material, (RIGID * material[0], material[1], 0.0))
    duration = hertz_collision(hertz_damping(e)).duration * (s.mass**2 / (4 / 3 * E * math.sqrt(r)) ** 2 / speed) ** 0.2
    dem, _ = wall_run(s, material, [0, 0, -speed], duration=duration)
    v, _ = velocities(dem)
    assert v[0, 2] / speed == pytest.approx(e, rel=5e-3)


def test_pair_restitution_is_the_one_given_for_unlike_spheres():
    sa, sb = sphere("a", 0.002, GLASS, restitution=0.7), sphere("b", 0.001, NYLON, restitution=0.7)
    m = sa.mass * sb.mass / (sa.mass + sb.mass)
    E, r = effective_modulus(GLASS, NYLON), 0.002 * 0.001 / 0.003
    for speed in (0.05, 5.0):
        duration = hertz_figures(m, r, E, speed)[0]
        dem, _ = pair_run(sa, sb, [0, 0, 0], [0.003 + 1e-9, 0, 0], [speed, 0, 0], [0, 0, 0], duration=duration)
        v, _ = velocities(dem)
        assert (v[1, 0] - v[0, 0]) / speed == pytest.approx(0.7, rel=5e-3)
        momentum = sa.mass * v[0, 0] + sb.mass * v[1, 0]
        assert momentum == pytest.approx(sa.mass * speed, rel=1e-9)


# ------------------------------------------------------------------ tests 4–8: oblique impacts


def sliding_on_plane(vn, vt, w, r, mu, e):
    """Rigid-body impulses of a sphere sliding on a plane throughout the impact:
    (v_t', ω'), the friction impulse μ(1 + e) m v_n opposing the contact point's slip."""
    slip = vt - r * w                     # contact point velocity along x (ω about +y... see below)
    sign = math.copysign(1.0, slip)
    impulse = mu * (1.0 + e) * vn
    return vt - sign * impulse, w + sign * 2.5 * impulse / r


def alumina_test_4(angle, e=0.98):
    r, speed = 0.0025, 3.9
    s = sphere("s", r, ALUMINA, restitution=e, friction=0.092)
    vn, vt = speed * math.cos(math.radians(angle)), speed * math.sin(math.radians(angle))
    E = effective_modulus(ALUMINA, (RIGID * ALUMINA[0], ALUMINA[1], 0.0))
    duration = hertz_figures(s.mass, r, E, vn)[0]
    dem, _ = wall_run(s, ALUMINA, [vt, 0, -vn], duration=duration)
    v, w = velocities(dem)
    return s, vn, vt, v[0], w[0]


@pytest.mark.parametrize("angle", [30.0, 45.0, 60.0, 80.0])
def test_4_oblique_impact_at_large_angles_slides_as_rigid_bodies_do(angle):
    """Chung & Ooi test 4: alumina, 3.9 m/s, μ = 0.092; beyond tan θ > 7/2 μ (1 + e) (about
    33° here) the contact slides throughout.  The sphere's spin about y: ω_y > 0 rolls
    it towards +x, and its contact point then moves at v_x − r ω_y."""
    s, vn, vt, v, w = alumina_test_4(angle)
    r, mu, e = s.radius, 0.092, 0.98
    assert v[2] == pytest.approx(e * vn, rel=5e-3)
    if math.tan(math.radians(angle)) > 3.5 * mu * (1 + e) * 1.02:
        vt_after, w_after = sliding_on_plane(vn, vt, 0.0, r, mu, e)
        assert v[0] == pytest.approx(vt_after, rel=5e-3)
        assert w[1] == pytest.approx(w_after, rel=5e-3)


def test_4_small_angles_stick_and_reverse_far_less_than_the_linear_spring():
    """At 5° the contact sticks: with Mindlin's compliance the tangential restitution stays
    near the published Hertz–Mindlin values (about 0.95 at 5°), where a linear law with
    k_t = 2/7 k_n, its contact as long, reverses the contact point almost fully (0.44)."""
    s, vn, vt, v, w = alumina_test_4(5.0)
    assert 0.93 < v[0] / vt < 0.98
    # the linear law: k_n from the Hertz contact's duration, c_n from e
    duration = hertz_figures(s.mass, s.radius, effective_modulus(ALUMINA, (RIGID * ALUMINA[0], ALUMINA[1], 0.0)),
                             vn)[0]
    kn = s.mass * (math.pi / duration) ** 2
    linear = Species("s", s.diameter, s.density, s.restitution, s.friction, kn)
    st = ParticleState.from_species([linear], [0], [[0, 0, s.radius]], velocity=[[vt, 0, -vn]])
    dem = DEM([linear], st, walls=[Plane((0, 0, 0), (0, 0, 1))], dt=duration / STEPS_PER_CONTACT, gravity=(0, 0, 0))
    dem.step(int(1.3 * STEPS_PER_CONTACT))
    v_linear, _ = velocities(dem)
    assert v_linear[0, 0] / vt < 0.5


@pytest.mark.parametrize("vt", [1.0, 2.0, 4.0])
def test_5_constant_normal_speed_varying_tangential_speed(vt):
    """Chung & Ooi test 5's set-up (normal speed held, tangential speed varied), on the
    sliding branch: aluminium alloy r = 0.1 m at 0.2 m/s, μ = 0.4 (so 7/2 μ(1 + e) v_n = 0.56 m/s)."""
    r, vn, mu, e = 0.10, 0.2, 0.4, 1.0
    s = sphere("s", r, ALUMINIUM_ALLOY, restitution=e, friction=mu)
    E = effective_modulus(ALUMINIUM_ALLOY, (RIGID * ALUMINIUM_ALLOY[0], ALUMINIUM_ALLOY[1], 0.0))
    dem, _ = wall_run(s, ALUMINIUM_ALLOY, [vt, 0, -vn], duration=hertz_figures(s.mass, r, E, vn)[0])
    v, w = velocities(dem)
    vt_after, w_after = sliding_on_plane(vn, vt, 0.0, r, mu, e)
    assert v[0, 2] == pytest.approx(e * vn, rel=5e-3)
    assert v[0, 0] == pytest.approx(vt_after, rel=5e-3)
    assert w[0, 1] == pytest.approx(w_after, rel=5e-3)


@pytest.mark.parametrize("material", [ALUMINIUM_ALLOY, NYLON], ids=["aluminium", "nylon"])
@pytest.mark.parametrize("spin", [10.0, 21.0])
def test_6_constant_normal_speed_varying_spin_on_a_plane(material, spin):
    """Chung & Ooi test 6: r = 0.1 m, v_n = 0.2 m/s, spin up to 21 rad/s; a sphere spinning
    with ω r beyond 7/2 μ(1 + e) v_n slides throughout and leaves with the rigid-body
    impulses (μ = 0.4 here)."""
    r, vn, mu, e = 0.10, 0.2, 0.4, 0.5
    s = sphere("s", r, material, restitution=e, friction=mu)
    E = effective_modulus(material, (RIGID * material[0], material[1], 0.0))
    duration = hertz_figures(s.mass, r, E, vn)[0]
    dem, _ = wall_run(s, material, [0, 0, -vn], w=[0, spin, 0], duration=duration)
    v, w = velocities(dem)
    vt_after, w_after = sliding_on_plane(vn, 0.0, spin, r, mu, e)
    assert v[0, 2] == pytest.approx(e * vn, rel=5e-3)
    assert v[0, 0] == pytest.approx(vt_after, rel=5e-3)
    assert w[0, 1] == pytest.approx(w_after, rel=5e-3)


def sliding_pair(vn, slip, ma, mb, ra, rb, mu, e):
    """Rigid-body impulse J_t = μ(1 + e) m* v_n of a pair sliding throughout, against the
    slip; returns (Δv_a, Δv_b, Δω_a, Δω_b) along the slip (and about the axis it turns)."""
    m = ma * mb / (ma + mb)
    j = mu * (1.0 + e) * m * vn * -math.copysign(1.0, slip)
    return j / ma, -j / mb, 2.5 * j / (ma * ra), 2.5 * j / (mb * rb)


@pytest.mark.parametrize("material", [ALUMINIUM_ALLOY, NYLON], ids=["aluminium", "nylon"])
def test_7_two_identical_spheres_spinning_slide_as_rigid_bodies_do(material):
    """Chung & Ooi test 7: two identical spheres (r = 0.1 m) meeting head-on at 0.2 m/s each
    way, both spinning about y; their contact point slips by 2 r ω."""
    r, vn, mu, e, spin = 0.10, 0.2, 0.4, 0.5, 20.0
    s = sphere("s", r, material, restitution=e, friction=mu)
    E = effective_modulus(material, material)
    duration = hertz_figures(s.mass / 2, r / 2, E, 2 * vn)[0]
    dem, _ = pair_run(s, s, [0, 0, 0], [0, 0, 2 * r + 1e-9], [0, 0, vn], [0, 0, -vn], wa=[0, spin, 0],
                      wb=[0, spin, 0], duration=duration)
    v, w = velocities(dem)
    # A (below) at its top point moves at +r ω_y along x; B at its bottom at −r ω_y: slip 2 r ω
    dva, dvb, dwa, dwb = sliding_pair(2 * vn, 2 * r * spin, s.mass, s.mass, r, r, mu, e)
    assert v[1, 2] - v[0, 2] == pytest.approx(2 * e * vn, rel=5e-3)
    assert v[0, 0] == pytest.approx(dva, rel=5e-3) and v[1, 0] == pytest.approx(dvb, rel=5e-3)
    # the impulse −J x at A's top (+r z) turns A about −y... dω_y = (r z × −J x)_y / I = −r J / I
    assert w[0, 1] - spin == pytest.approx(-abs(dwa) * 1.0, rel=5e-3)
    assert w[1, 1] - spin == pytest.approx(-abs(dwb) * 1.0, rel=5e-3)


@pytest.mark.parametrize("vt", [0.45, 0.5])
def test_8_two_unlike_spheres_with_a_tangential_speed_slide_as_rigid_bodies_do(vt):
    """Chung & Ooi test 8: spheres of r = 0.1 m and 0.05 m (aluminium alloy) meeting at
    0.2 m/s normal speed with a tangential speed between them; with μ = 0.4 they slide
    throughout from v_t = 0.42 m/s.  (The impulse relations hold for a contact whose line
    of centres does not turn: here it turns by v_t t_c/(r_a + r_b) ≈ 2e-3 rad, whose share
    of the normal impulse moves the tangential one by 0.2 % and the normal one by 0.3 %.)"""
    ra, rb, vn, mu, e = 0.10, 0.05, 0.2, 0.4, 0.5
    sa = sphere("a", ra, ALUMINIUM_ALLOY, restitution=e, friction=mu)
    sb = sphere("b", rb, ALUMINIUM_ALLOY, restitution=e, friction=mu)
    m = sa.mass * sb.mass / (sa.mass + sb.mass)
    duration = hertz_figures(m, ra * rb / (ra + rb), effective_modulus(ALUMINIUM_ALLOY, ALUMINIUM_ALLOY), vn)[0]
    dem, _ = pair_run(sa, sb, [0, 0, 0], [0, 0, ra + rb + 1e-9], [vt, 0, vn], [0, 0, 0], duration=duration)
    v, w = velocities(dem)
    dva, dvb, dwa, dwb = sliding_pair(vn, vt, sa.mass, sb.mass, ra, rb, mu, e)
    assert v[1, 2] - v[0, 2] == pytest.approx(e * vn, rel=5e-3)
    assert v[0, 0] - vt == pytest.approx(dva, rel=5e-3)
    assert v[1, 0] == pytest.approx(dvb, rel=5e-3)
    # the friction −J x on A acts at its top (+r z): (r z) × (−J x) = −r J y
    assert w[0, 1] == pytest.approx(-abs(dwa), rel=5e-3)
    assert w[1, 1] == pytest.approx(-abs(dwb), rel=5e-3)


# ------------------------------------------------------------------ the laws by name, the checks


def test_laws_per_species_pair_and_for_walls():
    """A pair named in ``pair_laws`` takes its own law; the walls theirs."""
    sa = sphere("a", 0.001, GLASS, restitution=0.9, normal_stiffness=1e4)
    sb = Species("b", 0.002, 2500.0, 0.9, 0.3, 1e4, youngs_modulus=1e9, poisson_ratio=0.3)
    st = ParticleState.from_species([sa, sb], [0, 1], [[0, 0, 0.01], [0.01, 0, 0.01]])
    laws = ContactLaws("linear", wall_law="hertz-mindlin", pair_laws=(("a", "a", "hertz-mindlin"),),
                       wall_material=WallMaterial(*ALUMINIUM_ALLOY[:2]))
    dem = DEM([sa, sb], st, walls=[Plane((0, 0, 0), (0, 0, 1))], dt=1e-7, law=laws)
    assert dem.tables.law.tolist() == [[1, 0], [0, 0]]
    assert dem.tables.wall_law.tolist() == [1, 1]
    with pytest.raises(ValueError, match=r"species pair 'a'-'b': species 'b' has no normal_stiffness"):
        DEM([sa, Species("b", 0.002, 2500.0, 0.9, 0.3, youngs_modulus=1e9, poisson_ratio=0.3)], st, dt=1e-7,
            law=laws)
    with pytest.raises(ValueError, match=r"needs the walls' material"):
        DEM([sa], st.take(np.array([0])), walls=[Plane((0, 0, 0), (0, 0, 1))], dt=1e-7, law="hertz-mindlin")


def test_time_step_check_takes_the_hertz_contact_at_the_fastest_impact():
    """The Hertz contact stiffens and shortens with the impact speed: a step fine at the
    speeds a run starts with is refused when the impact speed allowed for is larger."""
    s = sphere("s", 0.0025, ALUMINA, restitution=0.9)
    st = ParticleState.from_species([s], [0, 0], [[0, 0, 0.01], [0.006, 0, 0.01]], velocity=[[0.1, 0, 0], [0, 0, 0]])
    duration = hertz_figures(s.mass / 2, 0.00125, effective_modulus(ALUMINA, ALUMINA), 0.2)[0]
    DEM([s], st, dt=duration / 20, gravity=(0, 0, 0), law="hertz-mindlin")
    with pytest.warns(ContactResolutionWarning, match=r"steps per s-s contact .*impact speed of 100 m/s, as given"):
        DEM([s], st, dt=duration / 20, gravity=(0, 0, 0), law=ContactLaws("hertz-mindlin", impact_speed=100.0))
    with pytest.raises(TimeStepError, match=r"impact speed of 1e\+03 m/s, as given\); largest allowed step"):
        DEM([s], st, dt=duration / 2, gravity=(0, 0, 0), law=ContactLaws("hertz-mindlin", impact_speed=1e3))


def test_a_case_file_runs_with_hertz_mindlin_pairs_walls_and_a_linear_pair(tmp_path, bfcdem):
    """[contact] with the law, the walls' material, a pair's own law and the impact speed,
    through the command line."""
    from coupling.case import parse_case

    from conftest import case_text, drum_table
    species = "".join(
        f'[[species]]\nname = "{name}"\ndiameter = 3.3e-3\ndensity = {rho}\nrestitution = 0.8\nfriction = 0.4\n'
        f"normal_stiffness = 5.0e4\nyoungs_modulus = {E}\npoisson_ratio = 0.3\n"
        for name, rho, E in (("N3", 1140.0, 5e7), ("A3", 3600.0, 2e8)))
    contact = ('[contact]\nlaw = "hertz-mindlin"\nimpact_speed = 1.0\n'
               "wall = { youngs_modulus = 1e8, poisson_ratio = 0.3 }\n"
               'pairs = [{ species = ["A3", "N3"], law = "linear" }]\n')
    text = case_text("hertz", species, drum_table(), "[fill]\ncounts = { N3 = 30, A3 = 30 }\n", contact,
                     duration="0.002")
    (tmp_path / "case.toml").write_text(text)
    import tomllib
    laws = parse_case(tomllib.loads(text)).contact_laws
    assert laws.pair("N3", "A3") == "linear" and laws.pair("N3", "N3") == "hertz-mindlin"
    assert laws.walls == "hertz-mindlin" and laws.wall_material == WallMaterial(1e8, 0.3)
    run = bfcdem(tmp_path, "run", "case.toml", "--quiet")
    assert run.code == 0, run.err
    assert (tmp_path / "bfcdem-output").exists()


def test_rolling_resistance_with_hertz_mindlin_stops_a_sphere_where_the_closed_form_says():
    """Rolling resistance acts as with the linear law: a sphere rolling on a plane under
    μ_r r F_n decelerates at (5/7) μ_r g and stops after v₀²/(2a)."""
    r, mu_roll, g, v0 = 1.65e-3, 0.1, 9.81, 0.1
    s = sphere("s", r, GLASS, restitution=0.5, friction=0.5, rolling_friction=mu_roll)
    E = effective_modulus(GLASS, (RIGID * GLASS[0], GLASS[1], 0.0))
    rest = (s.mass * g / (4.0 / 3.0 * E * math.sqrt(r))) ** (2.0 / 3.0)      # the resting Hertz overlap
    st = ParticleState.from_species([s], [0], [[0, 0, r - rest]], velocity=[[v0, 0, 0]],
                                    angular_velocity=[[0, v0 / (r - rest), 0]])
    laws = ContactLaws("hertz-mindlin", wall_material=wall_of(GLASS), impact_speed=0.1)
    dem = DEM([s], st, walls=[Plane((0, 0, 0), (0, 0, 1))], dt=1e-6, law=laws)
    a = 5.0 / 7.0 * mu_roll * g
    dem.step(int(1.1 * v0 / a / dem.dt))
    v, w = dem.synchronized_velocities()
    assert dem.state.position[0, 0] == pytest.approx(v0**2 / (2 * a), rel=0.01)
    assert abs(v[0, 0]) < 1e-4 * v0
