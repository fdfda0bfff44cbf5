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
    for _ in range(4):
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


# --------------------------------------------------------------- the script API

def settling_bead(d=3.0e-4):
    return Species("glass", d, 2500.0, 0.5, 0.3, 1e-6)


def test_still_fluid_needs_no_grid_and_gives_the_grid_run_bit_for_bit():
    """Simulation.add_fluid before the first run, no grid: the same forces as the fluid
    sampled on a grid (zero node velocities interpolate to exactly zero)."""
    from coupling import Simulation
    sp = [settling_bead()]
    dt = 2e-5
    sim = Simulation(sp, dt=dt)
    sim.add_particles("glass", positions=[[0.0, 0.0, 0.0]])
    coupling = sim.add_fluid("water", drag="schiller-naumann", lift="none", torque="stokes")
    assert coupling.grid is None and coupling.method == "exact" and coupling.evaluations == 0
    sim.run(steps=3000)
    dem = DEM(sp, ParticleState.from_species(sp, [0], [[0.0, 0.0, 0.0]]), dt=dt)
    model = FluidForceModel(fluid.WATER, drag="schiller-naumann", lift="none", torque="stokes")
    FluidCoupling(still_box(1.0), fluid.UniformFlow((0, 0, 0)), model).attach(dem)
    dem.step(3000)
    v, _ = dem.synchronized_velocities()
    assert np.array_equal(sim.state()["velocity"], v)
    assert coupling.evaluations == 3001                 # at the start, then every step
    vt = terminal_velocity(3.0e-4, 2500.0, fluid.WATER)
    assert -v[0, 2] == pytest.approx(vt, rel=2e-3)


def test_a_uniform_flow_without_a_grid_drags_a_bead_up_to_its_speed():
    """Stokes drag, no gravity: v(t) = U (1 − exp(−t/τ)), τ = ρ_p d²/(18μ), to first
    order in Δt/τ (1e-4 at Δt = τ/4000)."""
    from coupling import Simulation
    sp = [settling_bead(1e-4)]
    tau = sp[0].density * sp[0].diameter**2 / (18 * fluid.WATER.viscosity)
    sim = Simulation(sp, dt=tau / 4000, gravity=(0, 0, 0))
    sim.add_particles("glass", positions=[[0.0, 0.0, 0.0]])
    sim.add_fluid(fluid.WATER, fluid.UniformFlow((0.01, 0.0, 0.0)), drag="stokes", lift="none", torque="none",
                  buoyancy=False)
    for _ in range(3):
        sim.run(steps=4000)
        v = sim.state()["velocity"][0]
        assert v[0] == pytest.approx(0.01 * (1 - math.exp(-sim.time / tau)), rel=1e-4)
        assert v[1] == v[2] == 0.0


def test_a_fluid_added_after_the_start_acts_from_the_next_step():
    from coupling import Simulation
    sim = Simulation([settling_bead()], dt=2e-5)
    sim.add_particles("glass", positions=[[0.0, 0.0, 0.0]])
    sim.run(steps=10)
    falling = sim.state()["velocity"][0, 2]
    assert falling == pytest.approx(-9.81 * 10 * 2e-5, rel=1e-12)      # free fall so far
    coupling = sim.add_fluid("water", lift="none")
    assert coupling.evaluations == 1 and sim.dem.external_forces == [coupling]
    sim.run(steps=10)
    # buoyancy and drag now: it falls more slowly than g
    assert 0 > sim.state()["velocity"][0, 2] - falling > -9.81 * 10 * 2e-5 * (1 - 998.21 / 2500)


BOX_FLOW_CASE = """
name = "box-flow"
time = { step = 1.0e-4, duration = 0.02 }
species = [{name = "glass", diameter = 1e-3, density = 2.5e3, restitution = 0.8, friction = 0.3, normal_stiffness = 5}]
grid = { builder = "box", options = { lower = [-0.01, -0.01, -0.01], upper = [0.01, 0.01, 0.01], shape = [4, 4, 4] } }
fluid = { medium = "water", flow = "uniform", velocity = [0.01, 0, 0], drag = "stokes", lift = "none", torque = "none" }
release = { counts = { glass = 6 }, lower = [-0.005, -0.005, -0.005], upper = [0.005, 0.005, 0.005], seed = 3 }
"""


def test_a_case_file_and_a_script_build_the_same_run():
    """runner.build adds its grid and fluid through Simulation.add_grid/add_fluid: the
    script that makes the same calls runs bit for bit the same."""
    import tomllib

    from coupling import Simulation, build, parse_case, release_in_box
    case = parse_case(tomllib.loads(BOX_FLOW_CASE))
    run = build(case)
    assert run.sim.coupling is run.coupling and run.sim.grid is run.grid
    assert run.coupling.outside == "error" and run.exits is None        # a closed box: nobody may leave
    sim = Simulation(case.species, dt=1e-4)
    sim.add_grid(grids.box((-0.01, -0.01, -0.01), (0.01, 0.01, 0.01), (4, 4, 4)))
    sim.add_state(release_in_box(case.species, [6], [-0.005] * 3, [0.005] * 3, seed=3))
    sim.add_fluid("water", fluid.UniformFlow((0.01, 0.0, 0.0)), drag="stokes", lift="none", torque="none")
    for s in (run.sim, sim):
        s.run(steps=200)
    a, b = run.sim.state(), sim.state()
    assert np.array_equal(a["position"], b["position"]) and np.array_equal(a["velocity"], b["velocity"])
    assert np.all(a["velocity"][:, 0] > 0)               # carried along +x
    assert len(run.sim.walls) == len(sim.walls) == 1     # the box's wall faces


@pytest.mark.parametrize("call, message", [
    (lambda s: s.add_fluid("mercury"), r"fluid = 'mercury' is invalid; allowed: 'air', 'water' or a fluid.Fluid"),
    (lambda s: s.add_fluid("water", "poiseuille"), r"add_fluid: flow = 'poiseuille' is unknown; allowed: 'still'"),
    (lambda s: s.add_fluid("water", drag="newton"), r"unknown drag law 'newton'; valid: 'stokes', 'schiller-naumann'"),
    (lambda s: s.add_fluid("water", torque="magnus"), r"unknown torque law 'magnus'; valid: 'none', 'stokes'"),
    (lambda s: s.add_fluid("water", method="mapped"), r"fluid method 'mapped' interpolates on a grid and there is "
                                                      r"none; allowed: method 'exact'"),
    (lambda s: s.add_fluid("water", method="cubic"), r"fluid method = 'cubic' is unknown; valid: mapped, physical, "
                                                     r"exact"),
    (lambda s: s.add_fluid("water", {"b": np.zeros((2, 2, 2, 3))}),
     r"fluid method 'exact' needs an analytic flow \(with velocity\(x\) and vorticity\(x\)\), not dict"),
    (lambda s: s.add_fluid("water", interval=0), r"fluid interval = 0 is invalid; allowed: an integer >= 1"),
    (lambda s: s.add_grid("pipe"), r"add_grid: grid = str is invalid; allowed: a grids.MultiBlockGrid"),
    (lambda s: s.add_grid(still_box(0.1), walls="yes"), r"add_grid: walls = 'yes' is invalid; allowed: True or False"),
    (lambda s: s.add_grid(still_box(0.1), exit_check_every=0), r"add_grid: exit_check_every = 0 is invalid"),
])
def test_bad_fluid_and_grid_arguments_are_one_clear_line(call, message):
    from coupling import Simulation
    sim = Simulation([settling_bead()], dt=2e-5)
    with pytest.raises(ValueError, match=message) as err:
        call(sim)
    assert "\n" not in str(err.value)
    assert sim.coupling is None and sim.grid is None and sim.walls == []


def test_one_fluid_and_one_grid_and_the_grid_before_the_start():
    from coupling import Simulation
    sim = Simulation([settling_bead()], dt=2e-5)
    sim.add_grid(still_box(0.1))
    sim.add_fluid("air", lift="none")
    with pytest.raises(ValueError, match="add_fluid: this simulation has a fluid already; allowed: one fluid"):
        sim.add_fluid("water")
    with pytest.raises(ValueError, match="add_grid: this simulation has a grid already; allowed: one grid"):
        sim.add_grid(still_box(0.1))
    sim.add_particles("glass", positions=[[0.0, 0.0, 0.0]])
    sim.start()
    assert sim.coupling.method == "mapped" and sim.coupling.evaluations == 1
    with pytest.raises(RuntimeError, match="the grid can only be added before the first step"):
        Simulation([settling_bead()]).start().add_grid(still_box(0.1))


def test_a_script_whose_step_outruns_the_drag_response_is_refused_at_the_start():
    # 5 µm glass in water: the drag's response time ρ_p d²/(18 μ) is about 3.5 µs, so a
    # fluid force held over a 10 µs step overshoots; a case file is refused alike
    from coupling import Simulation, Species

    fine = Species("fine", 5.0e-6, 2500.0, 0.5, 0.3, 1.0e-4)
    for dt, refused in ((1.0e-5, True), (5.0e-8, False)):
        sim = Simulation([fine], walls=[], dt=dt)
        sim.add_particles("fine", [[0.0, 0.0, 0.0]])
        sim.add_fluid("water")
        if refused:
            with pytest.raises(ValueError, match=r"^add_fluid: .*largest allowed step: "):
                sim.run(steps=1)
        else:
            sim.run(steps=10)
            assert sim.step_count == 10
