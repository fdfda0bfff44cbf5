"""One-way coupling through the DEM time loop: settling, spin-down, the drum's air."""
import math

import numpy as np
import pytest
from scipy.optimize import brentq

import fluid
import grids
from coupling.fluid_coupling import FluidCoupling, response_times
from particles.dem import DEM
from particles.fluid_forces import FluidForceModel, schiller_naumann_drag_factor
from particles.species import Species
from particles.state import ParticleState


def terminal_velocity(d, rho_p, f):
    """Root of (ρ_p − ρ_f) V g = 3π μ d f(Re) v."""
    V = math.pi / 6 * d**3
    weight = (rho_p - f.density) * V * 9.81
    return brentq(lambda v: 3 * math.pi * f.viscosity * d * v
                  * schiller_naumann_drag_factor(f.density * d * v / f.viscosity) - weight, 1e-12, 100.0)


def still_box(height):
    return grids.box((-0.5, -0.5, -height), (0.5, 0.5, 0.1), shape=(2, 2, 4))


@pytest.mark.parametrize("d, rho_p, medium", [
    (1.0e-4, 2500.0, "water"),    # Re ≈ 0.4
    (3.0e-4, 2500.0, "water"),    # Re ≈ 8
    (1.0e-3, 2500.0, "water"),    # Re ≈ 100
    (3.0e-3, 2500.0, "water"),    # Re ≈ 600
    (2.0e-4, 1140.0, "air"),      # Re ≈ 10
])
def test_terminal_settling_through_the_time_loop(d, rho_p, medium):
    f = fluid.WATER if medium == "water" else fluid.AIR
    vt = terminal_velocity(d, rho_p, f)
    re = f.density * d * vt / f.viscosity
    sp = [Species("p", d, rho_p, 0.5, 0.3, 1e-6)]
    tau = response_times(sp, f) * 60 / 18         # translational Stokes time
    # the approach to v_t is slower than τ at high Re (drag grows with speed): run 12 τ_eff
    tau_eff = vt / 9.81 / (1 - f.density / rho_p)
    duration = 12 * min(tau_eff, 3 * tau) if re > 1 else 12 * tau
    dt = duration / 3000
    st = ParticleState.from_species(sp, [0], [[0.0, 0.0, 0.0]])
    dem = DEM(sp, st, dt=dt)
    model = FluidForceModel(f, drag="schiller-naumann", lift="none", torque="stokes")
    FluidCoupling(still_box(vt * duration * 1.5 + 0.2), fluid.UniformFlow((0, 0, 0)), model,
                  interval=1).attach(dem)
    dem.step(3000)
    v, _ = dem.synchronized_velocities()
    assert re == pytest.approx(re)                 # documents the regime in the failure output
    assert -v[0, 2] == pytest.approx(vt, rel=2e-3), f"Re_p = {re:.3g}"


def test_stokes_approach_to_terminal_velocity():
    f = fluid.WATER
    d, rho_p = 5e-5, 2500.0
    sp = [Species("p", d, rho_p, 0.5, 0.3, 1e-6)]
    model = FluidForceModel(f, drag="stokes", lift="none", torque="stokes", buoyancy=True)
    tau = rho_p * d**2 / (18 * f.viscosity)
    vt = (rho_p - f.density) * 9.81 * tau / rho_p
    # the drag sees the half-step velocity (as the dashpots do): first order in Δt/τ
    # for velocity-dependent forces, 1e-4 at Δt = τ/4000
    dt = tau / 4000
    dem = DEM(sp, ParticleState.from_species(sp, [0], [[0, 0, 0]]), dt=dt)
    FluidCoupling(still_box(0.1), fluid.UniformFlow((0, 0, 0)), model, interval=1).attach(dem)
    for k in range(1, 5):
        dem.step(4000)
        v, _ = dem.synchronized_velocities()
        assert -v[0, 2] == pytest.approx(vt * (1 - math.exp(-dem.time / tau)), rel=1e-4)


def test_spin_down_follows_the_rotational_response_time():
    f = fluid.WATER
    d, rho_p = 1e-4, 2500.0
    sp = [Species("p", d, rho_p, 0.5, 0.3, 1e-6)]
    tau_r = rho_p * d**2 / (60 * f.viscosity)
    model = FluidForceModel(f, drag="stokes", lift="none", torque="stokes")
    errors = []
    for steps_per_tau in (250, 500, 1000):
        st = ParticleState.from_species(sp, [0], [[0, 0, 0]], angular_velocity=[[0, 0, 10.0]])
        dem = DEM(sp, st, dt=tau_r / steps_per_tau, gravity=(0, 0, 0))
        coupling = FluidCoupling(still_box(0.1), fluid.UniformFlow((0, 0, 0)), model).attach(dem)
        assert coupling.interval == 1              # τ_r / 1000 is below one step here
        dem.step(2 * steps_per_tau)
        _, w = dem.synchronized_velocities()
        errors.append(abs(w[0, 2] / (10.0 * math.exp(-dem.time / tau_r)) - 1))
    # exp(−t/τ_r), to first order in Δt/τ_r (the torque sees the half-step spin)
    assert errors[-1] < 1.5e-3
    assert errors[0] / errors[1] == pytest.approx(2.0, rel=0.05)
    assert errors[1] / errors[2] == pytest.approx(2.0, rel=0.05)


def test_default_interval_for_millimetre_grains_in_air():
    sp = [Species("n", 1e-3, 1140.0, 0.77, 0.4, 5e4)]
    st = ParticleState.from_species(sp, [0], [[0, 0, 0]])
    dem = DEM(sp, st, dt=5e-7)
    c = FluidCoupling(still_box(0.1), fluid.UniformFlow((0, 0, 0)),
                      FluidForceModel(fluid.AIR, drag="schiller-naumann")).attach(dem)
    assert c.interval == 50
    dem.step(120)
    assert c.evaluations == 3              # at attach, then at steps 50 and 100


def test_drum_air_turns_as_a_solid_body_at_the_particles():
    """Stokes flow of the air in the closed turning drum (scikit-fem), sampled at random
    particle positions: the vorticity supplied is 2Ω; the velocity is Ω × x exactly with
    physical-space interpolation and to O(h²) with the paper's mapped procedure."""
    omega = 0.93 * 2 * math.pi
    grid = grids.drum(cells_around=16, cells_radial=2, cells_axial=4, axial_blocks=1)
    u = fluid.solve_stokes(grid, fluid.AIR)
    c = FluidCoupling(grid, u, FluidForceModel(fluid.AIR))
    rng = np.random.default_rng(0)
    n = 2000
    r = 0.024 * np.sqrt(rng.random(n))
    th = rng.uniform(0, 2 * np.pi, n)
    x = np.stack([rng.uniform(-0.044, 0.044, n), r * np.cos(th), r * np.sin(th)], axis=1)
    expect = np.cross([omega, 0, 0], x)
    for method, velocity_error in (("physical", 1e-9), ("mapped", 0.025)):
        uf, wf, inside = c.sampler.sample(x, method=method)
        assert inside.all()
        assert np.linalg.norm(uf - expect) / np.linalg.norm(expect) < velocity_error
        assert np.abs(wf[:, 0] / (2 * omega) - 1).max() < 0.01
        assert np.abs(wf[:, 1:]).max() < 0.01 * 2 * omega
