"""Pieces the tests share: small cases written as case files, and ``bfcdem`` run in
this process or in a subprocess.

The case builders and runners are plain functions, so that a test module can use them
where a fixture cannot reach (a ``parametrize`` list, a ``__main__`` that prints the
table of docs/bad_inputs.md): ``from conftest import tiny_drum``, which works because
pytest puts this folder on ``sys.path`` for its conftest, as running a test file as a
script does.  The fixtures below wrap them for tests.

The case builders write each number as the case files of the tests always have, so
their text is that of the inline cases they replace, to the character (the bad-input
table edits it by text).
"""
import hashlib
import os
import subprocess
import sys
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import dataclass
from io import StringIO
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


# ----------------------------------------------------------------------- case files

def species_table(name, diameter, density, restitution, friction, normal_stiffness) -> str:
    """One ``[[species]]`` table; the numbers as text, written as given."""
    return (f'[[species]]\nname = "{name}"\ndiameter = {diameter}\ndensity = {density}\n'
            f"restitution = {restitution}\nfriction = {friction}\nnormal_stiffness = {normal_stiffness}\n")


#: the paper's 3.3 mm beads, N3, in the drum cases
N3 = species_table("N3", "3.3e-3", "1140.0", "0.77", "0.4", "5.0e4")
#: a 1 mm bead of water's density, in the pipe cases
SMALL_BEAD = species_table("s", "1.0e-3", "1000.0", "0.5", "0.3", "1.0e3")


def case_text(name: str, species: str, *tables: str, duration: str, gravity: str | None = None) -> str:
    """A case file: its name, [time] with a step of 10 us, the species tables, then the
    other tables as given."""
    time = f"[time]\nstep = 1.0e-5\nduration = {duration}\n" + (f"gravity = {gravity}\n" if gravity else "")
    return f'name = "{name}"\n' + time + species + "".join(tables)


def drum_table(length: str = "0.03") -> str:
    """[drum]: the paper's 5 cm drum at 0.93 rev/s, cut to ``length`` (metres)."""
    return f"[drum]\ndiameter = 0.05\nlength = {length}\nrevolutions_per_second = 0.93\n"


def fill_table(count: int, species: str = "N3") -> str:
    """[fill]: ``count`` particles of ``species`` on the default lattice of the drum."""
    return f"[fill]\ncounts = {{ {species} = {count} }}\n"


def tiny_drum(*tables: str, duration: str = "0.001", length: str = "0.03", count: int = 40) -> str:
    """The small drum case, "tiny": ``count`` N3 beads filled into the drum, then the
    tables given (an [output], a [parallel], ...)."""
    return case_text("tiny", N3, drum_table(length), fill_table(count), *tables, duration=duration)


def box_grid(cells: int) -> str:
    """[grid]: a 2 cm box about the origin of ``cells`` cells a side."""
    return ('[grid]\nbuilder = "box"\noptions = { lower = [-0.01, -0.01, -0.01], upper = [0.01, 0.01, 0.01], '
            f"shape = [{cells}, {cells}, {cells}] }}\n")


def box_release(species: str, count: int) -> str:
    """[release]: ``count`` particles of ``species`` in the central 1 cm cube."""
    return (f"[release]\ncounts = {{ {species} = {count} }}\nlower = [-0.005, -0.005, -0.005]\n"
            "upper = [0.005, 0.005, 0.005]\n")


# ----------------------------------------------------------------------- running it

def error_lines(stderr: str) -> list[str]:
    """The lines of bfcdem's stderr, warnings left out."""
    return [line for line in stderr.splitlines() if not line.startswith("bfcdem: warning:")]


@dataclass(frozen=True)
class Outcome:
    """What a run of ``bfcdem`` in this process gave."""

    code: int
    out: str
    err: str

    @property
    def errors(self) -> list[str]:
        """The lines of stderr, warnings left out."""
        return error_lines(self.err)


def run_in_process(folder, *argv: str) -> Outcome:
    """``bfcdem ARGV`` through :func:`coupling.cli.main` with ``folder`` as the working
    directory (and back after, whatever happens)."""
    from coupling.cli import main
    out, err = StringIO(), StringIO()
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        with redirect_stdout(out), redirect_stderr(err):
            code = main(list(argv))
    finally:
        os.chdir(cwd)
    return Outcome(code, out.getvalue(), err.getvalue())


def run_cli(*args: str, cwd, timeout: float = 300, **kwargs) -> subprocess.CompletedProcess:
    """``python -m coupling.cli ARGS`` in a subprocess in ``cwd``, its output captured as
    text; further keywords (``env``) go to :func:`subprocess.run`."""
    return subprocess.run([sys.executable, "-m", "coupling.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, **kwargs)


def folder_digest(folder) -> dict:
    """Every path below ``folder`` with a digest of its bytes (None for a folder)."""
    folder = Path(folder)
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None
            for p in sorted(folder.rglob("*"))}


# ------------------------------------------------------------------------- fixtures

@pytest.fixture
def tiny_case(tmp_path) -> Path:
    """The tiny drum case as ``case.toml`` in the test's own folder."""
    path = tmp_path / "case.toml"
    path.write_text(tiny_drum())
    return path


@pytest.fixture
def bfcdem():
    """:func:`run_in_process`: ``bfcdem(folder, "run", "case.toml")`` gives an :class:`Outcome`."""
    return run_in_process


@pytest.fixture
def cli():
    """:func:`run_cli`: ``cli("run", "case.toml", cwd=folder)`` in a subprocess."""
    return run_cli
