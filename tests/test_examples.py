"""The examples run, and give what they say."""
import ast
import importlib
import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from coupling.output import read_snapshot

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SCRIPTS = ("two_spheres", "drum_fill", "pipe_settling", "stl_drum")
#: bfcdem's packages: a script may import from them only the names their __init__ exports
PACKAGES = ("coupling", "fluid", "grids", "particles")


def load(name: str):
    """The example script as a module (its ``main`` not yet run)."""
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def bfcdem_imports(path: Path) -> list[tuple[str, str | None]]:
    """(module, name) of every import of a bfcdem package in the script (name None for ``import m``)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [(alias.name, None) for alias in node.names if alias.name.split(".")[0] in PACKAGES]
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] in PACKAGES:
            found += [(node.module, alias.name) for alias in node.names]
    return found


@pytest.mark.parametrize("name", SCRIPTS)
def test_the_scripts_use_only_the_public_names(name):
    imports = bfcdem_imports(EXAMPLES / f"{name}.py")
    assert imports, "the example imports nothing of bfcdem"
    for module, imported in imports:
        assert module in PACKAGES, f"{name}.py imports the submodule {module}"
        if imported is not None:
            assert imported in importlib.import_module(module).__all__, f"{name}.py imports {module}.{imported}"


def test_the_import_check_catches_a_private_name(tmp_path):
    script = tmp_path / "private.py"
    script.write_text("import numpy\nfrom coupling.fluid_coupling import FluidCoupling\nimport grids.sampling\n")
    assert bfcdem_imports(script) == [("coupling.fluid_coupling", "FluidCoupling"), ("grids.sampling", None)]


def test_two_spheres_bounce_back_with_the_restitution_and_keep_their_momentum():
    result = load("two_spheres").main()
    # the contact's damping is solved for e (clipped linear law): 1,000 steps per contact
    assert result["restitution"] == pytest.approx(0.8, rel=1e-3)
    assert result["momentum after"] == pytest.approx(result["momentum before"], rel=1e-12)
    assert result["contacts after"] == 0


def test_two_spheres_prints_its_result_as_a_script():
    r = subprocess.run([sys.executable, str(EXAMPLES / "two_spheres.py")], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("restitution 0.800")


def test_the_drum_fill_keeps_every_sphere_and_rolls_at_the_angle_of_repose():
    example = load("drum_fill")
    result = example.main()
    assert result["particles"] == result["inside"] == example.COUNT == 1200
    # a sphere pressed on a wall by the bed's weight overlaps it by far less than 1 %
    assert result["deepest wall overlap"] < 0.01
    assert len(result["angles"]) == 21 and np.all(np.isfinite(result["angles"]))
    # rolling regime (Fr = 0.02): the surface lies near the bed's macroscopic friction
    # angle, atan(0.35..0.6) for spheres of particle friction 0.4 in DEM and experiments
    # (about 20-30 deg), a little steeper in a small drum; not a heap at rest (< 18 deg
    # would be a frictionless-like slide) nor a cascading one (> 35 deg)
    assert 18.0 < result["mean angle"] < 35.0
    assert result["angle spread"] < 6.0


def schiller_naumann_terminal_velocity(species, medium, g=9.81):
    """Root of (ρ_p − ρ_f) V g = 3π μ d (1 + 0.15 Re^0.687) v."""
    d = species.diameter
    weight = (species.density - medium.density) * math.pi / 6 * d**3 * g
    def drag(v):
        reynolds = medium.density * d * v / medium.viscosity
        return 3 * math.pi * medium.viscosity * d * v * (1 + 0.15 * reynolds**0.687)
    return brentq(lambda v: drag(v) - weight, 1e-9, 10.0, xtol=1e-15)


def test_pipe_settling_beads_slip_at_the_terminal_velocity_and_ride_the_flow():
    import fluid
    example = load("pipe_settling")
    result = example.main()
    vt = schiller_naumann_terminal_velocity(example.GLASS, fluid.WATER)
    assert 0.02 < vt < 0.025 and 4 < fluid.WATER.density * 2e-4 * vt / fluid.WATER.viscosity < 5   # Re_p
    beads = result["beads"]
    assert sorted(beads) == [1, 2]                  # the centre bead has left through the outlet
    for pid, bead in beads.items():
        r = example.RELEASE_RADII[pid] * example.RADIUS
        assert bead["radius"] == pytest.approx(r, rel=1e-9)       # no force across the pipe
        flow = 2 * example.MEAN_VELOCITY * (1 - (r / example.RADIUS) ** 2)
        assert bead["flow speed"] == pytest.approx(flow, rel=1e-12)
        # terminal: the slip is v_t (steady, so the held drag makes no error)
        assert bead["slip"] == pytest.approx(vt, rel=1e-4)
        # carried with the flow at its radius, less v_t, from 0.05 s (12 response times) on
        assert bead["rise speed"] == pytest.approx(flow - vt, rel=1e-3)
    assert beads[1]["rise speed"] > 0 > beads[2]["rise speed"]
    # the centre bead rises at 2 U - v_t from L/2 to the outlet (plus about one response
    # time to catch up with the flow from rest, and up to one exit check of 1 ms)
    [exit_] = result["exits"]
    assert exit_["id"] == 0 and exit_["x"] > example.LENGTH
    rise_time = 0.5 * example.LENGTH / (2 * example.MEAN_VELOCITY - vt)
    assert rise_time < exit_["time"] < rise_time + 0.01
    # beyond the outlet no fluid acts: it falls freely until the exit check takes it out
    g_check = 9.81 * example.TIME_STEP * 100
    assert 2 * example.MEAN_VELOCITY - vt - g_check - 1e-12 < exit_["speed"] < 2 * example.MEAN_VELOCITY - vt
    assert result["particles left"] == 2


def test_bend_transport_carries_the_beads_round_the_bend(tmp_path):
    out = tmp_path / "bend"
    r = subprocess.run([sys.executable, "-m", "coupling.cli", "run", str(EXAMPLES / "bend_transport.toml"),
                        "--out", str(out), "--steps", "30000", "--quiet"],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    snaps = sorted(out.glob("particles_*.vtu"))
    first, last = read_snapshot(snaps[0]), read_snapshot(snaps[-1])
    assert len(first["id"]) == 30
    # 0.3 s in a 0.08 m/s mean flow along +y: every bead has been carried downstream
    start = dict(zip(first["id"], first["position"], strict=True))
    moved = np.array([p[1] - start[i][1] for i, p in zip(last["id"], last["position"], strict=True)])
    assert len(moved) + sum(1 for _ in open(out / "exits.csv")) - 1 == 30     # none lost
    assert np.all(moved > 5e-3)
    # the beads stay inside the pipe: the centreline of the inlet leg is x = 0.03, z = 0
    radial = np.hypot(last["position"][:, 0] - 0.03, last["position"][:, 2])
    in_leg = last["position"][:, 1] < 0
    assert np.all(radial[in_leg] <= 0.01)
    assert (out / "trajectories.png").stat().st_size > 10000
    assert (out / "grid.vtu").exists()


def test_the_stl_drum_holds_the_bed_as_the_analytic_drum_does(tmp_path):
    """The drum written as an STL file and read back as a mesh wall turning with its
    surface holds every sphere, and the settled bed sits where the analytic drum's does
    (its centroid within half a diameter, its height spread within a quarter)."""
    result = load("stl_drum").main(tmp_path)
    assert (tmp_path / "drum.stl").stat().st_size == 84 + 50 * (2 * 96 * 8 + 2 * 96)   # binary STL
    d = 2.0e-3
    assert result["stl"]["inside"] == result["analytic"]["inside"] == 400
    assert np.linalg.norm(result["stl"]["centroid"] - result["analytic"]["centroid"]) < 0.5 * d
    assert abs(result["stl"]["spread"][2] - result["analytic"]["spread"][2]) < 0.25 * d
    assert result["analytic"]["centroid"][2] < -0.012          # settled at the bottom (R = 20 mm)
