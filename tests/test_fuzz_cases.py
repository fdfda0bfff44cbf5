"""A property-based fuzzer over case files (hypothesis).

Cases are the built-in ones and three small seeds (a grid box in water, planes, a pipe)
mutated — a key dropped, renamed or retyped; a number made negative, zero, NaN,
infinite, huge, tiny, a string or scaled; a table emptied; a key added with a generated
value — or rescaled (a few numbers times 0.1 to 10: mostly accepted cases), or
generated from the case schema's keys with values of any type; their text is
sometimes cut short or made non-UTF-8.  Every one is run by ``bfcdem run CASE --steps 2``
in-process (``coupling.cli.main``) in a temporary folder, and must

* end with exit code 0 or 2, never with an exception (a traceback);
* on exit 2, print exactly one line, ``bfcdem: error: ...``, and create no output;
* change no file that existed before (the folder is hashed before and after).

The default test is derandomised with a small fixed budget (:data:`SUITE_EXAMPLES`);
``-m fuzz`` (marked slow too) runs :data:`LONG_EXAMPLES` and prints the tally.

The fuzzer does not pick the flows that need a finite-element solve ("stokes",
"navier-stokes"): each costs seconds to minutes and they have tests of their own.
"""
import hashlib
import json
import math
import string
import tempfile
import tomllib
from collections import Counter
from importlib import resources
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.configuration import set_hypothesis_home_dir

from coupling import case as case_module
from coupling.case import BUILTIN_CASES

from conftest import REPO, SMALL_BEAD, box_grid, box_release, case_text, folder_digest, run_in_process, species_table

# hypothesis keeps a cache of its own; it goes to the temporary folder, not the repository
set_hypothesis_home_dir(Path(tempfile.gettempdir()) / "bfcdem-hypothesis")

SUITE_EXAMPLES = 40
LONG_EXAMPLES = 600

GRID_IN_WATER = case_text(
    "box-in-water", species_table("bead", "1.0e-3", "2500.0", "0.5", "0.3", "1.0e3"), box_grid(3),
    '[fluid]\nmedium = "water"\nflow = "uniform"\nvelocity = [0.0, 0.0, 0.01]\n', box_release("bead", 10),
    duration="0.01")

PLANES = """name = "planes"
[time]
step = 1.0e-5
duration = 0.01
[[species]]
name = "glass"
diameter = 2.0e-3
density = 2500.0
restitution = 0.9
friction = 0.3
normal_stiffness = 1.0e4
[[walls]]
type = "plane"
point = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 1.0]
[[walls]]
type = "plane"
point = [0.0, 0.0, 0.05]
normal = [0.0, 0.0, -1.0]
velocity = [0.1, 0.0, 0.0]
[release]
counts = { glass = 20 }
lower = [-0.02, -0.02, 0.002]
upper = [0.02, 0.02, 0.03]
velocity = [0.0, 0.0, -0.5]
"""

PIPE = case_text("pipe", SMALL_BEAD, """[grid]
builder = "pipe"
options = { radius = 0.01, length = 0.05, cells_around = 8, cells_radial = 2, cells_axial = 4 }
[fluid]
medium = "air"
flow = "uniform"
velocity = [0.5, 0.0, 0.0]
[release]
counts = { s = 5 }
lower = [0.01, -0.004, -0.004]
upper = [0.02, 0.004, 0.004]
""", duration="0.01")


def seeds() -> dict[str, dict]:
    texts = {name: resources.files("coupling").joinpath("cases", f"{name}.toml").read_text()
             for name in BUILTIN_CASES}
    texts.update({"grid-in-water": GRID_IN_WATER, "planes": PLANES, "pipe": PIPE})
    return {name: tomllib.loads(text) for name, text in texts.items()}


SEEDS = seeds()

# --------------------------------------------------------------------------- values

KNOWN_NAMES = sorted({*case_module.SCHEMA, *case_module.TIME, *case_module.SPECIES, *case_module.DRUM,
                      *case_module.PLANE, *case_module.FILL, *case_module.OUTPUT, *case_module.ANALYSIS,
                      *case_module.NEIGHBOURS, *case_module.PARALLEL, *case_module.GRID, *case_module.FLUID,
                      *case_module.RELEASE, "plane", "lattice", "random", "mixed", "axial", "sided", "layered",
                      "box", "drum", "pipe", "pipe_bend", "t_junction", "air", "water", "still", "uniform",
                      "solid-body", "file", "stokes", "schiller-naumann", "none", "rubinow-keller",
                      "oesterle-bui-dinh", "dennis-singh-ingham", "mapped", "physical", "N3", "A3", "N6",
                      "shape", "lower", "upper", "cells_around", "cells_radial", "cells_axial", "resolution",
                      "axial_blocks", "radius", "length", "core_fraction"} - {"navier-stokes"})
#: the flows that need a finite-element solve are left out (see the module docstring)
EXPENSIVE = {"stokes", "navier-stokes"}
ALPHABET = string.ascii_letters + string.digits + " _-.é/\\\"'[]{}=#\t"

texts = st.one_of(st.sampled_from(KNOWN_NAMES), st.text(ALPHABET, max_size=12))
floats = st.one_of(
    st.sampled_from([0.0, -0.0, -1.0, 1.0, 1e-300, -1e-300, 1e300, -1e300, math.inf, -math.inf, math.nan,
                     5e-324, 1e-5, 3.3e-3, 0.05, 2.0, 1e6]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-10.0, max_value=10.0))
ints = st.one_of(st.sampled_from([0, -1, 1, 2, 3, 4, 40, 10**6, 2**62, -2**63]), st.integers(-5, 200))
scalars = st.one_of(floats, ints, st.booleans(), texts)
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(texts, inner, max_size=4)), max_leaves=8)


def numeric_mutations(x):
    """What a number is made into: wild values and types, and plausible scalings."""
    wild = [-x if x else -1.0, 0, 0.0, math.nan, math.inf, -math.inf, 1e300, 10**12, 1e-300, str(x), [x, x],
            {"value": x}]
    scaled = [type(x)(x * f) for f in (0.1, 0.5, 2, 10, 1000) if isinstance(x, float) or float(x * f).is_integer()]
    return st.sampled_from(wild + scaled)

# -------------------------------------------------------------------------- mutations


def paths(node, prefix=()):
    """Every path to a table entry or list item below ``node``."""
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, child in items:
        yield prefix + (key,)
        yield from paths(child, prefix + (key,))


def parent_of(root, path):
    node = root
    for key in path[:-1]:
        node = node[key]
    return node


def cheap(value) -> bool:
    return not (isinstance(value, str) and value in EXPENSIVE)


@st.composite
def mutated(draw):
    """A built-in case or seed with 1 to 3 mutations."""
    name = draw(st.sampled_from(sorted(SEEDS)))
    data = json.loads(json.dumps(SEEDS[name]))          # a deep copy
    for _ in range(draw(st.sampled_from([1, 1, 1, 2, 3]))):
        every = list(paths(data))
        if not every:
            break
        path = draw(st.sampled_from(every))
        parent, key = parent_of(data, path), path[-1]
        value = parent[key]
        kind = draw(st.sampled_from(["drop", "rename", "retype", "number", "empty", "add"]))
        if kind == "drop":
            del parent[key]
        elif kind == "rename" and isinstance(parent, dict):
            parent[draw(texts)] = parent.pop(key)
        elif kind == "number" and isinstance(value, (int, float)) and not isinstance(value, bool):
            parent[key] = draw(numeric_mutations(value))
        elif kind == "empty" and isinstance(value, (dict, list)):
            parent[key] = type(value)()
        elif kind == "add" and isinstance(value, dict):
            value[draw(texts)] = draw(values.filter(cheap))
        else:
            parent[key] = draw(values.filter(cheap))
    return f"mutated {name}", data


@st.composite
def rescaled(draw):
    """A built-in case or seed with one to three of its numbers scaled by 0.1 to 10:
    mostly accepted, so that the runs themselves are exercised."""
    name = draw(st.sampled_from(sorted(SEEDS)))
    data = json.loads(json.dumps(SEEDS[name]))
    numbers = [p for p in paths(data) if isinstance(parent_of(data, p)[p[-1]], float)]
    for path in draw(st.lists(st.sampled_from(numbers), min_size=1, max_size=3)):
        parent = parent_of(data, path)
        parent[path[-1]] *= draw(st.sampled_from([0.1, 0.3, 0.5, 2.0, 3.0, 10.0]))
    return f"rescaled {name}", data


@st.composite
def generated(draw):
    """A case made of the schema's tables and keys (and some others) with values of any type."""
    tables = {"time": case_module.TIME, "drum": case_module.DRUM, "fill": case_module.FILL,
              "output": case_module.OUTPUT, "grid": case_module.GRID, "fluid": case_module.FLUID,
              "release": case_module.RELEASE, "parallel": case_module.PARALLEL, "analysis": case_module.ANALYSIS,
              "neighbours": case_module.NEIGHBOURS}
    data = {"species": [json.loads(json.dumps(SEEDS["drum-default"]["species"][0]))]}
    for table in draw(st.lists(st.sampled_from(sorted(tables)), max_size=6, unique=True)):
        keys = draw(st.lists(st.sampled_from(sorted(tables[table])), max_size=5, unique=True))
        data[table] = {k: draw(values.filter(cheap)) for k in keys}
    if draw(st.booleans()):
        data[draw(texts)] = draw(values.filter(cheap))
    return "generated", data


# --------------------------------------------------------------------------- TOML out

def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v) if -2**63 <= v < 2**63 else json.dumps(str(v))
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{toml_value(str(k))} = {toml_value(x)}" for k, x in v.items()) + "}"


def toml_text(data: dict) -> str:
    """Every top-level key on one line, tables inline (TOML reads them as tables)."""
    return "".join(f"{toml_value(str(k))} = {toml_value(v)}\n" for k, v in data.items())


@st.composite
def case_files(draw):
    """(what, bytes of the case file)."""
    what, data = draw(st.one_of(mutated(), mutated(), rescaled(), generated()))
    text = toml_text(data).encode()
    damage = draw(st.sampled_from(["none"] * 8 + ["cut", "bytes"]))
    if damage == "cut":
        text = text[: draw(st.integers(0, len(text)))]
    elif damage == "bytes":
        at = draw(st.integers(0, len(text)))
        text = text[:at] + draw(st.binary(min_size=1, max_size=4)) + text[at:]
    return f"{what} ({damage})", text


# ----------------------------------------------------------------------------- checks

def repository_digest() -> str:
    """The project's own files (not the environment, caches or test output)."""
    skip = {".git", ".venv", "__pycache__", ".pytest_cache", ".hypothesis", "bfcdem-output", "bfcdem.egg-info"}
    h = hashlib.sha256()
    for p in sorted(REPO.rglob("*")):
        if p.is_file() and not skip & set(p.relative_to(REPO).parts):
            h.update(str(p.relative_to(REPO)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def run_case_file(folder: Path, text: bytes) -> tuple[int, str]:
    """Run ``text`` as a case in ``folder`` (which holds nothing else but a file of its
    own); check the rules; return (exit code, the error line or '')."""
    (folder / "case.toml").write_bytes(text)
    (folder / "notes.txt").write_text("a file of the user's that must stay as it is\n")
    before = folder_digest(folder)
    run = run_in_process(folder, "run", "case.toml", "--out", "out", "--steps", "2", "--quiet")
    code, errors = run.code, run.errors
    assert code in (0, 2), (code, run.err)
    assert all(line.startswith("bfcdem: ") for line in run.err.splitlines()), run.err
    after = folder_digest(folder)
    new = {k for k in after if k not in before}
    assert {k: after[k] for k in before} == before, "an existing file changed"
    if code == 2:
        assert len(errors) == 1 and errors[0].startswith("bfcdem: error: "), run.err
        assert not new, f"exit 2 but written: {sorted(new)}"
        return 2, errors[0]
    assert not errors, run.err
    assert all(k == "out" or k.startswith("out/") for k in new), sorted(new)
    return 0, ""


def fuzz(tmp_path_factory, tally, examples, derandomize):
    @settings(max_examples=examples, derandomize=derandomize, deadline=None, database=None,
              suppress_health_check=list(HealthCheck), print_blob=True)
    @given(case_files())
    def one(case):
        what, text = case
        folder = tmp_path_factory.mktemp("fuzz")
        code, line = run_case_file(folder, text)
        tally[(what.split(" (")[0].split(" ")[0], code)] += 1
        tally["examples"] += 1

    one()


def test_fuzzed_case_files_exit_0_or_2_with_one_line(tmp_path_factory):
    before = repository_digest()
    tally = Counter()
    fuzz(tmp_path_factory, tally, SUITE_EXAMPLES, derandomize=True)
    assert tally["examples"] == SUITE_EXAMPLES
    assert tally[("rescaled", 0)] > 0 and tally[("mutated", 2)] > 0     # both outcomes are exercised
    assert repository_digest() == before


@pytest.mark.slow
@pytest.mark.fuzz
def test_fuzzed_case_files_long_run(tmp_path_factory):
    import time
    before = repository_digest()
    tally = Counter()
    t0 = time.perf_counter()
    fuzz(tmp_path_factory, tally, LONG_EXAMPLES, derandomize=False)
    print(f"\nfuzzed {tally['examples']} case files in {time.perf_counter() - t0:.0f} s: "
          + ", ".join(f"{k[0]} exit {k[1]}: {v}" for k, v in sorted(tally.items(), key=str) if k != "examples"))
    assert tally["examples"] >= 500
    assert repository_digest() == before
