"""No silent failure: the fluid forces' time-step limit, the run-time guards (a particle
leaving a grid, a speed no case can give), and the counts and messages the run prints."""
import math
import warnings

import numpy as np
import pytest

from conftest import SMALL_BEAD, box_grid, box_release, case_text, species_table, tiny_drum

# The blown-up case as a new user wrote it: 5 um glass beads in still water in a 2 cm
# box, at the step of the drum cases; the drag response time is 3.5 us.
FINE_IN_WATER = case_text("fine-in-water", species_table("fine", "5.0e-6", "2500.0", "0.5", "0.3", "1.0e-4"),
                          box_grid(4), '[fluid]\nmedium = "water"\nflow = "still"\n', box_release("fine", 20),
                          duration="0.01")

TINY_DRUM = tiny_drum(duration="0.002")


@pytest.mark.parametrize("torque, limit, mode", [("dennis-singh-ingham", "2.08e-06", "damping torque"),
                                                 ("none", "6.93e-06", "drag")])
def test_the_blown_up_case_is_refused_before_the_first_step(torque, limit, mode, tmp_path, bfcdem):
    """Refused with the largest allowed step: 2 tau of the fastest fluid law (the
    rotational response rho d^2/(60 mu) when the damping torque acts, else the drag's
    rho d^2/(18 mu) = 3.47 us; water: mu = 1.0016e-3 Pa s)."""
    (tmp_path / "case.toml").write_text(FINE_IN_WATER.replace('flow = "still"', f'flow = "still"\ntorque = "{torque}"'))
    r = bfcdem(tmp_path, "run", "case.toml", "--quiet")
    code, err = r.code, r.errors
    assert code == 2
    assert len(err) == 1 and err[0].startswith(f"bfcdem: error: time.step: time step 1e-05 s is at or beyond "
                                               f"the stability limit of the {mode} on fine"), err
    assert err[0].endswith(f"largest allowed step: {limit} s")
    assert not (tmp_path / "bfcdem-output").exists()


def relax(dt, interval, steps, tau_target=None):
    """One 0.1 mm bead in still water (Stokes drag only, no gravity, no lift, torque or
    buoyancy), started at 1 mm/s; the fluid force held over ``interval`` steps.  Returns
    (tau, the velocity after each hold)."""
    import grids
    from coupling import Simulation, Species
    from coupling.fluid_coupling import FluidCoupling
    from fluid import WATER, UniformFlow
    from particles.fluid_forces import FluidForceModel
    bead = Species("bead", 1e-4, 2500.0, 0.5, 0.3, 1e-6)
    tau = bead.density * bead.diameter**2 / (18 * WATER.viscosity)
    sim = Simulation([bead], dt=dt, gravity=(0, 0, 0))
    sim.add_particles("bead", positions=[[0, 0, 0]], velocities=[[1e-3, 0, 0]])
    sim.start()
    grid = grids.builders.box((-1, -1, -1), (1, 1, 1), (2, 2, 2))
    model = FluidForceModel(WATER, drag="stokes", lift="none", torque="none", buoyancy=False)
    FluidCoupling(grid, UniformFlow((0, 0, 0)), model, interval=interval).attach(sim.dem)
    v = []
    for _ in range(steps):
        sim.run(steps=interval)
        v.append(sim.dem.state.velocity[0, 0])      # the integrator's velocity after each hold
    return tau, np.array(v)


@pytest.mark.parametrize("fraction", [0.98, 1.02])
def test_holding_the_drag_is_stable_just_below_twice_tau_and_not_above(fraction):
    """Closed form: over a hold h = interval * dt the slip is multiplied by 1 - h/tau,
    measured to round-off; |1 - h/tau| < 1 (stable) exactly while h < 2 tau, and the
    check refuses h >= 2 tau."""
    from particles.timestep import FluidMode, FluidTimeStepError, check_fluid_time_step
    interval = 10
    tau, _ = relax(1e-6, 1, 1)
    dt = fraction * 2 * tau / interval
    _, v = relax(dt, interval, 40)
    factor = 1 - interval * dt / tau
    assert np.allclose(v[1:] / v[:-1], factor, rtol=1e-9, atol=0)
    growth = abs(v[-1] / v[0])
    if fraction < 1:
        assert growth < 0.5          # decays (slowly: |factor| = 0.96)
    else:
        assert growth > 1.5          # grows
    mode = FluidMode("drag on bead", tau, 0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if fraction < 1:
            check_fluid_time_step([mode], dt, interval)
        else:
            with pytest.raises(FluidTimeStepError, match=rf"largest allowed interval: {interval - 1} steps"):
                check_fluid_time_step([mode], dt, interval)


def test_a_hold_of_a_third_of_tau_warns_by_how_much():
    from particles.timestep import CouplingAccuracyWarning, FluidMode, check_fluid_time_step
    tau = 1e-3
    with pytest.warns(CouplingAccuracyWarning) as record:
        check_fluid_time_step([FluidMode("drag on bead", tau, 0.0)], tau / 30, 10)
    effective = -(tau / 3) / math.log(1 - 1 / 3)
    assert f"response time of {effective:.3g} s instead of 0.001 s ({100 * (effective / tau - 1):+.0f} %)" \
        in str(record[0].message)


@pytest.mark.parametrize("law, re", [("schiller-naumann", 0.5), ("schiller-naumann", 200.0),
                                     ("schiller-naumann", 3000.0), ("stokes", 50.0)])
def test_drag_slope_is_the_derivative_of_f_times_re(law, re):
    from particles.fluid_forces import schiller_naumann_drag_factor, stokes_drag_factor
    from particles.timestep import drag_slope
    f = stokes_drag_factor if law == "stokes" else schiller_naumann_drag_factor
    h = 1e-6 * re
    numeric = ((re + h) * f(re + h) - (re - h) * f(re - h)) / (2 * h)
    assert drag_slope(law, re) == pytest.approx(numeric, rel=1e-6)


def test_torque_slope_is_the_derivative_of_h_times_re():
    from particles.fluid_forces import dennis_singh_ingham_torque_factor as h_of
    from particles.timestep import torque_slope
    for re in (10.0, 100.0, 900.0):
        d = 1e-6 * re
        numeric = ((re + d) * h_of(re + d) - (re - d) * h_of(re - d)) / (2 * d)
        assert torque_slope("dennis-singh-ingham", re) == pytest.approx(numeric, rel=1e-6)


def test_the_built_in_drum_cases_pass_the_fluid_check_without_a_warning():
    """Millimetre grains in air: tau is seconds, the hold 50 steps of 10 us."""
    from coupling.case import load_case
    from coupling.fluid_coupling import FluidCoupling, check_coupling_step
    from coupling.runner import _slip_scales, flow_of, fluid_of, make_grid
    from particles.fluid_forces import FluidForceModel

    class Dem:
        dt = 1e-5
    for name in ("drum-case1", "drum-case2"):
        case = load_case(name)
        grid = make_grid(case)
        medium = fluid_of(case.fluid)
        model = FluidForceModel(medium, case.fluid["drag"], case.fluid["lift"], case.fluid["torque"])
        coupling = FluidCoupling(grid, flow_of(case.fluid, grid, medium), model)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_coupling_step(case, coupling, Dem, _slip_scales(case, grid, coupling))


ESCAPE = case_text("escape", SMALL_BEAD, box_grid(2), "walls = false\n",
                   "[release]\ncounts = { s = 1 }\nlower = [-0.001, -0.001, 0.0]\nupper = [0.001, 0.001, 0.001]\n"
                   "velocity = [0.0, 0.0, -2.0]\n", duration="0.01", gravity="[0.0, 0.0, 0.0]")


@pytest.mark.parametrize("fluid, step", [("", 600), ('[fluid]\nmedium = "air"\n', 550)])
def test_a_particle_leaving_a_grid_case_stops_the_run_with_a_failed_checkpoint(fluid, step, tmp_path, bfcdem):
    """The grid does not bound the particles (walls = false) and nothing else holds the
    bead thrown down at 2 m/s: it leaves through the box's floor after about 560 steps.
    Without a fluid the check runs every 100 steps; with one, the coupling finds it at
    its next evaluation (every 50 steps here)."""
    from coupling.checkpoint import read_checkpoint
    (tmp_path / "case.toml").write_text(ESCAPE.replace("[release]", fluid + "[release]"))
    r = bfcdem(tmp_path, "run", "case.toml", "--out", "out", "--quiet")
    code, err = r.code, r.errors
    assert code == 1
    assert len(err) == 1 and err[0].startswith(f"bfcdem: error: step {step}: particle id 0 at ["), err
    assert "has left the grid, not through an inlet or outlet" in err[0]
    failed = read_checkpoint(tmp_path / "out" / "checkpoint-failed.npz")
    assert failed["meta"]["step"] == step
    assert failed["particle_position"][0, 2] < -0.01


def test_a_case_whose_particles_would_cross_a_diameter_in_a_step_is_refused(tmp_path, bfcdem):
    (tmp_path / "case.toml").write_text(ESCAPE.replace("velocity = [0.0, 0.0, -2.0]", "velocity = [0.0, 0.0, -230.0]"))
    r = bfcdem(tmp_path, "run", "case.toml", "--quiet")
    code, err = r.code, r.errors
    assert code == 2
    assert err == ["bfcdem: error: time.step: at the fastest speed this case can give a particle, 230 m/s (release "
                   "230), it travels 0.0023 m in a step of 1e-05 s, more than 10% of the smallest diameter (0.001 m), "
                   "and can pass through a particle or a wall unseen; largest allowed step: 4.35e-07 s"]


def test_an_exit_through_an_outlet_is_not_an_escape():
    """Beyond the outlet of a pipe (near it): an exit; beyond its wall, or far from any
    opening: an escape."""
    import grids
    from coupling.transport import ExitRecorder
    pipe = grids.builders.pipe(radius=0.01, length=0.1, cells_around=8, cells_radial=2, cells_axial=4)
    rec = ExitRecorder(grids.ParticleSampler(pipe), check_time=1e-3)
    points = np.array([[0.1005, 0.0, 0.0], [-0.0005, 0.002, 0.0], [0.05, 0.0, -0.0105], [0.2, 0.0, 0.0]])
    got = rec._through_opening(points, np.full(4, 5e-4), np.full(4, 0.1))
    assert got.tolist() == [True, True, False, False]


def test_a_speed_no_case_can_give_stops_the_run():
    from coupling import Drum, Simulation, Species
    from coupling.guards import RunStopped, SpeedGuard
    sim = Simulation([Species("s", 2e-3, 1000.0, 0.5, 0.3, 1e4)], walls=[Drum(0.05, 0.09)], dt=1e-6)
    sim.add_particles("s", positions=[[0, 0, 0], [0.01, 0, 0]])
    sim.every(10, SpeedGuard(50.0, "test"))
    sim.run(steps=20)
    sim.dem.state.velocity[1] = [0.0, 60.0, 0.0]
    with pytest.raises(RunStopped, match=r"step 30: particle id 1 at \[.*\] moves at 60 m/s, beyond the 50 m/s"):
        sim.run(steps=10)


def test_the_speed_bound_of_the_default_drum():
    """Rim 0.146 m/s, a free fall across the drum's box, the recoil of a 1 % overlap:
    the bound is ten times their sum, far below a blown-up particle's thousands of m/s."""
    from coupling.case import load_case
    from coupling.runner import build
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run = build(load_case("drum-default"))
    guard = [cb for _, cb in run.sim._observers if type(cb).__name__ == "SpeedGuard"][0]
    assert 20 < guard.bound < 60
    assert "walls 0.146" in guard.why


def test_a_sparse_bed_gets_coarser_cells_not_a_grid_beyond_memory():
    """Two 5 um beads 2 cm apart: a grid of 11.5 um cells would have 5e8 cells."""
    from particles.neighbours import MIN_CELL_CAP, CellGrids, brute_force_pairs, build_half_list, list_pairs
    pos = np.array([[0.0, 0.0, 0.0], [0.02, 0.02, 0.02], [0.02, 0.02, 0.020006]])
    radius = np.full(3, 2.5e-6)
    grids_ = CellGrids(pos, radius, 1.5e-6)
    assert grids_.dims.prod() <= MIN_CELL_CAP
    row_start, neighbour, _ = build_half_list(pos, radius, 1.5e-6)
    assert list_pairs(row_start, neighbour).tolist() == brute_force_pairs(pos, radius, 1.5e-6).tolist() == [[1, 2]]


def test_the_progress_bar_and_the_log_line_show_the_same_contacts(tmp_path, bfcdem):
    """At the last step both print the contacts in force: pairs plus wall contacts."""
    import re
    (tmp_path / "case.toml").write_text(tiny_drum("[output]\nlog_interval = 0.3\n", duration="0.3"))
    r = bfcdem(tmp_path, "run", "case.toml", "--out", "out")
    assert r.code == 0
    err = r.err.replace("\r", "\n")
    logged = [int(m) for m in re.findall(r"kinetic energy \S+ J, (\d+) contacts", err)]
    shown = [int(m) for m in re.findall(r"t=0.300 s, (\d+) contacts", err)]
    assert logged and shown and shown[-1] == logged[-1] > 20      # a bed resting on the wall


def test_contact_count_is_pairs_plus_wall_contacts():
    from coupling import Drum, Simulation, Species, fill_drum
    sp = [Species("N3", 3.3e-3, 1140.0, 0.77, 0.4, 5e4)]
    drum = Drum(0.05, 0.03)
    sim = Simulation(sp, walls=[drum], dt=1e-5)
    sim.add_state(fill_drum(drum, sp, [60]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim.run(steps=20000)
    dem = sim.dem
    assert dem.n_contacts > 0 and dem.n_wall_contacts > 0
    assert dem.contact_count() == dem.n_contacts + dem.n_wall_contacts


def test_np_beyond_the_cores_warns_once(tmp_path, monkeypatch, bfcdem):
    import os

    import coupling.cli as cli
    cores = len(os.sched_getaffinity(0))
    (tmp_path / "case.toml").write_text(TINY_DRUM + f"[parallel]\nsub_blocks = {cores + 1}\n")
    monkeypatch.setattr(cli, "launch", lambda argv, n: 0)
    r = bfcdem(tmp_path, "run", "case.toml", "--np", str(cores + 1), "--quiet")
    assert r.code == 0
    err = r.err.strip().splitlines()
    assert err == [f"bfcdem: warning: --np {cores + 1} is more than the {cores} cores of this machine: the ranks "
                   f"take turns on the cores and wait for each other every step, so the run will be many times "
                   f"slower than on {cores} rank{'s' if cores > 1 else ''}"]
