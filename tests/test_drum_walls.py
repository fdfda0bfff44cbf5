"""The paper's drum walls: the drum grid's wall faces instead of the analytic cylinder
(``[drum] walls = "grid"``), checked for consistency with the [grid] and run."""
import tomllib
from importlib import resources

import numpy as np
import pytest

from coupling.case import CaseError, parse_case
from coupling.cli import main
from particles.walls import Drum, Triangles


def case1(**drum):
    data = tomllib.loads(resources.files("coupling").joinpath("cases", "drum-case1.toml").read_text())
    data["drum"].update(drum)
    return data


def test_grid_walls_replace_the_analytic_drum():
    data = case1(walls="grid")
    data["grid"]["walls"] = True
    case = parse_case(data)
    assert case.drum_walls == "grid"
    assert not any(isinstance(w, Drum) for w in case.walls)
    from coupling.runner import build
    run = build(case)
    walls = run.sim.walls
    assert len(walls) == 1 and isinstance(walls[0], Triangles)
    # 24 facets around, 24 cells along; the two end walls are the O-grid's end faces
    assert len(walls[0].vertices) > 2 * 24 * 24
    # the facets turn with the drum: surface velocity omega x r about the x axis
    assert np.allclose(walls[0].angular_velocity[:, 0], 2 * np.pi * 0.93)


@pytest.mark.parametrize("drum, grid, message", [
    ({}, {"walls": True}, "give [grid] walls = false"),
    ({"walls": "grid"}, {"walls": False}, "needs a [grid] with builder = \"drum\" and its walls on"),
    ({"walls": "grid", "diameter": 0.06}, {"walls": True}, "grid.options.diameter = 0.05 is invalid"),
    ({"walls": "grid", "revolutions_per_second": 0.5}, {"walls": True}, "grid.options.angular_velocity"),
    ({"walls": "mesh"}, {}, "drum.walls = 'mesh' is unknown; valid: analytic, grid"),
])
def test_inconsistent_drum_walls_are_refused(drum, grid, message):
    data = case1(**drum)
    data["grid"].update(grid)
    with pytest.raises(CaseError, match=message.replace("[", r"\[").replace("]", r"\]").replace(".", r"\.")):
        parse_case(data)


def test_a_run_against_the_grid_walls_keeps_the_bed_inside(tmp_path):
    import tomli_w
    data = case1(walls="grid")
    data["grid"]["walls"] = True
    path = tmp_path / "grid-walls.toml"
    path.write_text(tomli_w.dumps(data))
    out = tmp_path / "run"
    assert main(["run", str(path), "--steps", "20000", "--out", str(out), "--quiet"]) == 0
    from coupling.samples import read_samples
    s = read_samples(out)
    rho = np.hypot(s.position[-1, :, 1], s.position[-1, :, 2])
    # inside the inscribed polygon (apothem 25 cos 7.5 deg = 24.79 mm), resting on it
    assert np.all(rho + s.radius <= 0.025 * np.cos(np.pi / 24) + 2e-4)
    assert np.median(rho + s.radius) > 0.0235
