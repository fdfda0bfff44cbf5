"""Case files (TOML) and the built-in cases.

A case file maps one to one onto the script API's constructors::

    name = "drum-default"

    [time]
    step = 1.0e-5                 # Δt [s]
    revolutions = 2.0             # or: duration = 2.15  (seconds)
    gravity = [0.0, 0.0, -9.81]

    [[species]]                   # one table per species (Species' fields)
    name = "N3"
    diameter = 3.3e-3
    density = 1140.0
    restitution = 0.77
    friction = 0.4
    normal_stiffness = 5.0e4

    [drum]                        # the closed drum, axis x, z up
    diameter = 0.050
    length = 0.090
    revolutions_per_second = 0.93
    walls = "analytic"            # or "grid": the drum grid's wall faces (the paper's walls)

    [fill]
    method = "lattice"            # or "random"
    arrangement = "mixed"         # or "axial", "sided", "layered"
    counts = { N3 = 1000 }
    seed = 0

    [output]
    snapshot_interval = 0.05      # seconds of simulated time between snapshots
    checkpoint_interval = 1.0     # seconds between checkpoints (one is always written at the end)
    log_interval = 0.1            # seconds between log lines (default: 20 lines a run)
    sample_interval = 0.01        # seconds between position samples for the analysis (default: none)

    [analysis]                    # the drum analysis drawn at the end (needs sample_interval)
    average_from = 20.0           # seconds: start of the time-averaging window
    map_cell = 2.5e-3             # metres: cells of the top-view maps (the paper's 2.5 mm)
    lacey_cell = 1.0e-2           # metres: cubic bins of the Lacey index

    [parallel]
    sub_blocks = 4                # equal axial sub-blocks of the drum, dealt to the MPI ranks
    balance = true                # the cuts follow the particles, equal counts per rank
                                  # (default; false keeps the paper's fixed equal blocks)

    [contact]
    law = "linear"                # the contact law by name (particles.laws; default linear,
                                  # or "hertz-mindlin" from the species' youngs_modulus
                                  # and poisson_ratio)
    wall_law = "hertz-mindlin"    # the particle-wall law (default: law)
    impact_speed = 2.0            # m/s: the fastest impact the Hertz time-step check
                                  # allows for (default: estimated from the start)
    wall = { youngs_modulus = 7.0e10, poisson_ratio = 0.33 }   # the walls' material
    pairs = [ { species = ["N3", "A3"], law = "linear" } ]     # a pair's own law

Walls besides the drum are ``[[walls]]`` tables, planes or triangle meshes from files::

    [[walls]]
    type = "plane"
    point = [0.0, 0.0, -0.02]
    normal = [0.0, 0.0, 1.0]      # into the domain
    velocity = [0.0, 0.0, 0.0]    # sliding in its own plane

    [[walls]]
    type = "mesh"
    file = "drum.stl"             # STL, OBJ, anything meshio reads; relative to the case file's folder
    scale = 1.0                   # x -> scale x + offset (a mesh in millimetres: 1.0e-3)
    offset = [0.0, 0.0, 0.0]
    flip = false                  # true reverses every normal: normals must point to the particles
    orient = "inward"             # or "outward": re-wind a closed mesh whose triangles disagree
                                  # (normals into the enclosed volume, or out of it); not with flip
    open = false                  # true allows edges of one triangle (a plate, a chute)
    [walls.motion]                # optional: a rigid motion
    kind = "rotate"               # about an axis; or "translate" with velocity = [u, v, w]
    axis = [1.0, 0.0, 0.0]
    point = [0.0, 0.0, 0.0]       # a point on the axis
    revolutions_per_second = 0.93
    moves = "surface"             # only the surface velocity turns (a surface of revolution);
                                  # "triangles" (default): the mesh itself moves

A mesh file is read when the case is: a missing or unreadable file, one without
triangles, a degenerate triangle, inconsistent normals, a hole in a closed mesh or an
edge of three triangles is a one-line error naming the triangle (``grids.surfaces``).

Every key is checked: an unknown key names the nearest valid one, a wrong type or
value says what is allowed.  Errors are :class:`CaseError` with a one-line message.
"""
from __future__ import annotations

import copy
import difflib
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from particles.laws import DEFAULT_LAW, LAWS, ContactLaws, WallMaterial
from particles.species import Species, contact_tables
from particles.walls import Drum, Plane, Triangles

BUILTIN_CASES = ("drum-default", "drum-uniform", "drum-case1", "drum-case2", "drum-case1-axial",
                 "drum-case1-rolling-0.02", "drum-case1-rolling-0.1", "drum-case1-high-grip",
                 "drum-case2-high-grip")


class CaseError(ValueError):
    """A case that cannot run, with a one-line message naming the key."""


def _unknown(where: str, key: str, valid) -> CaseError:
    near = difflib.get_close_matches(key, list(valid), n=1, cutoff=0.5)
    hint = f" (did you mean {near[0]!r}?)" if near else ""
    return CaseError(f"{where}: unknown key {key!r}{hint}; valid keys: {', '.join(sorted(valid))}")


def _table(data, where: str, schema: dict, required=()) -> dict:
    if not isinstance(data, dict):
        raise CaseError(f"{where} must be a table; got {type(data).__name__}")
    for key in data:
        if key not in schema:
            raise _unknown(where, key, schema)
    for key in required:
        if key not in data:
            raise CaseError(f"{where}: missing key {key!r}")
    out = {}
    for key, value in data.items():
        kind = schema[key]
        out[key] = _typed(f"{where}.{key}", value, kind)
    return out


def _typed(where, value, kind):
    if kind == "number":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise CaseError(f"{where} = {value!r} is invalid; allowed: a number")
        if not math.isfinite(value):
            raise CaseError(f"{where} = {value!r} is invalid; allowed: a finite number")
        return float(value)
    if kind == "positive":
        v = _typed(where, value, "number")
        if v <= 0:
            raise CaseError(f"{where} = {value!r} is invalid; allowed: a number > 0")
        return v
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise CaseError(f"{where} = {value!r} is invalid; allowed: an integer")
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise CaseError(f"{where} = {value!r} is invalid; allowed: a string")
        return value
    if kind == "vec3":
        if not (isinstance(value, list) and len(value) == 3):
            raise CaseError(f"{where} = {value!r} is invalid; allowed: a list of 3 numbers")
        return tuple(_typed(where, v, "number") for v in value)
    if kind == "direction":
        v = _typed(where, value, "vec3")
        if not 0.0 < sum(c * c for c in v) < math.inf:      # (its length is sqrt of that)
            raise CaseError(f"{where} = {value!r} is invalid; allowed: a direction, 3 numbers whose squares add up "
                            f"to a finite number > 0")
        return v
    if kind == "seed":
        v = _typed(where, value, "int")
        if not 0 <= v < 2**63:
            raise CaseError(f"{where} = {value!r} is invalid; allowed: an integer >= 0")
        return v
    if kind == "counts":
        if not isinstance(value, dict):
            raise CaseError(f"{where} = {value!r} is invalid; allowed: a table species-name = count")
        for k, v in value.items():
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise CaseError(f"{where}.{k} = {v!r} is invalid; allowed: an integer >= 0")
        return dict(value)
    if kind == "names":
        if not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
            raise CaseError(f"{where} = {value!r} is invalid; allowed: a list of names")
        return tuple(value)
    if kind == "numbers":
        if not isinstance(value, list) or not value:
            raise CaseError(f"{where} = {value!r} is invalid; allowed: a non-empty list of numbers")
        return tuple(_typed(where, v, "number") for v in value)
    if kind == "bool":
        if not isinstance(value, bool):
            raise CaseError(f"{where} = {value!r} is invalid; allowed: true or false")
        return value
    if kind == "dict":
        if not isinstance(value, dict):
            raise CaseError(f"{where} = {value!r} is invalid; allowed: a table")
        return dict(value)
    if kind == "list":
        if not isinstance(value, list):
            raise CaseError(f"{where} must be a list of tables; got {type(value).__name__}")
        return value
    raise AssertionError(kind)


SCHEMA = {"name": "str", "description": "str", "time": "table", "species": "list", "drum": "table",
          "walls": "list", "fill": "table", "output": "table", "neighbours": "table", "parallel": "table",
          "grid": "table", "fluid": "table", "release": "table", "analysis": "table", "contact": "table"}
TIME = {"step": "positive", "duration": "positive", "revolutions": "positive", "gravity": "vec3"}
SPECIES = {"name": "str", "diameter": "number", "density": "number", "restitution": "number",
           "friction": "number", "normal_stiffness": "number", "tangential_stiffness": "number",
           "wall_restitution": "number", "wall_friction": "number", "rolling_friction": "number",
           "wall_rolling_friction": "number", "youngs_modulus": "number", "poisson_ratio": "number"}
DRUM = {"diameter": "positive", "length": "positive", "revolutions_per_second": "number",
        "centre": "vec3", "axis": "direction", "walls": "str"}
#: where the drum's walls come from: the analytic cylinder and end disks, or the wall
#: faces of the [grid] (builder "drum"), the paper's boundary-fitted walls
DRUM_WALLS = ("analytic", "grid")
PLANE = {"type": "str", "name": "str", "point": "vec3", "normal": "direction", "velocity": "vec3"}
MESH = {"type": "str", "name": "str", "file": "str", "scale": "positive", "offset": "vec3", "flip": "bool",
        "open": "bool", "orient": "str", "motion": "dict"}
WALL_TYPES = {"plane": PLANE, "mesh": MESH}
MOTION = {"kind": "str", "axis": "direction", "point": "vec3", "revolutions_per_second": "number",
          "velocity": "vec3", "moves": "str"}
#: a mesh's motions: the keys each needs, and the keys it takes
MOTION_KINDS = {"rotate": (("axis", "revolutions_per_second"), ("kind", "axis", "point", "revolutions_per_second",
                                                                  "moves")),
                "translate": (("velocity",), ("kind", "velocity", "moves"))}
FILL = {"method": "str", "arrangement": "str", "counts": "counts", "seed": "seed", "gap": "number"}
OUTPUT = {"snapshot_interval": "positive", "snapshots": "int", "checkpoint_interval": "positive",
          "log_interval": "positive", "sample_interval": "positive"}
ANALYSIS = {"average_from": "number", "average_to": "number", "map_cell": "positive", "lacey_cell": "positive",
            "axial_bin": "positive", "end_slice_diameters": "positive", "snapshot_times": "numbers"}
NEIGHBOURS = {"skin": "positive"}
CONTACT = {"law": "str", "wall_law": "str", "impact_speed": "positive", "wall": "dict", "pairs": "list"}
WALL_MATERIAL = {"youngs_modulus": "number", "poisson_ratio": "number"}
PAIR_LAW = {"species": "names", "law": "str"}
PARALLEL = {"sub_blocks": "int", "balance": "bool"}
GRID = {"builder": "str", "options": "dict", "walls": "bool"}
GRID_BUILDERS = ("box", "drum", "pipe", "pipe_bend", "t_junction")
FLUID = {"medium": "str", "density": "positive", "viscosity": "positive", "flow": "str",
         "inlet_mean_velocity": "positive", "velocity": "vec3", "angular_velocity": "vec3", "file": "str",
         "drag": "str", "lift": "str", "torque": "str", "buoyancy": "bool", "interval": "int",
         "method": "str"}
FLOWS = ("still", "uniform", "solid-body", "stokes", "navier-stokes", "file")
MEDIA = ("air", "water")
RELEASE = {"counts": "counts", "lower": "vec3", "upper": "vec3", "velocity": "vec3", "seed": "seed"}


@dataclass
class Case:
    """A validated case: everything a run needs."""

    name: str
    dt: float
    steps: int
    gravity: tuple
    species: list[Species]
    drum: Drum | None
    planes: list[Plane]
    fill: dict
    snapshot_every: int
    checkpoint_every: int = 0
    log_every: int = 0
    skin: float | None = None
    sub_blocks: int = 1
    balance: bool | None = None     # None: balanced for the drum
    grid: dict | None = None
    fluid: dict | None = None
    release: dict | None = None
    sample_every: int = 0
    analysis: dict = field(default_factory=dict)
    description: str = ""
    drum_walls: str = "analytic"
    contact_laws: ContactLaws = field(default_factory=ContactLaws)
    meshes: list[Triangles] = field(default_factory=list)
    source: dict = field(default_factory=dict, repr=False)

    @property
    def walls(self) -> list:
        """The analytic walls (the drum's own unless it takes them from the grid), planes
        and meshes."""
        own = [self.drum] if self.drum is not None and self.drum_walls == "analytic" else []
        return own + list(self.planes) + list(self.meshes)


def parse_case(data: dict, where: str = "case", folder: Path | None = None) -> Case:
    """A validated :class:`Case` from a case file's tables; every key is checked in a
    fixed order, and the first fault raises a :class:`CaseError`.  Relative mesh files
    are found in ``folder`` (the case file's; None: the current directory), and the
    case's ``source`` names them by their absolute paths, so that a checkpoint's or an
    ensemble member's copy of the case finds them from anywhere."""
    data = copy.deepcopy(data)
    top = data
    for key in top:
        if key not in SCHEMA:
            raise _unknown(where, key, SCHEMA)
    name = _typed("name", top.get("name", "case"), "str")
    t = _table(top.get("time", {}), "time", TIME, required=("step",))
    if not math.isfinite(math.hypot(*t.get("gravity", (0.0, 0.0, 0.0)))):
        raise CaseError(f"time.gravity = {list(t['gravity'])} is invalid; allowed: a vector of finite length")
    species = _parse_species(top)
    names = [s.name for s in species]
    drum, drum_walls = _parse_drum(top)
    planes, meshes = _parse_walls(top, folder)
    grid = _parse_grid(top)
    if drum is None and not planes and not meshes and grid is None:
        raise CaseError("case has no walls: give a [drum] table, [[walls]] planes or meshes, or a [grid]")
    dt = t["step"]
    duration, steps = _duration_and_steps(t, drum)
    if ("fill" in top) == ("release" in top):
        raise CaseError("give the particles by a [fill] of the drum or a [release] in a box, one of the two")
    fill = _parse_fill(top["fill"], names, drum) if "fill" in top else None
    release = _parse_release(top["release"], names) if "release" in top else None
    fluid = _check_fluid(_table(top["fluid"], "fluid", FLUID), grid, drum) if "fluid" in top else None
    intervals = _output_intervals(_table(top.get("output", {}), "output", OUTPUT), dt, duration, steps)
    analysis = _parse_analysis(top, intervals["sample_every"], drum, species)
    nb = _table(top.get("neighbours", {}), "neighbours", NEIGHBOURS)
    d_max = max(s.diameter for s in species)
    if nb.get("skin", 0.0) > MAX_SKIN_DIAMETERS * d_max:
        raise CaseError(f"neighbours.skin = {nb['skin']!r} is invalid; allowed: a number > 0 and at most "
                        f"{MAX_SKIN_DIAMETERS} of the largest diameters ({MAX_SKIN_DIAMETERS * d_max:g} m)")
    sub_blocks, balance = _parse_parallel(top, drum)
    contact_laws = _parse_contact(top, species, walls=drum is not None or bool(planes or meshes) or grid is not None)
    if drum is not None:
        _check_drum_walls(drum, drum_walls, grid)
    return Case(name=name, dt=dt, steps=steps, gravity=t.get("gravity", (0.0, 0.0, -9.81)),
                species=species, drum=drum, planes=planes, fill=fill, **intervals,
                skin=nb.get("skin"), sub_blocks=sub_blocks, balance=balance, grid=grid, fluid=fluid, release=release,
                analysis=analysis, description=_typed("description", top.get("description", ""), "str"),
                drum_walls=drum_walls, contact_laws=contact_laws, meshes=meshes, source=data)


def _parse_species(top: dict) -> list[Species]:
    species = []
    raw_species = _typed("species", top.get("species", []), "list")
    if not raw_species:
        raise CaseError("species: at least one [[species]] table is needed")
    for k, s in enumerate(raw_species):
        s = _table(s, f"species[{k}]", SPECIES, required=("name", "diameter", "density", "restitution",
                                                            "friction"))
        try:
            species.append(Species(**s))
        except ValueError as exc:
            raise CaseError(str(exc)) from None
    names = [s.name for s in species]
    if len(set(names)) != len(names):
        raise CaseError(f"species: names must be unique; got {names}")
    return species


def _parse_drum(top: dict) -> tuple[Drum | None, str]:
    """The [drum] (None without one) and where its walls come from."""
    if "drum" not in top:
        return None, "analytic"
    d = _table(top["drum"], "drum", DRUM, required=("diameter", "length"))
    rps = d.pop("revolutions_per_second", 0.0)
    drum_walls = d.pop("walls", "analytic")
    if drum_walls not in DRUM_WALLS:
        raise CaseError(f"drum.walls = {drum_walls!r} is unknown; valid: {', '.join(DRUM_WALLS)}")
    return Drum(angular_velocity=2 * math.pi * rps, **d), drum_walls


def _parse_walls(top: dict, folder: Path | None) -> tuple[list[Plane], list[Triangles]]:
    """The [[walls]]: planes, and meshes read from their files (whose entries in ``top``
    are made absolute)."""
    planes, meshes = [], []
    for k, w in enumerate(_typed("walls", top.get("walls", []), "list")):
        where = f"walls[{k}]"
        if not isinstance(w, dict):
            raise CaseError(f"{where} must be a table; got {type(w).__name__}")
        if "type" not in w:
            raise CaseError(f"{where}: missing key 'type'")
        kind = w["type"]
        if not isinstance(kind, str) or kind not in WALL_TYPES:
            raise CaseError(f"{where}.type = {kind!r} is unknown; valid: {', '.join(WALL_TYPES)} (the drum has its "
                            f"own [drum] table)")
        if kind == "plane":
            p = _table(w, where, PLANE, required=("type", "point", "normal"))
            p.pop("type")
            planes.append(Plane(**p))
        else:
            meshes.append(_parse_mesh(w, where, folder))
    return planes, meshes


def _parse_mesh(raw: dict, where: str, folder: Path | None) -> Triangles:
    """One [[walls]] type = "mesh": its file read and checked, its motion."""
    from grids.surfaces import SurfaceError, load_surface

    from .mesh_walls import MOVES, check_orient, moving_wall
    m = _table(raw, where, MESH, required=("type", "file"))
    try:
        check_orient(m.get("orient"), m.get("flip", False), where)
    except ValueError as exc:
        raise CaseError(str(exc)) from None
    motion = _parse_motion(m.get("motion", {}), f"{where}.motion")
    if motion.get("moves", "triangles") not in MOVES:
        raise CaseError(f"{where}.motion.moves = {motion['moves']!r} is unknown; valid: {', '.join(MOVES)}")
    try:
        path = Path(m["file"]).expanduser()
        path = ((folder if folder is not None else Path.cwd()) / path).resolve()
        found = path.is_file()
    except (OSError, RuntimeError, ValueError):      # (a name the system cannot take)
        found = False
    if not found:
        raise CaseError(f"{where}.file = {m['file']!r} is not a file; allowed: a triangle mesh that meshio reads "
                        f"(.stl, .obj, .ply, .vtk, ...), its path relative to the case file's folder")
    raw["file"] = str(path)
    try:
        surface = load_surface(raw["file"], m.get("scale", 1.0), m.get("offset", (0.0, 0.0, 0.0)),
                               m.get("flip", False), m.get("open", False), m.get("orient"))
    except SurfaceError as exc:
        raise CaseError(f"{where}.file = {m['file']!r} {exc}") from None
    zero = (0.0, 0.0, 0.0)
    return moving_wall(surface, motion.get("velocity", zero), motion.get("angular_velocity", zero),
                       motion.get("point", zero), motion.get("moves", "triangles"), m.get("name", Path(m["file"]).stem))


def _parse_motion(raw, where: str) -> dict:
    """[walls.motion]: a rotation (axis, point, revolutions_per_second) or a translation
    (velocity), and how the mesh follows it; {} for a mesh at rest."""
    if raw == {}:
        return {}
    motion = _table(raw, where, MOTION, required=("kind",))
    if motion["kind"] not in MOTION_KINDS:
        raise CaseError(f"{where}.kind = {motion['kind']!r} is unknown; valid: {', '.join(MOTION_KINDS)}")
    needs, takes = MOTION_KINDS[motion["kind"]]
    for key in motion:
        if key not in takes:
            raise CaseError(f"{where}.{key} is not a key of kind = {motion['kind']!r}; allowed: "
                            f"{', '.join(k for k in takes if k != 'kind')}")
    for key in needs:
        if key not in motion:
            raise CaseError(f"{where}: missing key {key!r} (kind = {motion['kind']!r} needs {', '.join(needs)})")
    if motion["kind"] == "rotate":
        axis = motion["axis"]
        norm = math.sqrt(sum(c * c for c in axis))
        rate = 2.0 * math.pi * motion["revolutions_per_second"]
        motion["angular_velocity"] = tuple(rate * c / norm for c in axis)
    return motion


def _parse_grid(top: dict) -> dict | None:
    if "grid" not in top:
        return None
    grid = _table(top["grid"], "grid", GRID, required=("builder",))
    if grid["builder"] not in GRID_BUILDERS:
        raise CaseError(f"grid.builder = {grid['builder']!r} is unknown; valid: {', '.join(GRID_BUILDERS)}")
    import inspect

    import grids.builders
    params = inspect.signature(getattr(grids.builders, grid["builder"])).parameters
    _check_grid_options(grid["builder"], grid.get("options", {}), params)
    return grid


def _duration_and_steps(t: dict, drum: Drum | None) -> tuple[float, int]:
    """The run's length in seconds, from [time] duration or revolutions, and in steps."""
    if "duration" in t and "revolutions" in t:
        raise CaseError("time: give duration or revolutions, not both")
    if "revolutions" in t:
        if drum is None or drum.angular_velocity == 0:
            raise CaseError("time.revolutions needs a turning [drum] (revolutions_per_second != 0)")
        duration = t["revolutions"] * 2 * math.pi / abs(drum.angular_velocity)
    elif "duration" in t:
        duration = t["duration"]
    else:
        raise CaseError("time: missing key 'duration' (or 'revolutions')")
    steps = _step_count(duration, t["step"], "time.revolutions" if "revolutions" in t else "time.duration",
                        t.get("revolutions", duration))
    return duration, steps


def _species_counts(table: dict, where: str, names: list[str]) -> list[int]:
    """The counts of a [fill] or [release], one per species in the case's order."""
    for sp_name in table["counts"]:
        if sp_name not in names:
            raise _unknown(f"{where}.counts", sp_name, names)
    return [table["counts"].get(n, 0) for n in names]


def _parse_fill(raw: dict, names: list[str], drum: Drum | None) -> dict:
    f = _table(raw, "fill", FILL, required=("counts",))
    counts = _species_counts(f, "fill", names)
    if drum is None:
        raise CaseError("fill needs a [drum] to fill; elsewhere use a [release] box")
    fill = {"method": f.get("method", "lattice"), "arrangement": f.get("arrangement", "mixed"),
            "counts": counts, "seed": f.get("seed", 0), "gap": f.get("gap", 0.05)}
    if fill["gap"] < 0:
        raise CaseError(f"fill.gap = {fill['gap']!r} is invalid; allowed: a number >= 0 (the lattice spacing "
                        "is (1 + gap) times the largest diameter)")
    from .fill import ARRANGEMENTS, METHODS
    if fill["method"] not in METHODS:
        raise CaseError(f"fill.method = {fill['method']!r} is unknown; valid: {', '.join(METHODS)}")
    if fill["arrangement"] not in ARRANGEMENTS:
        raise CaseError(f"fill.arrangement = {fill['arrangement']!r} is unknown; "
                        f"valid: {', '.join(ARRANGEMENTS)}")
    return fill


def _parse_release(raw: dict, names: list[str]) -> dict:
    r = _table(raw, "release", RELEASE, required=("counts", "lower", "upper"))
    counts = _species_counts(r, "release", names)
    if any(lo >= hi for lo, hi in zip(r["lower"], r["upper"], strict=True)):
        raise CaseError(f"release: lower {list(r['lower'])} must be below upper {list(r['upper'])} on every axis")
    return {"counts": counts, "lower": r["lower"], "upper": r["upper"],
            "velocity": r.get("velocity", (0.0, 0.0, 0.0)), "seed": r.get("seed", 0)}


def _output_intervals(o: dict, dt: float, duration: float, steps: int) -> dict:
    """Steps between snapshots, checkpoints, log lines and samples (0: none), as
    :class:`Case` fields."""
    if "snapshot_interval" in o and "snapshots" in o:
        raise CaseError("output: give snapshot_interval or snapshots, not both")
    if "snapshots" in o:
        if o["snapshots"] <= 0:
            raise CaseError(f"output.snapshots = {o['snapshots']} is invalid; allowed: an integer > 0")
        every = max(1, steps // o["snapshots"])
    else:
        every = max(1, int(round(o.get("snapshot_interval", duration / 40) / dt)))

    def steps_of(key, default):
        return max(1, int(round(o[key] / dt))) if key in o else default

    return {"snapshot_every": every, "checkpoint_every": steps_of("checkpoint_interval", 0),
            "log_every": steps_of("log_interval", max(1, steps // 20)),
            "sample_every": steps_of("sample_interval", 0)}


def _parse_analysis(top: dict, sample_every: int, drum: Drum | None, species: list[Species]) -> dict:
    analysis = _table(top.get("analysis", {}), "analysis", ANALYSIS)
    if analysis and not sample_every:
        raise CaseError("analysis needs [output] sample_interval: the analysis works on position samples")
    if analysis and drum is None:
        raise CaseError("analysis is the drum analysis: it needs a [drum]")
    if "average_to" in analysis and analysis["average_to"] <= analysis.get("average_from", 20.0):
        raise CaseError(f"analysis.average_to = {analysis['average_to']:g} is invalid; allowed: a time after "
                        f"analysis.average_from = {analysis.get('average_from', 20.0):g} s")
    _check_analysis_sizes(analysis, drum, min(s.diameter for s in species))
    return analysis


def _parse_contact(top: dict, species: list[Species], walls: bool) -> ContactLaws:
    """[contact]: the contact laws by their names in the registry (``particles.laws``):
    every pair's, the walls', per species pair ([[contact.pairs]]), the walls' material
    ([contact.wall]) and the impact speed of the time-step check; checked against the
    species' values by building the coefficient tables once."""
    c = _table(top.get("contact", {}), "contact", CONTACT)
    for key in ("law", "wall_law"):
        if key in c and c[key] not in LAWS:
            raise CaseError(f"contact.{key} = {c[key]!r} is unknown; valid: {', '.join(LAWS)}")
    names = [s.name for s in species]
    pairs = []
    for k, pair in enumerate(_typed("contact.pairs", c.get("pairs", []), "list")):
        where = f"contact.pairs[{k}]"
        pair = _table(pair, where, PAIR_LAW, required=("species", "law"))
        if len(pair["species"]) != 2 or any(n not in names for n in pair["species"]):
            raise CaseError(f"{where}.species = {list(pair['species'])!r} is invalid; allowed: two of the species' "
                            f"names ({', '.join(names)})")
        if pair["law"] not in LAWS:
            raise CaseError(f"{where}.law = {pair['law']!r} is unknown; valid: {', '.join(LAWS)}")
        pairs.append((*pair["species"], pair["law"]))
    try:
        material = None
        if "wall" in c:
            m = _table(c["wall"], "contact.wall", WALL_MATERIAL, required=("youngs_modulus", "poisson_ratio"))
            material = WallMaterial(m["youngs_modulus"], m["poisson_ratio"])
        laws = ContactLaws(c.get("law", DEFAULT_LAW), c.get("wall_law"), tuple(pairs), material,
                           c.get("impact_speed"))
        contact_tables(species, laws, walls=walls)
    except ValueError as exc:
        raise CaseError(f"contact: {exc}") from None
    return laws


def _parse_parallel(top: dict, drum: Drum | None) -> tuple[int, bool | None]:
    """[parallel]: the number of sub-blocks and whether their cuts follow the particles."""
    par = _table(top.get("parallel", {}), "parallel", PARALLEL)
    sub_blocks = par.get("sub_blocks", 1)
    if sub_blocks < 1:
        raise CaseError(f"parallel.sub_blocks = {sub_blocks} is invalid; allowed: an integer >= 1")
    balance = par.get("balance")
    if balance and drum is None:
        raise CaseError("parallel.balance = true is invalid without a [drum]; allowed: it balances the drum's "
                        "axial sub-blocks (a grid case is split by its blocks)")
    return sub_blocks, balance


def _check_drum_walls(drum: Drum, walls: str, grid: dict | None):
    """One set of drum walls: the analytic drum with a drum grid that only carries the
    fluid, or the drum grid's own wall faces, of the drum's size and turning with it."""
    grid_walls = grid is not None and grid.get("walls", True)
    if walls == "analytic":
        if grid_walls and grid["builder"] == "drum":
            raise CaseError("grid.walls: the [drum] has its own analytic walls; give [grid] walls = false "
                            "(the grid carries the fluid only) or [drum] walls = \"grid\"")
        return
    if grid is None or grid["builder"] != "drum" or not grid_walls:
        raise CaseError("drum.walls = 'grid' needs a [grid] with builder = \"drum\" and its walls on")
    import inspect

    import grids.builders
    params = inspect.signature(grids.builders.drum).parameters
    options = grid.get("options", {})
    for key, want in (("diameter", drum.diameter), ("length", drum.length),
                      ("angular_velocity", drum.angular_velocity)):
        got = options.get(key, params[key].default)
        if not isinstance(got, (int, float)) or abs(got - want) > 1e-9 * max(1.0, abs(want)):
            raise CaseError(f"grid.options.{key} = {got!r} is invalid with drum.walls = 'grid'; allowed: the "
                            f"drum's {want:.10g}")
    if any(abs(c) > 0 for c in drum.centre) or tuple(drum.axis) != (1.0, 0.0, 0.0):
        raise CaseError("drum.walls = 'grid' needs the drum at the origin with axis [1, 0, 0], as the drum grid is")


#: the most steps a case may ask for (10,000 s at a step of a microsecond)
MAX_STEPS = 10**10
#: the most cells a grid may ask for, as the product of its integer options (an upper estimate)
MAX_GRID_CELLS = 10**7


#: the largest Verlet skin, in largest diameters (a skin is a margin, not a domain)
MAX_SKIN_DIAMETERS = 10
#: the most cells or bins any figure of the drum analysis may have
MAX_ANALYSIS_CELLS = 10**7


def _check_analysis_sizes(analysis: dict, drum, d_min: float) -> None:
    """The analysis's cells, bins and slices over the drum, counted before any is made;
    Lacey bins that can hold two particles (a smaller cube holds one centre at most, and
    the index, 0/0, is undefined)."""
    if drum is None:
        return
    if analysis.get("lacey_cell", math.inf) < d_min / math.sqrt(3.0):
        raise CaseError(f"analysis.lacey_cell = {analysis['lacey_cell']:g} is invalid; allowed: at least "
                        f"{d_min / math.sqrt(3.0):.3g} m (the smallest diameter / sqrt 3: a smaller bin holds one "
                        f"particle at most, and the mixing index is undefined)")
    D, L = drum.diameter, drum.length
    counts = {"map_cell": lambda c: (L / c) * (D / c), "lacey_cell": lambda c: (L / c) * (D / c) * (D / c) * 8.0,
              "axial_bin": lambda c: L / c}         # (Lacey bins go down to half the cell)
    for key, count in counts.items():
        if key in analysis and not count(analysis[key]) <= MAX_ANALYSIS_CELLS:
            raise CaseError(f"analysis.{key} = {analysis[key]:g} is invalid: {count(analysis[key]):.3g} cells over the "
                            f"drum; allowed: at most {MAX_ANALYSIS_CELLS:.0e}")


def _step_count(duration: float, dt: float, key: str, value: float) -> int:
    """The run's number of steps; more than :data:`MAX_STEPS` is a CaseError naming ``key``."""
    ratio = duration / dt
    if not ratio <= MAX_STEPS:
        raise CaseError(f"{key} = {value:g} is invalid: {ratio:.3g} steps of time.step = {dt:g} s; allowed: at "
                        f"most {MAX_STEPS:.0e} steps ({MAX_STEPS * dt:.3g} s)")
    return max(1, int(round(ratio)))


def _check_grid_options(builder: str, options: dict, params) -> None:
    """Each option of a grid builder typed as its default is, counts >= 1, and the
    product of the counts bounded before anything is allocated."""
    where = f"grid.options ({builder})"
    settable = (int, float, str, tuple)     # the builder parameters a case file can give
    cells = 1
    for key, value in options.items():
        default = params[key].default if key in params else None
        if key not in params or not isinstance(default, settable):
            raise _unknown(where, key, [k for k, p in params.items() if isinstance(p.default, settable)])
        name = f"grid.options.{key}"
        if isinstance(default, tuple):
            kind = "int" if all(isinstance(d, int) for d in default) else "number"
            if not (isinstance(value, list) and len(value) == len(default)):
                raise CaseError(f"{name} = {value!r} is invalid; allowed: a list of {len(default)} "
                                f"{'integers' if kind == 'int' else 'numbers'}")
            values = [_typed(name, v, kind) for v in value]
        else:
            kind = {bool: "bool", int: "int", float: "number", str: "str"}[type(default)]
            values = [_typed(name, value, kind)]
        if kind == "int":
            if min(values) < 1:
                raise CaseError(f"{name} = {value!r} is invalid; allowed: integers >= 1 (cell counts)")
            for v in values:
                cells *= v ** 3 if key == "resolution" else v
    if cells > MAX_GRID_CELLS:
        raise CaseError(f"grid.options: the integer options of {builder} multiply to {cells:.3g} cells; allowed: "
                        f"at most {MAX_GRID_CELLS:.0e}")


def _check_fluid(f: dict, grid, drum) -> dict:
    """Names and combinations of the [fluid] table; the defaults filled in."""
    from particles.fluid_forces import law_codes
    if "medium" in f:
        if f["medium"] not in MEDIA:
            raise CaseError(f"fluid.medium = {f['medium']!r} is unknown; valid: {', '.join(MEDIA)} "
                            "(or give density and viscosity)")
        if "density" in f or "viscosity" in f:
            raise CaseError("fluid: give medium or density and viscosity, not both")
    elif not ("density" in f and "viscosity" in f):
        raise CaseError("fluid: give medium (air, water) or both density and viscosity")
    flow = f.setdefault("flow", "still")
    if flow not in FLOWS:
        raise CaseError(f"fluid.flow = {flow!r} is unknown; valid: {', '.join(FLOWS)}")
    if grid is None:
        raise CaseError("fluid needs a [grid] to live on (for the drum: builder = \"drum\")")
    if flow in ("stokes", "navier-stokes"):
        f.setdefault("inlet_mean_velocity", None)
    if flow == "uniform" and "velocity" not in f:
        raise CaseError("fluid.flow = 'uniform' needs fluid.velocity = [u, v, w]")
    if flow == "solid-body" and "angular_velocity" not in f:
        raise CaseError("fluid.flow = 'solid-body' needs fluid.angular_velocity = [wx, wy, wz]")
    if flow == "file" and "file" not in f:
        raise CaseError("fluid.flow = 'file' needs fluid.file = \"path.vtu\"")
    f.setdefault("drag", "schiller-naumann")
    f.setdefault("lift", "oesterle-bui-dinh")
    f.setdefault("torque", "dennis-singh-ingham")
    f.setdefault("buoyancy", True)
    f.setdefault("method", "mapped")
    if f["method"] not in ("mapped", "physical"):
        raise CaseError(f"fluid.method = {f['method']!r} is unknown; valid: mapped, physical")
    try:
        law_codes(f["drag"], f["lift"], f["torque"])
    except ValueError as exc:
        raise CaseError(f"fluid: {exc}") from None
    if "interval" in f and f["interval"] < 1:
        raise CaseError(f"fluid.interval = {f['interval']} is invalid; allowed: an integer >= 1 (steps)")
    return f


def load_case(spec: str) -> Case:
    """A built-in case by name, or a TOML file by path."""
    if spec in BUILTIN_CASES:
        text = resources.files("coupling").joinpath("cases", f"{spec}.toml").read_text()
        where = spec
    else:
        path = Path(spec)
        text = _read_case_file(path)
        where = str(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{where}: not valid TOML: {exc}") from None
    folder = Path(str(resources.files("coupling").joinpath("cases"))) if spec in BUILTIN_CASES else path.parent
    return parse_case(data, where, folder)


def _read_case_file(path: Path) -> str:
    """The text of a case file; anything that is not a readable UTF-8 file is a CaseError."""
    builtin = f"allowed: a case file (TOML) or a built-in case: {', '.join(BUILTIN_CASES)}"
    try:
        if not path.exists():
            raise CaseError(f"case {str(path)!r} is neither a file nor a built-in case; {builtin}")
        if path.is_dir():
            raise CaseError(f"case {str(path)!r} is a directory; {builtin}")
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise CaseError(f"case {str(path)!r} is not a text file (byte {exc.start} is not UTF-8); "
                        f"allowed: a case file in TOML (UTF-8)") from None
    except (OSError, ValueError) as exc:
        if isinstance(exc, CaseError):
            raise
        raise CaseError(f"case {str(path)!r} cannot be read ({getattr(exc, 'strerror', None) or exc}); "
                        f"{builtin}") from None
