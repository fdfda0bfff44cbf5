"""Fluid-force laws (particles/fluid_forces.py): limits, directions, single-particle ODEs."""
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from fluid import AIR, WATER, Fluid
from particles import fluid_forces as ff

GRAVITY = np.array([0.0, 0.0, -9.81])


def forces(laws, fluid, u_f, w_f, v, w, radius, buoyancy=False, gravity=GRAVITY, density=2500.0):
    """Force and torque from the kernel for the named (drag, lift, torque) laws."""
    u_f, w_f, v, w = (np.ascontiguousarray(np.atleast_2d(a), dtype=float) for a in (u_f, w_f, v, w))
    n = len(u_f)
    radius = np.ascontiguousarray(np.broadcast_to(radius, (n,)), dtype=float)
    mass = density * 4.0 / 3.0 * math.pi * radius**3
    force = np.zeros((n, 3))
    torque = np.zeros((n, 3))
    kernel = ff.make_fluid_force_kernel(*laws, buoyancy=buoyancy)
    kernel(u_f, w_f, v, w, radius, mass, fluid.density, fluid.viscosity,
           np.asarray(gravity, float), force, torque)
    return force, torque


def drag_at_reynolds(law, reynolds, fluid=WATER, radius=1e-4):
    d = 2 * radius
    speed = reynolds * fluid.viscosity / (fluid.density * d)
    u_f = np.array([[speed, 0.0, 0.0]])
    zeros = np.zeros((1, 3))
    force, _ = forces((law, "none", "none"), fluid, u_f, zeros, zeros, zeros, radius)
    return force[0, 0], 3 * math.pi * fluid.viscosity * d * speed, speed


def test_unknown_law_names_list_the_valid_ones():
    with pytest.raises(ValueError, match=r"unknown drag law 'newton'; valid: 'stokes', 'schiller-naumann'"):
        ff.make_fluid_force_kernel(drag="newton")
    with pytest.raises(ValueError, match="'rubinow-keller'"):
        ff.FluidForceModel(AIR, lift="saffman")
    with pytest.raises(ValueError, match="'dennis-singh-ingham'"):
        ff.law_codes("stokes", "none", "rotlet")


def test_fluid_validation_names_the_field():
    with pytest.raises(ValueError, match=r"viscosity = -1.0 is invalid; allowed: a finite number > 0"):
        Fluid(density=1.0, viscosity=-1.0)
    with pytest.raises(ValueError, match="density"):
        Fluid(density=float("nan"), viscosity=1.0)


def test_presets_at_20C():
    assert AIR.density == pytest.approx(1.204, abs=5e-4)
    assert AIR.viscosity == pytest.approx(1.813e-5, rel=1e-3)
    assert WATER.density == pytest.approx(998.21)
    assert WATER.viscosity == pytest.approx(1.0016e-3)


def test_schiller_naumann_tends_to_stokes_as_reynolds_goes_to_zero():
    excess = []
    for reynolds in (1e-6, 1e-4):
        force, stokes, _ = drag_at_reynolds("schiller-naumann", reynolds)
        excess.append(force / stokes - 1.0)
    assert 0 < excess[0] < 2e-5
    # the correction vanishes as 0.15 Re^0.687
    assert excess[1] / excess[0] == pytest.approx(100.0**0.687, rel=1e-6)
    force, stokes, _ = drag_at_reynolds("stokes", 37.0)
    assert force == pytest.approx(stokes, rel=1e-14)


def test_schiller_naumann_force_is_the_drag_coefficient_form():
    for reynolds in (0.3, 50.0, 999.0, 5000.0):
        force, _, speed = drag_at_reynolds("schiller-naumann", reynolds)
        d = 2e-4
        expected = math.pi / 8 * WATER.density * d**2 \
            * ff.schiller_naumann_drag_coefficient(reynolds) * speed**2
        assert force == pytest.approx(expected, rel=1e-12)


def test_schiller_naumann_is_continuous_at_reynolds_1000():
    below, _, _ = drag_at_reynolds("schiller-naumann", 1000.0)
    above, _, _ = drag_at_reynolds("schiller-naumann", 1000.0 * (1 + 1e-12))
    # the published law's two branches meet to 0.39 % (C_D = 0.4383 vs 0.44)
    assert abs(above - below) / above < 0.004
    assert ff.schiller_naumann_drag_coefficient(1000.0) == pytest.approx(0.4383, abs=5e-5)


def random_relative_motion(rng, n, speed, spin):
    u_r = rng.normal(size=(n, 3))
    u_r *= speed / np.linalg.norm(u_r, axis=1)[:, None]
    omega = rng.normal(size=(n, 3))
    omega *= spin / np.linalg.norm(omega, axis=1)[:, None]
    return u_r, omega


@pytest.mark.parametrize("lift", ["rubinow-keller", "oesterle-bui-dinh"])
def test_lift_is_along_omega_cross_relative_velocity(lift):
    rng = np.random.default_rng(1)
    n = 20
    u_r, omega = random_relative_motion(rng, n, speed=0.05, spin=200.0)
    # the fluid carries the motion: u_f = u_r + v_p, ½ω_f = Ω + ω_p
    v_p = rng.normal(size=(n, 3)) * 0.01
    w_p = rng.normal(size=(n, 3)) * 10.0
    u_f = u_r + v_p
    w_f = 2.0 * (omega + w_p)
    with_lift, _ = forces(("schiller-naumann", lift, "none"), WATER, u_f, w_f, v_p, w_p, 5e-4)
    without, _ = forces(("schiller-naumann", "none", "none"), WATER, u_f, w_f, v_p, w_p, 5e-4)
    lift_force = with_lift - without
    direction = np.cross(omega, u_r)
    cosine = np.einsum("ij,ij->i", lift_force, direction) / (
        np.linalg.norm(lift_force, axis=1) * np.linalg.norm(direction, axis=1))
    assert np.all(cosine > 1 - 1e-12)


@pytest.mark.parametrize("lift", ["rubinow-keller", "oesterle-bui-dinh"])
def test_low_reynolds_lift_to_drag_ratio_is_rubinow_keller_over_stokes(lift):
    rng = np.random.default_rng(2)
    radius = 1e-5
    d = 2 * radius
    # Re_p = 1e-4 and Re_R = 1e-4
    speed = 1e-4 * WATER.viscosity / (WATER.density * d)
    spin = 1e-4 * WATER.viscosity / (WATER.density * d**2)
    u_r, omega = random_relative_motion(rng, 10, speed, spin)
    zeros = np.zeros_like(u_r)
    with_lift, _ = forces(("stokes", lift, "none"), WATER, u_r, 2 * omega, zeros, zeros, radius)
    drag, _ = forces(("stokes", "none", "none"), WATER, u_r, 2 * omega, zeros, zeros, radius)
    lift_force = with_lift - drag
    ratio = np.linalg.norm(lift_force, axis=1) / np.linalg.norm(drag, axis=1)
    # π r³ ρ |Ω × u_r| / (3π μ d |u_r|) = ρ d² |Ω × u_r| / (24 μ |u_r|)
    closed_form = WATER.density * d**2 * np.linalg.norm(np.cross(omega, u_r), axis=1) \
        / (24 * WATER.viscosity * speed)
    # lift/drag is ~1e-6 here, so subtracting the drag leaves ~10 significant digits;
    # Oesterlé–Bui Dinh differs from Rubinow–Keller by O(Re^0.7) ~ 1e-4 at these Re
    tolerance = 1e-9 if lift == "rubinow-keller" else 1e-3
    np.testing.assert_allclose(ratio, closed_form, rtol=tolerance)


@pytest.mark.parametrize("torque", ["stokes", "dennis-singh-ingham"])
def test_damping_torque_is_8_pi_mu_r3_omega_at_low_reynolds(torque):
    rng = np.random.default_rng(3)
    radius = 2e-4
    spin = 0.5 * AIR.viscosity / (AIR.density * (2 * radius) ** 2)   # Re_R = 0.5
    _, omega = random_relative_motion(rng, 8, 0.0, spin)
    w_p = rng.normal(size=(8, 3))
    zeros = np.zeros_like(w_p)
    _, torque_out = forces(("stokes", "none", torque), AIR, zeros, 2 * (omega + w_p), zeros, w_p,
                           radius)
    np.testing.assert_allclose(torque_out, 8 * math.pi * AIR.viscosity * radius**3 * omega,
                               rtol=1e-13)


def test_dennis_singh_ingham_above_32_is_the_correlation():
    radius = 1e-3
    for rotational_reynolds in (31.9, 100.0, 800.0):
        spin = rotational_reynolds * AIR.viscosity / (AIR.density * (2 * radius) ** 2)
        zeros = np.zeros((1, 3))
        _, torque = forces(("stokes", "none", "dennis-singh-ingham"), AIR, zeros,
                           np.array([[0, 0, 2 * spin]]), zeros, zeros, radius)
        c_r = ff.dennis_singh_ingham_torque_coefficient(rotational_reynolds)
        assert torque[0, 2] == pytest.approx(0.5 * AIR.density * radius**5 * c_r * spin**2, rel=1e-12)
    above = ff.dennis_singh_ingham_torque_coefficient(32.0 * (1 + 1e-12))
    assert abs(above / ff.dennis_singh_ingham_torque_coefficient(32.0) - 1) < 0.002


def test_buoyancy_is_the_displaced_fluid_weight():
    radius = np.array([1e-3, 3e-3])
    zeros = np.zeros((2, 3))
    gravity = np.array([0.3, -1.0, -9.81])
    force, torque = forces(("schiller-naumann", "oesterle-bui-dinh", "dennis-singh-ingham"), WATER,
                           zeros, zeros, zeros, zeros, radius, buoyancy=True, gravity=gravity)
    volume = 4 / 3 * math.pi * radius**3
    np.testing.assert_allclose(force, -WATER.density * volume[:, None] * gravity, rtol=1e-14)
    assert np.all(torque == 0)


def test_kernel_adds_to_the_output_arrays():
    model = ff.FluidForceModel(WATER, drag="stokes", lift="none", torque="stokes")
    u_f = np.array([[1e-3, 0, 0]])
    zeros = np.zeros((1, 3))
    r = np.array([1e-4])
    m = np.array([1e-8])
    force = np.full((1, 3), 5.0)
    torque = np.full((1, 3), 7.0)
    model.add_to(u_f, np.array([[0, 0, 2.0]]), zeros, zeros, r, m, GRAVITY, force, torque)
    assert force[0, 0] == pytest.approx(5.0 + 3 * math.pi * WATER.viscosity * 2e-4 * 1e-3)
    assert torque[0, 2] == pytest.approx(7.0 + 8 * math.pi * WATER.viscosity * 1e-12)
    assert force[0, 1] == 5.0 and torque[0, 0] == 7.0


# ---------------------------------------------------------------- single-particle ODEs

def rk4_step(state, dt, rate):
    k1 = rate(state)
    k2 = rate(state + 0.5 * dt * k1)
    k3 = rate(state + 0.5 * dt * k2)
    k4 = rate(state + dt * k3)
    return state + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def settling_acceleration(kernel, fluid, radius, mass, gravity):
    """dv/dt = (m g + fluid force)/m for particles in fluid at rest (no rotation)."""
    zeros = np.zeros((len(radius), 3))

    def rate(velocity):
        force = mass[:, None] * gravity
        torque = np.zeros_like(force)
        kernel(zeros, zeros, np.ascontiguousarray(velocity), zeros, radius, mass,
               fluid.density, fluid.viscosity, gravity, force, torque)
        return force / mass[:, None]
    return rate


def test_terminal_settling_velocity_is_the_schiller_naumann_force_balance():
    fluid, particle_density, g = WATER, 2500.0, 9.81
    target_reynolds = np.array([0.1, 1.0, 10.0, 100.0, 500.0])
    f = 1 + 0.15 * target_reynolds**0.687
    # the diameter that settles at the target Re_t: 3πμ d f Re_t μ/(ρ_f d) = Δρ π d³ g / 6
    diameter = (18 * fluid.viscosity**2 * f * target_reynolds
                / (fluid.density * (particle_density - fluid.density) * g)) ** (1 / 3)
    radius = 0.5 * diameter
    mass = particle_density * math.pi / 6 * diameter**3
    gravity = np.array([0.0, 0.0, -g])

    def force_balance(speed, d):
        reynolds = fluid.density * d * speed / fluid.viscosity
        drag = math.pi / 8 * fluid.density * d**2 * ff.schiller_naumann_drag_coefficient(reynolds) * speed**2
        return drag - (particle_density - fluid.density) * math.pi / 6 * d**3 * g

    expected = np.array([brentq(force_balance, 1e-9, 10.0, args=(d,), xtol=1e-14, rtol=1e-13)
                         for d in diameter])
    kernel = ff.make_fluid_force_kernel("schiller-naumann", "oesterle-bui-dinh", "dennis-singh-ingham")
    rate = settling_acceleration(kernel, fluid, radius, mass, gravity)
    # relaxation time at terminal speed, per particle; step each particle at τ/20
    tau = mass / (3 * math.pi * fluid.viscosity * diameter * f)
    dt = (tau / 20)[:, None]
    velocity = np.zeros((5, 3))
    for _ in range(600):                       # 30 τ
        velocity = rk4_step(velocity, dt, rate)
    terminal = -velocity[:, 2]
    reynolds = fluid.density * diameter * terminal / fluid.viscosity
    np.testing.assert_allclose(reynolds, target_reynolds, rtol=2e-3)
    np.testing.assert_allclose(terminal, expected, rtol=2e-3)
    assert np.all(np.abs(velocity[:, :2]) == 0)


def test_stokes_settling_approach_is_exponential():
    fluid, particle_density = WATER, 2500.0
    radius = np.array([2e-6])                     # Re_t ≈ 1e-5
    d = 2 * radius[0]
    mass = particle_density * 4 / 3 * math.pi * radius**3
    gravity = np.array([0.0, 0.0, -9.81])
    tau = particle_density * d**2 / (18 * fluid.viscosity)
    terminal = (particle_density - fluid.density) * 9.81 * d**2 / (18 * fluid.viscosity)
    rate = settling_acceleration(ff.make_fluid_force_kernel("stokes", "none", "none"),
                                 fluid, radius, mass, gravity)
    dt = tau / 100
    velocity = np.zeros((1, 3))
    worst = 0.0
    for step in range(1, 501):
        velocity = rk4_step(velocity, dt, rate)
        exact = terminal * (1 - math.exp(-step * dt / tau))
        worst = max(worst, abs(-velocity[0, 2] - exact) / terminal)
    assert worst < 1e-8


def test_spin_down_in_quiescent_fluid_is_exponential():
    fluid, particle_density = AIR, 1140.0
    radius = np.array([1e-4])
    d = 2 * radius[0]
    mass = particle_density * 4 / 3 * math.pi * radius**3
    inertia = 0.4 * mass * radius**2
    tau_r = particle_density * d**2 / (60 * fluid.viscosity)
    omega0 = 10.0 * fluid.viscosity / (fluid.density * d**2)      # Re_R = 10 < 32
    kernel = ff.make_fluid_force_kernel("schiller-naumann", "oesterle-bui-dinh", "dennis-singh-ingham",
                                        buoyancy=False)
    zeros = np.zeros((1, 3))

    def rate(angular_velocity):
        force = np.zeros((1, 3))
        torque = np.zeros((1, 3))
        kernel(zeros, zeros, zeros, np.ascontiguousarray(angular_velocity), radius, mass,
               fluid.density, fluid.viscosity, np.zeros(3), force, torque)
        assert np.all(force == 0)
        return torque / inertia[:, None]

    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    angular_velocity = omega0 * axis[None, :]
    dt = tau_r / 100
    worst = 0.0
    for step in range(1, 301):
        angular_velocity = rk4_step(angular_velocity, dt, rate)
        exact = omega0 * math.exp(-step * dt / tau_r) * axis
        worst = max(worst, np.abs(angular_velocity[0] - exact).max() / omega0)
    assert worst < 1e-8


def test_the_cached_kernel_can_be_called_from_other_njit_code_with_law_codes():
    from numba import njit

    drag, lift, torque = ff.law_codes("schiller-naumann", "oesterle-bui-dinh", "dennis-singh-ingham")
    assert (drag, lift, torque) == (1, 2, 2)

    @njit
    def time_loop_step(u_f, w_f, v, w, r, m, rho, mu, g, force, torque_out):
        ff.fluid_force_kernel(1, 2, 2, 1, u_f, w_f, v, w, r, m, rho, mu, g, force, torque_out)

    rng = np.random.default_rng(5)
    u_f, w_f, v, w = (rng.normal(size=(6, 3)) for _ in range(4))
    r = np.full(6, 1e-3)
    m = np.full(6, 1e-5)
    direct = (np.zeros((6, 3)), np.zeros((6, 3)))
    factory = (np.zeros((6, 3)), np.zeros((6, 3)))
    time_loop_step(u_f, w_f, v, w, r, m, WATER.density, WATER.viscosity, GRAVITY, *direct)
    ff.make_fluid_force_kernel()(u_f, w_f, v, w, r, m, WATER.density, WATER.viscosity, GRAVITY, *factory)
    assert np.array_equal(direct[0], factory[0]) and np.array_equal(direct[1], factory[1])
    assert np.any(direct[0] != 0) and np.any(direct[1] != 0)


def test_many_particles_get_each_its_own_force_to_the_bit():
    """The laws run 64 particles at a time in one vectorised loop: each particle's force
    is what a call for it alone gives, to the bit, wherever it falls in the lanes; one
    without spin or without relative velocity gets no lift (the law's selects, no NaN
    from the branch not taken)."""
    rng = np.random.default_rng(4)
    n = 150                                        # two full chunks and a remainder
    u_f = rng.normal(0.0, 0.5, (n, 3))
    w_f = rng.normal(0.0, 200.0, (n, 3))
    v = rng.normal(0.0, 0.5, (n, 3))
    w = rng.normal(0.0, 100.0, (n, 3))
    radius = rng.uniform(2e-4, 2e-3, n)
    w[::3] = 0.5 * w_f[::3]                        # Ω = 0
    v[1::7] = u_f[1::7]                            # u_r = 0
    laws = ("schiller-naumann", "oesterle-bui-dinh", "dennis-singh-ingham")
    force, torque = forces(laws, AIR, u_f, w_f, v, w, radius, buoyancy=True)
    assert np.all(np.isfinite(force)) and np.all(np.isfinite(torque))
    for p in range(n):
        alone = forces(laws, AIR, u_f[p], w_f[p], v[p], w[p], radius[p], buoyancy=True)
        assert np.array_equal(alone[0][0], force[p]) and np.array_equal(alone[1][0], torque[p])
    still = np.zeros(n, bool)
    still[::3] = still[1::7] = True
    no_lift, _ = forces((laws[0], "none", laws[2]), AIR, u_f, w_f, v, w, radius, buoyancy=True)
    assert np.array_equal(force[still], no_lift[still])
    assert not np.any(np.all(force[~still] == no_lift[~still], axis=1))
