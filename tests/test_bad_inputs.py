"""Bad input: one line naming the key, the value and what is allowed; exit code 2; no
traceback; no output written.  ``python tests/test_bad_inputs.py`` prints the table of
docs/bad_inputs.md from these cases."""
import sys

import pytest

from conftest import folder_digest, run_in_process, tiny_drum

BASE = tiny_drum()

# (what is wrong, (old, new) edit of BASE, the start of the message)
CASES = [
    ("unknown top-level table", ("[fill]", "[fil]"), "case.toml: unknown key 'fil' (did you mean 'fill'?)"),
    ("misspelt key", ("step = 1.0e-5", "stepp = 1.0e-5"), "time: unknown key 'stepp' (did you mean 'step'?)"),
    ("negative time step", ("step = 1.0e-5", "step = -1e-5"), "time.step = -1e-05 is invalid; allowed: a number > 0"),
    ("time step as text", ("step = 1.0e-5", 'step = "small"'), "time.step = 'small' is invalid; allowed: a number"),
    ("time step beyond the stability limit", ("step = 1.0e-5", "step = 1.0e-3"),
     "time.step: time step 0.001 s is at or beyond the stability limit"),
    ("both duration and revolutions", ("duration = 0.001", "duration = 0.001\nrevolutions = 2"),
     "time: give duration or revolutions, not both"),
    ("no duration", ("duration = 0.001", ""), "time: missing key 'duration' (or 'revolutions')"),
    ("gravity of two components", ("duration = 0.001", "duration = 0.001\ngravity = [0, -9.81]"),
     "time.gravity = [0, -9.81] is invalid; allowed: a list of 3 numbers"),
    ("species without a density", ("density = 1140.0\n", ""), "species[0]: missing key 'density'"),
    ("zero diameter", ("diameter = 3.3e-3", "diameter = 0.0"),
     "species 'N3': diameter = 0.0 is invalid; allowed: a finite number > 0 (metres)"),
    ("negative density", ("density = 1140.0", "density = -1140.0"),
     "species 'N3': density = -1140.0 is invalid; allowed: a finite number > 0"),
    ("restitution of zero", ("restitution = 0.77", "restitution = 0.0"),
     "species 'N3': restitution = 0.0 is invalid; allowed: 0 < e <= 1"),
    ("restitution above one", ("restitution = 0.77", "restitution = 1.2"),
     "species 'N3': restitution = 1.2 is invalid; allowed: 0 < e <= 1"),
    ("negative friction", ("friction = 0.4", "friction = -0.1"),
     "species 'N3': friction = -0.1 is invalid; allowed: a finite number >= 0"),
    ("zero stiffness", ("normal_stiffness = 5.0e4", "normal_stiffness = 0.0"),
     "species 'N3': normal_stiffness = 0.0 is invalid; allowed: a finite number > 0 (N/m)"),
    ("wall restitution above one", ("friction = 0.4", "friction = 0.4\nwall_restitution = 2.0"),
     "species 'N3': wall_restitution = 2.0 is invalid; allowed: 0 < e <= 1"),
    ("negative rolling friction", ("friction = 0.4", "friction = 0.4\nrolling_friction = -0.01"),
     "species 'N3': rolling_friction = -0.01 is invalid; allowed: a finite number >= 0"),
    ("unknown species key", ("friction = 0.4", "friction = 0.4\ncolour = 'red'"),
     "species[0]: unknown key 'colour'"),
    ("unknown drum key", ("length = 0.03", "length = 0.03\nradius = 0.025"), "drum: unknown key 'radius'"),
    ("negative drum diameter", ("diameter = 0.05", "diameter = -0.05"),
     "drum.diameter = -0.05 is invalid; allowed: a number > 0"),
    ("zero Verlet skin", ("[fill]", "[neighbours]\nskin = 0.0\n[fill]"),
     "neighbours.skin = 0.0 is invalid; allowed: a number > 0"),
    ("unknown contact law", ("[fill]", '[contact]\nlaw = "hooke"\n[fill]'),
     "contact.law = 'hooke' is unknown; valid: linear, hertz-mindlin"),
    ("unknown wall contact law", ("[fill]", '[contact]\nwall_law = "hertz"\n[fill]'),
     "contact.wall_law = 'hertz' is unknown; valid: linear, hertz-mindlin"),
    ("hertz-mindlin without elastic constants", ("[fill]", '[contact]\nlaw = "hertz-mindlin"\n[fill]'),
     "contact: species 'N3': youngs_modulus and poisson_ratio are needed by the hertz-mindlin law; allowed:"),
    ("hertz-mindlin walls without their material",
     ("normal_stiffness = 5.0e4", "youngs_modulus = 1e9\npoisson_ratio = 0.3\n[contact]\nlaw = 'hertz-mindlin'"),
     "contact: species 'N3' against the walls: the hertz-mindlin wall law needs the walls' material; allowed:"),
    ("Poisson's ratio above one half", ("friction = 0.4", "friction = 0.4\nyoungs_modulus = 1e9\npoisson_ratio = 0.7"),
     "species 'N3': poisson_ratio = 0.7 is invalid; allowed: -1 < nu <= 0.5"),
    ("no stiffness of either law", ("normal_stiffness = 5.0e4", ""),
     "species 'N3': no stiffness; allowed: normal_stiffness (the linear law) or youngs_modulus and poisson_ratio"),
    ("restitution below the Hertz damping's range",
     ("normal_stiffness = 5.0e4", "youngs_modulus = 1e9\npoisson_ratio = 0.3\nwall_restitution = 0.005\n[contact]\n"
      "law = 'hertz-mindlin'\nwall = { youngs_modulus = 1e9, poisson_ratio = 0.3 }"),
     "contact: species 'N3' against the walls: restitution = 0.005 is invalid for the hertz-mindlin law; allowed: "
     "0.01 <= e <= 1"),
    ("a pair law naming an unknown species",
     ("[fill]", '[contact]\npairs = [{ species = ["N3", "X3"], law = "linear" }]\n[fill]'),
     "contact.pairs[0].species = ['N3', 'X3'] is invalid; allowed: two of the species' names (N3)"),
    ("negative impact speed", ("[fill]", "[contact]\nimpact_speed = -1.0\n[fill]"),
     "contact.impact_speed = -1.0 is invalid; allowed: a number > 0"),
    ("fill of an unknown species", ("counts = { N3 = 40 }", "counts = { N4 = 40 }"),
     "fill.counts: unknown key 'N4' (did you mean 'N3'?)"),
    ("negative count", ("counts = { N3 = 40 }", "counts = { N3 = -4 }"),
     "fill.counts.N3 = -4 is invalid; allowed: an integer >= 0"),
    ("unknown fill method", ("[fill]", '[fill]\nmethod = "poured"'),
     "fill.method = 'poured' is unknown; valid: lattice, random"),
    ("unknown arrangement", ("[fill]", '[fill]\narrangement = "striped"'),
     "fill.arrangement = 'striped' is unknown; valid: mixed, axial, sided, layered"),
    ("more particles than fit", ("counts = { N3 = 40 }", "counts = { N3 = 400000 }"),
     "fill: the drum holds only"),
    ("no particles given", ("[fill]\ncounts = { N3 = 40 }\n", ""),
     "give the particles by a [fill] of the drum or a [release] in a box, one of the two"),
    ("zero snapshots", ("[fill]", "[output]\nsnapshots = 0\n[fill]"),
     "output.snapshots = 0 is invalid; allowed: an integer > 0"),
    ("zero sub-blocks", ("[fill]", "[parallel]\nsub_blocks = 0\n[fill]"),
     "parallel.sub_blocks = 0 is invalid; allowed: an integer >= 1"),
    ("balance as text", ("[fill]", '[parallel]\nbalance = "yes"\n[fill]'),
     "parallel.balance = 'yes' is invalid; allowed: true or false"),
    ("unknown grid builder", ("[fill]", '[grid]\nbuilder = "sphere"\n[fill]'),
     "grid.builder = 'sphere' is unknown; valid: box, drum, pipe, pipe_bend, t_junction"),
    ("unknown grid option", ("[fill]", '[grid]\nbuilder = "drum"\noptions = { cells = 8 }\n[fill]'),
     "grid.options (drum): unknown key 'cells'"),
    ("unknown fluid", ("[fill]", '[grid]\nbuilder = "drum"\n[fluid]\nmedium = "oil"\n[fill]'),
     "fluid.medium = 'oil' is unknown; valid: air, water"),
    ("unknown drag law", ("[fill]", '[grid]\nbuilder = "drum"\n[fluid]\nmedium = "air"\ndrag = "magic"\n[fill]'),
     "fluid: unknown drag law 'magic'; valid: 'stokes', 'schiller-naumann'"),
    ("unknown flow", ("[fill]", '[grid]\nbuilder = "drum"\n[fluid]\nmedium = "air"\nflow = "vortex"\n[fill]'),
     "fluid.flow = 'vortex' is unknown; valid: still, uniform, solid-body, stokes, navier-stokes, file"),
    ("a grid with folded cells",
     ("[fill]", '[grid]\nbuilder = "box"\noptions = { lower = [-0.03, -0.03, -0.03], upper = [0.03, 0.03, -0.05] }\n'
      '[fill]'),
     "grid: block 'box': cell (0, 0, 0) is folded or degenerate"),
    ("fluid without a grid", ("[fill]", '[fluid]\nmedium = "air"\n[fill]'), "fluid needs a [grid] to live on"),
    ("analysis without samples", ("[fill]", "[analysis]\naverage_from = 5.0\n[fill]"),
     "analysis needs [output] sample_interval: the analysis works on position samples"),
    ("unknown analysis key", ("[fill]", "[output]\nsample_interval = 0.01\n[analysis]\nmap_size = 0.005\n[fill]"),
     "analysis: unknown key 'map_size' (did you mean 'map_cell'?)"),
    ("negative map cell", ("[fill]", "[output]\nsample_interval = 0.01\n[analysis]\nmap_cell = -0.0025\n[fill]"),
     "analysis.map_cell = -0.0025 is invalid; allowed: a number > 0"),
    ("averaging window that ends before it starts",
     ("[fill]", "[output]\nsample_interval = 0.01\n[analysis]\naverage_from = 20.0\naverage_to = 10.0\n[fill]"),
     "analysis.average_to = 10 is invalid; allowed: a time after analysis.average_from = 20 s"),
    ("top-view times as one number",
     ("[fill]", "[output]\nsample_interval = 0.01\n[analysis]\nsnapshot_times = 5.0\n[fill]"),
     "analysis.snapshot_times = 5.0 is invalid; allowed: a non-empty list of numbers"),
    ("not TOML at all", ("name = \"tiny\"", "name = tiny"), "case.toml: not valid TOML:"),
    ("a zero vector for the drum axis", ("length = 0.03", "length = 0.03\naxis = [0, 0, 0]"),
     "drum.axis = [0, 0, 0] is invalid; allowed: a direction, 3 numbers whose squares add up to a finite number > 0"),
    ("a zero vector for a plane normal",
     ("[fill]", '[[walls]]\ntype = "plane"\npoint = [0, 0, -0.02]\nnormal = [0, 0, 0]\n[fill]'),
     "walls[0].normal = [0, 0, 0] is invalid; allowed: a direction, 3 numbers whose squares add up to a finite "
     "number > 0"),
    ("analysis cells too small for memory",
     ("[fill]", "[output]\nsample_interval = 0.01\n[analysis]\nmap_cell = 1e-6\n[fill]"),
     "analysis.map_cell = 1e-06 is invalid: 1.5e+09 cells over the drum; allowed: at most 1e+07"),
    ("Lacey bins smaller than a particle",
     ("[fill]", "[output]\nsample_interval = 0.01\n[analysis]\nlacey_cell = 1e-3\n[fill]"),
     "analysis.lacey_cell = 0.001 is invalid; allowed: at least 0.00191 m (the smallest diameter / sqrt 3"),
    ("a Verlet skin of many diameters", ("[fill]", "[neighbours]\nskin = 1.0\n[fill]"),
     "neighbours.skin = 1.0 is invalid; allowed: a number > 0 and at most 10 of the largest diameters (0.033 m)"),
    ("a restitution too small to solve the damping for", ("restitution = 0.77", "restitution = 1e-9"),
     "species 'N3': restitution = 1e-09 is invalid; allowed: e >= 1e-06 (a damping ratio of at most 500)"),
    ("a stiffness that gives no finite contact period", ("normal_stiffness = 5.0e4", "normal_stiffness = 1e-320"),
     "species: the N3-N3 normal contact has no finite period"),
    ("a fluid in which the drag has no finite response time",
     ("[fill]", '[grid]\nbuilder = "drum"\nwalls = false\n[fluid]\ndensity = 1e300\nviscosity = 1e-300\n[fill]'),
     "fluid: the drag on N3 has no finite response time"),
    ("a negative seed", ("[fill]", "[fill]\nseed = -1"), "fill.seed = -1 is invalid; allowed: an integer >= 0"),
    ("a negative lattice gap", ("[fill]", "[fill]\ngap = -0.5"), "fill.gap = -0.5 is invalid; allowed: a number >= 0"),
    ("a drum given in millimetres", ("diameter = 0.05", "diameter = 50"),
     "fill: the lattice over the drum (drum.diameter = 50 m, drum.length = 0.03 m) would have 1.79e+09 sites"),
    ("a random fill of too many particles",
     ("[fill]\ncounts = { N3 = 40 }", '[fill]\nmethod = "random"\ncounts = { N3 = 40000 }'),
     "fill: method 'random' places at most 20000 particles and fill.counts asks for 40000"),
    ("a duration of 1e295 s", ("duration = 0.001", "duration = 1e295"),
     "time.duration = 1e+295 is invalid: 1e+300 steps of time.step = 1e-05 s; allowed: at most 1e+10 steps"),
    ("particles released behind a wall",
     ("[fill]\ncounts = { N3 = 40 }", '[[walls]]\ntype = "plane"\npoint = [0, 0, 0]\nnormal = [0, 0, 1]\n'
      '[release]\ncounts = { N3 = 4 }\nlower = [-0.01, -0.01, -0.01]\nupper = [0.01, 0.01, -0.004]'),
     "particle 0 at ["),
    ("a release box with no room", ("[fill]\ncounts = { N3 = 40 }",
                                    '[release]\ncounts = { N3 = 2 }\nlower = [0, 0, 0]\nupper = [0.004, 0.004, 0.004]'),
     "release: no room for another 'N3' particle in the box"),
    ("a grid of too many cells",
     ("[fill]", '[grid]\nbuilder = "box"\noptions = { shape = [100000, 100000, 100000] }\n[fill]'),
     "grid.options: the integer options of box multiply to 1e+15 cells; allowed: at most 1e+07"),
    ("a cell count as a fraction", ("[fill]", '[grid]\nbuilder = "drum"\noptions = { cells_around = 24.5 }\n[fill]'),
     "grid.options.cells_around = 24.5 is invalid; allowed: an integer"),
    ("a flow file that is missing",
     ("[fill]", '[grid]\nbuilder = "drum"\nwalls = false\n[fluid]\nmedium = "air"\nflow = "file"\nfile = "flow.vtu"\n'
      '[fill]'),
     "fluid.file = 'flow.vtu' is not a readable file; allowed: a velocity field that meshio reads"),
    ("a flow file that is not a velocity field",
     ("[fill]", '[grid]\nbuilder = "drum"\nwalls = false\n[fluid]\nmedium = "air"\nflow = "file"\n'
      'file = "case.toml"\n[fill]'),
     "fluid.file = 'case.toml' cannot be used:"),
    ("a coupling interval beyond the stability limit of the fluid forces",
     ("[fill]", '[grid]\nbuilder = "drum"\noptions = { length = 0.03, axial_blocks = 1, cells_around = 8, '
      'cells_radial = 2, cells_axial = 4 }\nwalls = false\n[fluid]\nmedium = "water"\ninterval = 100000\n[fill]'),
     "fluid.interval: 100000 steps of 1e-05 s (1 s) are at or beyond the stability limit of the drag on N3"),
    ("unknown source of the drum's walls", ("length = 0.03", 'length = 0.03\nwalls = "mesh"'),
     "drum.walls = 'mesh' is unknown; valid: analytic, grid"),
    ("the analytic drum and the drum grid's walls both", ("[fill]", '[grid]\nbuilder = "drum"\n[fill]'),
     "grid.walls: the [drum] has its own analytic walls; give [grid] walls = false"),
    ("grid walls without a grid", ("length = 0.03", 'length = 0.03\nwalls = "grid"'),
     "drum.walls = 'grid' needs a [grid] with builder = \"drum\" and its walls on"),
    ("grid walls from a drum grid of another length",
     ("revolutions_per_second = 0.93", 'revolutions_per_second = 0.93\nwalls = "grid"\n[grid]\nbuilder = "drum"'),
     "grid.options.length = 0.09 is invalid with drum.walls = 'grid'; allowed: the drum's 0.03"),
    ("grid walls turning at another speed",
     ("revolutions_per_second = 0.93", 'revolutions_per_second = 0.93\nwalls = "grid"\n[grid]\nbuilder = "drum"\n'
      'options = { length = 0.03, angular_velocity = 1.0 }'),
     "grid.options.angular_velocity = 1.0 is invalid with drum.walls = 'grid'; allowed: the drum's 5.84336"),
    ("a gravity of 1e300", ("duration = 0.001", "duration = 0.001\ngravity = [1e300, 0.0, -9.81]"),
     "time.step: at the fastest speed this case can give a particle, 6.13e+149 m/s (walls 0.146, free fall "
     "6.13e+149), it travels 6.13e+144 m in a step of 1e-05 s, more than 10% of the smallest diameter"),
    ("a gravity of infinite length", ("duration = 0.001", "duration = 0.001\ngravity = [1e308, 1e308, 0.0]"),
     "time.gravity: the free fall speed of this case is not finite (inf); allowed: values for which it is"),
    ("particles released faster than a tenth of a diameter per step",
     ("[fill]\ncounts = { N3 = 40 }", '[release]\ncounts = { N3 = 4 }\nlower = [-0.01, -0.01, -0.01]\n'
      'upper = [0.01, 0.01, 0.01]\nvelocity = [0.0, 0.0, -50.0]'),
     "time.step: at the fastest speed this case can give a particle, 52.1 m/s (walls 0.146, free fall 1.92, "
     "release 50), it travels 0.000521 m in a step of 1e-05 s, more than 10% of the smallest diameter (0.0033 m)"),
    ("a density that gives a mass beyond any grain", ("density = 1140.0", "density = 1e300"),
     "species 'N3': diameter = 0.0033 m and density = 1e+300 kg/m^3 give a mass of 1.88e+292 kg"),
    ("a time step beyond the stability limit of the fluid forces (5 um grains in still water)",
     ("diameter = 3.3e-3\ndensity = 1140.0\nrestitution = 0.77\nfriction = 0.4\nnormal_stiffness = 5.0e4\n[drum]\n"
      "diameter = 0.05\nlength = 0.03\nrevolutions_per_second = 0.93\n[fill]\ncounts = { N3 = 40 }",
      "diameter = 5.0e-6\ndensity = 2500.0\nrestitution = 0.77\nfriction = 0.4\nnormal_stiffness = 1.0e-4\n"
      '[grid]\nbuilder = "box"\noptions = { lower = [-0.01, -0.01, -0.01], upper = [0.01, 0.01, 0.01], '
      'shape = [2, 2, 2] }\n'
      '[fluid]\nmedium = "water"\n[release]\ncounts = { N3 = 20 }\nlower = [-0.005, -0.005, -0.005]\n'
      'upper = [0.005, 0.005, 0.005]'),
     "time.step: time step 1e-05 s is at or beyond the stability limit of the damping torque on N3 (response time "
     "1.04e-06 s"),
    ("an unknown wall type", ("[fill]", '[[walls]]\ntype = "sphere"\n[fill]'),
     "walls[0].type = 'sphere' is unknown; valid: plane, mesh (the drum has its own [drum] table)"),
    ("a mesh file that is missing", ("[fill]", '[[walls]]\ntype = "mesh"\nfile = "drum.stl"\n[fill]'),
     "walls[0].file = 'drum.stl' is not a file; allowed: a triangle mesh that meshio reads (.stl, .obj, .ply, .vtk, "
     "...), its path relative to the case file's folder"),
    ("a mesh scale of zero", ("[fill]", '[[walls]]\ntype = "mesh"\nfile = "drum.stl"\nscale = 0.0\n[fill]'),
     "walls[0].scale = 0.0 is invalid; allowed: a number > 0"),
    ("a mesh offset of two numbers", ("[fill]", '[[walls]]\ntype = "mesh"\nfile = "drum.stl"\noffset = [0, 0]\n[fill]'),
     "walls[0].offset = [0, 0] is invalid; allowed: a list of 3 numbers"),
    ("an unknown mesh orientation", ("[fill]", '[[walls]]\ntype = "mesh"\nfile = "drum.stl"\norient = "up"\n[fill]'),
     "walls[0]: orient = 'up' is unknown; valid: inward, outward"),
    ("a mesh both flipped and oriented",
     ("[fill]", '[[walls]]\ntype = "mesh"\nfile = "drum.stl"\norient = "inward"\nflip = true\n[fill]'),
     "walls[0]: give flip or orient, not both"),
    ("an unknown kind of mesh motion",
     ("[fill]", '[[walls]]\ntype = "mesh"\nfile = "drum.stl"\n[walls.motion]\nkind = "spin"\n[fill]'),
     "walls[0].motion.kind = 'spin' is unknown; valid: rotate, translate"),
    ("a mesh rotation without its speed",
     ("[fill]", '[[walls]]\ntype = "mesh"\nfile = "drum.stl"\n[walls.motion]\nkind = "rotate"\n'
      'axis = [1, 0, 0]\n[fill]'),
     "walls[0].motion: missing key 'revolutions_per_second' (kind = 'rotate' needs axis, revolutions_per_second)"),
    ("a mesh translation given an axis",
     ("[fill]", '[[walls]]\ntype = "mesh"\nfile = "drum.stl"\n[walls.motion]\nkind = "translate"\n'
      'velocity = [0, 0, 0.1]\naxis = [1, 0, 0]\n[fill]'),
     "walls[0].motion.axis is not a key of kind = 'translate'; allowed: velocity, moves"),
    ("an unknown way for a mesh to move",
     ("[fill]", '[[walls]]\ntype = "mesh"\nfile = "drum.stl"\n[walls.motion]\nkind = "translate"\n'
      'velocity = [0, 0, 0.1]\nmoves = "vertices"\n[fill]'),
     "walls[0].motion.moves = 'vertices' is unknown; valid: triangles, surface"),
]


@pytest.mark.parametrize("what, edit, message", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_clear_line(what, edit, message, tmp_path, bfcdem):
    assert edit[0] in BASE, what
    (tmp_path / "case.toml").write_text(BASE.replace(*edit, 1))
    run = bfcdem(tmp_path, "run", "case.toml", "--quiet")
    assert run.code == 2
    assert len(run.errors) == 1 and run.errors[0].startswith("bfcdem: error: " + message), run.errors
    assert not (tmp_path / "bfcdem-output").exists()       # nothing written


def _checkpoint(folder):
    """A real checkpoint of BASE in ``folder``/A (10 steps)."""
    assert run_in_process(folder, "run", "case.toml", "--out", "A", "--steps", "10", "--quiet").code == 0


def ascii_stl(points, triangles) -> bytes:
    """An ASCII STL of ``triangles`` (indices into ``points``), each facet's own vertices."""
    lines = ["solid m"]
    for t in triangles:
        lines += ["facet normal 0 0 0", "outer loop"] + [f"vertex {x!r} {y!r} {z!r}" for x, y, z in
                                                        (points[k] for k in t)] + ["endloop", "endfacet"]
    return ("\n".join(lines + ["endsolid m"]) + "\n").encode()


#: a tetrahedron (1 cm) with its normals out, and the case with it as a mesh wall
TETRA = [(0.0, 0.0, 0.0), (0.01, 0.0, 0.0), (0.0, 0.01, 0.0), (0.0, 0.0, 0.01)]
TETRA_FACES = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
MESH_CASE = BASE.replace("[fill]", '[[walls]]\ntype = "mesh"\nfile = "m.stl"\n[fill]', 1).encode()


def mesh_files(triangles, points=TETRA) -> dict:
    return {"mesh.toml": MESH_CASE, "m.stl": ascii_stl(points, triangles)}


# (what is wrong, files made first (name: bytes, or None for a folder), the command line,
#  the start of the message); every one is run in a folder holding BASE as case.toml
COMMANDS = [
    ("a case file that is not UTF-8", {"bad.toml": b"\xff\xfe\x00name"}, ["run", "bad.toml"],
     "case 'bad.toml' is not a text file (byte 0 is not UTF-8); allowed: a case file in TOML (UTF-8)"),
    ("a binary case file", {"bad.toml": bytes(range(256))}, ["run", "bad.toml"],
     "case 'bad.toml' is not a text file (byte 128 is not UTF-8)"),
    ("a case file that is a directory", {"cases.toml": None}, ["run", "cases.toml"],
     "case 'cases.toml' is a directory; allowed: a case file (TOML) or a built-in case:"),
    ("--out naming an existing file", {"taken": b"x"}, ["run", "case.toml", "--out", "taken"],
     "--out 'taken' is a file; choose a new or empty folder (nothing was overwritten)"),
    ("--out below a file", {"taken": b"x"}, ["run", "case.toml", "--out", "taken/run"],
     "--out 'taken/run' lies below 'taken', which is a file; choose a new or empty folder"),
    ("--restart on a file that is not a checkpoint", {"ck.npz": b"not a checkpoint"}, ["run", "--restart", "ck.npz"],
     "--restart: 'ck.npz' is not a checkpoint (not an .npz archive); allowed: a checkpoint.npz written by bfcdem run"),
    ("--restart on a folder", {"ck": None}, ["run", "--restart", "ck"],
     "--restart: 'ck' is a directory; allowed: a checkpoint.npz written by bfcdem run"),
    ("--restart with another case file", {"other.toml": BASE.replace("N3 = 40", "N3 = 41").encode(), "A": _checkpoint},
     ["run", "other.toml", "--restart", "A/checkpoint.npz"],
     "--restart: A/checkpoint.npz continues case 'tiny', and the case given, 'other.toml', differs from it at "
     "fill.counts.N3; allowed: the checkpoint's own case, or --restart alone"),
    ("--restart with a built-in case", {"A": _checkpoint}, ["run", "drum-default", "--restart", "A/checkpoint.npz"],
     "--restart: A/checkpoint.npz continues case 'tiny', and the case given, 'drum-default', differs from it at"),
    ("a mesh wall with a hole", mesh_files(TETRA_FACES[:3]), ["run", "mesh.toml"],
     "walls[0].file = 'm.stl' is not a valid wall: triangle 0's edge [0, 0.01, 0] -> [0.01, 0, 0] belongs to no other "
     "triangle: the mesh has a hole (3 open edges); allowed: a closed mesh, or open = true for a plate or chute"),
    ("a mesh wall with a degenerate triangle", mesh_files(TETRA_FACES + [(0, 1, 4)], TETRA + [(0.02, 0.0, 0.0)]),
     ["run", "mesh.toml"], "walls[0].file = 'm.stl' is not a valid wall: triangle 4 is degenerate (vertices [0, 0, 0], "
     "[0.01, 0, 0], [0.02, 0, 0]: area 0 m^2, height 0 m; 1 such triangles)"),
    ("a mesh wall with inconsistent normals", mesh_files(TETRA_FACES[:3] + [(1, 3, 2)]), ["run", "mesh.toml"],
     "walls[0].file = 'm.stl' is not a valid wall: triangles 0 and 3 traverse their shared edge "
     "[0, 0.01, 0] -> [0.01, 0, 0] in the same direction: their normals are inconsistent (3 such edges)"),
    ("a mesh wall with an edge of three triangles",
     mesh_files(TETRA_FACES + [(0, 1, 4)], TETRA + [(0.0, -0.01, 0.0)]), ["run", "mesh.toml"],
     "walls[0].file = 'm.stl' is not a valid wall: triangles 0, 1, 4 share the edge [0.01, 0, 0] -> [0, 0, 0]; "
     "allowed: at most two triangles on an edge"),
    ("a mesh file without triangles", {"mesh.toml": MESH_CASE.replace(b"m.stl", b"m.obj"),
                                       "m.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\n"}, ["run", "mesh.toml"],
     "walls[0].file = 'm.obj' holds no triangles; allowed: a surface mesh of triangles"),
    ("a mesh file that is not a mesh", {"mesh.toml": MESH_CASE, "m.stl": b"solid m\nfacet oops\n"},
     ["run", "mesh.toml"], "walls[0].file = 'm.stl' cannot be read ("),
]


def _make(folder, files):
    (folder / "case.toml").write_text(BASE)
    for name, content in files.items():
        if callable(content):
            content(folder)
        elif content is None:
            (folder / name).mkdir()
        else:
            (folder / name).write_bytes(content)


@pytest.mark.parametrize("what, files, argv, message", COMMANDS, ids=[c[0] for c in COMMANDS])
def test_bad_command_line_is_one_clear_line(what, files, argv, message, tmp_path, bfcdem):
    _make(tmp_path, files)
    before = folder_digest(tmp_path)
    run = bfcdem(tmp_path, *argv, "--quiet")
    assert run.code == 2
    assert len(run.errors) == 1 and run.errors[0].startswith("bfcdem: error: " + message), run.errors
    assert folder_digest(tmp_path) == before            # nothing written, nothing changed


def test_there_are_at_least_25_and_the_docs_list_them():
    from pathlib import Path
    assert len(CASES) >= 25
    table = (Path(__file__).resolve().parent.parent / "docs" / "bad_inputs.md").read_text()
    for what, _, message in CASES:
        assert f"| {what} |" in table and message.split(";")[0] in table, what
    for what, _, _, message in COMMANDS:
        assert f"| {what} |" in table and message.split(";")[0] in table, what


def test_balance_is_for_the_drum_only(tmp_path):
    """A grid case is split by its blocks: asking it for balanced axial cuts is an error."""
    from pathlib import Path

    from coupling.case import CaseError, load_case
    example = Path(__file__).resolve().parent.parent / "examples" / "bend_transport.toml"
    case = tmp_path / "bend.toml"
    case.write_text(example.read_text() + "\n[parallel]\nbalance = true\n")
    with pytest.raises(CaseError, match=r"^parallel.balance = true is invalid without a \[drum\]"):
        load_case(str(case))
    case.write_text(example.read_text() + "\n[parallel]\nbalance = false\n")
    assert load_case(str(case)).balance is False


def test_overlapping_or_outside_particles_at_the_start():
    from coupling.case import CaseError
    from coupling.runner import check_start
    from particles.species import Species
    from particles.state import ParticleState
    from particles.walls import Drum
    sp = [Species("s", 2e-3, 1000.0, 0.5, 0.3, 1e4)]
    drum = Drum(0.05, 0.09)
    st = ParticleState.from_species(sp, 0, [[0, 0, 0], [1.9e-3, 0, 0]])
    with pytest.raises(CaseError, match=r"particles 0 and 1 overlap by 0.0001 m at the start; allowed: 1% of"):
        check_start(st, drum)
    st = ParticleState.from_species(sp, 0, [[0, 0, 0], [0, 0, 0.0245]])
    with pytest.raises(CaseError, match=r"particle 1 at \[0.0, 0.0, 0.0245\] .* is not inside the drum"):
        check_start(st, drum)
    check_start(ParticleState.from_species(sp, 0, [[0, 0, 0], [2.01e-3, 0, 0]]), drum)


def test_a_particle_escaping_the_drum_stops_the_run():
    from coupling import Drum, Simulation, Species
    from coupling.runner import EscapeGuard
    from particles.dem import SimulationError
    drum = Drum(0.05, 0.09)
    sim = Simulation([Species("s", 2e-3, 1000.0, 0.5, 0.3, 1e4)], walls=[drum], dt=1e-6)
    sim.add_particles("s", positions=[[0, 0, 0], [0.01, 0, 0]])
    sim.every(10, EscapeGuard(drum))
    sim.run(steps=20)
    # past the rim of an end disk and outside the side wall: no wall holds it any more
    sim.dem.state.position[1] = [0.06, 0.0, 0.03]
    with pytest.raises(SimulationError, match=r"step 30: particle id 1 at \[0.06.*\] has left the drum"):
        sim.run(steps=10)


def _error_line(folder, argv) -> str:
    return [line for line in run_in_process(folder, *argv).err.splitlines() if line.startswith("bfcdem: error:")][0]


if __name__ == "__main__":
    import tempfile
    from pathlib import Path
    print("# Bad inputs and the messages they get\n")
    print("Each row is a case of `tests/test_bad_inputs.py`: the base case file there with one")
    print("edit. Every one exits with code 2, prints exactly this one line and writes nothing.")
    print("Regenerate with `python tests/test_bad_inputs.py > docs/bad_inputs.md`.\n")
    print("| what is wrong | the edit | the message |")
    print("|---|---|---|")
    for what, (old, new), _ in CASES:
        with tempfile.TemporaryDirectory() as d:
            (Path(d) / "case.toml").write_text(BASE.replace(old, new, 1))
            line = _error_line(d, ["run", "case.toml", "--quiet"])
        edit = f"`{old.strip()}` → `{new.strip()}`".replace("\n", " ").replace("|", "\\|")
        print(f"| {what} | {edit} | {line.replace('|', chr(92) + '|')} |")
    print("\nCommand lines and the files they name: each is run in a folder holding the base case")
    print("as `case.toml`, beside the files named; it exits with code 2, prints this one line and")
    print("leaves every file and folder there as it was.\n")
    print("| what is wrong | the command | the message |")
    print("|---|---|---|")
    for what, files, argv, _ in COMMANDS:
        with tempfile.TemporaryDirectory() as d:
            _make(Path(d), files)
            line = _error_line(d, [*argv, "--quiet"])
        print(f"| {what} | `bfcdem {' '.join(argv)}` | {line.replace('|', chr(92) + '|')} |")
    sys.exit(0)
