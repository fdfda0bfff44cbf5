"""Domain decomposition over MPI: the same answer on 1, 2 and 4 ranks, nothing lost.

Each case runs in a subprocess under ``mpiexec -n N python -m mpi4py`` (4 ranks are
oversubscribed on a 2-core machine), with a timeout, and is compared bitwise with the
plain serial DEM.
"""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import SMALL_BEAD, case_text, error_lines, run_cli, tiny_drum

pytestmark = pytest.mark.mpi

HERE = Path(__file__).resolve().parent
DRIVER = HERE / "mpi_cases.py"


def mpiexec():
    found = shutil.which("mpiexec", path=os.path.dirname(sys.executable)) or shutil.which("mpiexec")
    if found is None:
        pytest.fail("mpiexec not found: the mpich wheel should install it beside the Python executable")
    return found


def run(case, ranks, out, steps, serial=False, timeout=600, compiled_mpi=True, shared_ghosts=True, extra=()):
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               BFCDEM_COMPILED_MPI="1" if compiled_mpi else "0", BFCDEM_SHARED_GHOSTS="1" if shared_ghosts else "0")
    if serial:
        cmd = [sys.executable, str(DRIVER), case, str(out), "--steps", str(steps), "--serial"]
    else:
        cmd = [mpiexec(), "-n", str(ranks), sys.executable, "-m", "mpi4py", str(DRIVER), case, str(out),
               "--steps", str(steps), *extra]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=HERE.parent)
    assert r.returncode == 0, f"{' '.join(cmd)} failed:\n{r.stdout}\n{r.stderr}"
    return dict(np.load(out))


FIELDS = ("ids", "position", "velocity", "angular_velocity")


@pytest.fixture(scope="module")
def drum_runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("drum")
    serial = run("drum", 1, d / "s.npz", 2000, serial=True)
    runs = {n: run("drum", n, d / f"r{n}.npz", 2000) for n in (1, 2, 4)}
    runs["2, messages"] = run("drum", 2, d / "r2m.npz", 2000, shared_ghosts=False)
    runs["2, python loop"] = run("drum", 2, d / "r2p.npz", 2000, compiled_mpi=False)
    runs["4, balanced"] = run("drum", 4, d / "r4b.npz", 2000, extra=["--balance"])
    return serial, runs


@pytest.mark.parametrize("ranks", [1, 2, 4, "2, messages", "2, python loop", "4, balanced"])
def test_drum_is_bitwise_the_same_on_any_number_of_ranks(drum_runs, ranks):
    """(The parallel step runs in compiled code calling MPI directly, the ghosts read
    from a window of shared memory; "messages" sends them as messages instead, as
    between machines; "python loop" is the same step phase by phase from Python, as on
    an MPI whose handles are not C ints.)"""
    serial, runs = drum_runs
    got = runs[ranks]
    for key in FIELDS:
        assert np.array_equal(got[key], serial[key]), key
    # the contacts in force at the end, as the progress bar and the log lines count
    # them, are the same on any number of ranks (a pair across a cut counted once)
    assert got["contact_count"] == serial["contact_count"] > 0
    # the case really tests something: many contacts, and particles crossing sub-blocks
    assert serial["contacts"] > 10000
    if ranks != 1:
        assert got["migrations"] >= 10
    assert bool(got["compiled_mpi"]) == (ranks != "2, python loop")
    if ranks != 1:
        shared = ranks not in ("2, messages", "2, python loop")
        assert str(got["ghost_refresh"]) == ("shared memory" if shared else "messages")
        assert (got["window_allocations"] >= 1) == shared


def test_a_ghost_window_outgrown_is_allocated_anew(tmp_path):
    """With no room to spare, the ghost windows are outgrown again and again as a train of
    spheres comes up to the cut: every rank allocates a new one at the same rebuild, and
    the answer stays the serial one."""
    serial = run("stream", 1, tmp_path / "s.npz", 2000, serial=True)
    got = run("stream", 2, tmp_path / "r2.npz", 2000, extra=["--window-headroom", "0"])
    for key in FIELDS:
        assert np.array_equal(got[key], serial[key]), key
    assert serial["contacts"] > 100 and got["migrations"] >= 5
    assert str(got["ghost_refresh"]) == "shared memory"
    assert got["window_allocations"] >= 3


@pytest.mark.parametrize("ranks", [2, 4, "2, messages", "2, python loop", "4, balanced"])
def test_ranks_list_their_near_entries_anew_at_the_same_steps(drum_runs, ranks):
    """Each rank lists its own near entries anew, but from the fastest speed of all the
    ranks, so all at the same step and none waits at the next meeting for another's
    pass: how far the particles may have moved since is the same on every rank."""
    _, runs = drum_runs
    moved = runs[ranks]["near_moved"]
    assert moved.min() > 0.0
    assert np.all(moved == moved[0]), moved


def test_contact_history_survives_migration(tmp_path):
    serial = run("belt", 1, tmp_path / "s.npz", 2000, serial=True)
    assert len(serial["pair_keys"]) == 1 and np.linalg.norm(serial["pair_hist"]) > 0
    assert np.all(serial["position"][:, 0] > 0)          # both crossed the cut at x = 0
    for ranks in (2, 4):
        got = run("belt", ranks, tmp_path / f"r{ranks}.npz", 2000)
        assert got["migrations"] == 2
        for key in FIELDS:
            assert np.array_equal(got[key], serial[key]), (ranks, key)
        assert np.array_equal(got["pair_hist"], serial["pair_hist"])
        assert np.array_equal(got["wall_hist"], serial["wall_hist"])


def test_moving_triangles_are_bitwise_the_same_on_two_ranks(tmp_path):
    """A paddle whose triangles turn through the bed, across the cut between the ranks:
    placed from the step count on every rank, it gives the serial run's bits."""
    serial = run("mixer", 1, tmp_path / "s.npz", 1600, serial=True)
    paddle = serial["wall_keys"][:, 1] >= 3                      # elements 0-2: the drum
    assert paddle.sum() > 0 and serial["contacts"] > 1000
    got = run("mixer", 2, tmp_path / "r2.npz", 1600)
    assert got["migrations"] >= 10
    for key in FIELDS:
        assert np.array_equal(got[key], serial[key]), key
    assert got["contact_count"] == serial["contact_count"]


def test_hertz_mindlin_and_mixed_laws_are_bitwise_the_same_on_two_ranks(tmp_path):
    """Hertz–Mindlin pairs and walls beside linear unlike pairs, in the agitated drum."""
    serial = run("hertz", 1, tmp_path / "s.npz", 800, serial=True)
    assert serial["contacts"] > 1000
    got = run("hertz", 2, tmp_path / "r2.npz", 800)
    assert got["migrations"] > 0
    for key in FIELDS:
        assert np.array_equal(got[key], serial[key]), key
    for keys, hist in (("pair_keys", "pair_hist"), ("wall_keys", "wall_hist")):
        # (a pair across the cut is held by both ranks, with the same spring)
        k_got, first_got = np.unique(got[keys], axis=0, return_index=True)
        k_serial, first_serial = np.unique(serial[keys], axis=0, return_index=True)
        assert np.array_equal(k_got, k_serial)
        assert np.array_equal(got[hist][first_got], serial[hist][first_serial])


def test_error_on_one_rank_aborts_the_job(tmp_path):
    script = tmp_path / "fail.py"
    script.write_text(
        "from particles.comm import install_abort_hook\n"
        "install_abort_hook()\n"
        "from particles.comm import world\n"
        "import time\n"
        "if world().Get_rank() == 1:\n"
        "    raise RuntimeError('rank 1 fails')\n"
        "world().Barrier()\n")
    r = subprocess.run([mpiexec(), "-n", "2", sys.executable, str(script)], capture_output=True, text=True,
                       timeout=120, cwd=HERE.parent)
    assert r.returncode != 0
    assert "rank 1 fails" in r.stderr


CASE = tiny_drum("[output]\nsnapshots = 2\n[parallel]\nsub_blocks = 4\n", duration="0.01", length="0.09", count=200)


def test_cli_np_matches_the_serial_run(tmp_path):
    from coupling.output import read_snapshot
    (tmp_path / "tiny.toml").write_text(CASE)
    r1 = run_cli("run", "tiny.toml", "--out", "serial", "--quiet", cwd=tmp_path)
    assert r1.returncode == 0, r1.stderr
    r2 = run_cli("run", "tiny.toml", "--np", "2", "--out", "two", "--quiet", cwd=tmp_path)
    assert r2.returncode == 0, r2.stderr
    assert "on 2 ranks" in r2.stdout
    a = read_snapshot(sorted((tmp_path / "serial").glob("particles_*.vtu"))[-1])
    b = read_snapshot(sorted((tmp_path / "two").glob("particles_*.vtu"))[-1])
    assert np.array_equal(a["id"], b["id"])
    assert np.array_equal(a["position"], b["position"])
    assert np.array_equal(a["velocity"], b["velocity"])


def test_cli_layout_that_does_not_fit_is_a_clear_error(tmp_path):
    (tmp_path / "tiny.toml").write_text(CASE)
    r = run_cli("run", "tiny.toml", "--np", "5", "--quiet", cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip() == ("bfcdem: error: parallel.sub_blocks: 5 ranks for 4 sub-blocks: each rank "
                                "needs at least one sub-block; allowed: 1 to 4 ranks")
    assert not (tmp_path / "bfcdem-output").exists()


def test_an_error_in_the_ranks_prints_one_line_and_exits_2(tmp_path):
    """A case that every rank refuses while building (more particles than the drum
    holds): one line, from rank 0, exit code 2, no abort line, nothing written."""
    (tmp_path / "over.toml").write_text(CASE.replace("N3 = 200", "N3 = 400000"))
    r = run_cli("run", "over.toml", "--np", "2", "--quiet", cwd=tmp_path)
    assert r.returncode == 2
    lines = error_lines(r.stderr)
    assert lines == ["bfcdem: error: fill: the drum holds only 3375 lattice super-cells of edge 0.00347 m; "
                     "the particles asked for need 400000"], r.stderr
    assert not (tmp_path / "bfcdem-output").exists()


PIPE_ESCAPE = case_text("pipe-escape", SMALL_BEAD, """[grid]
builder = "pipe"
options = { radius = 0.01, length = 0.1, cells_around = 8, cells_radial = 2, cells_axial = 8, axial_blocks = 2 }
walls = false
[release]
counts = { s = 2 }
lower = [0.045, -0.002, 0.0]
upper = [0.055, 0.002, 0.001]
velocity = [0.0, 0.0, -2.0]
""", duration="0.01", gravity="[0.0, 0.0, 0.0]")


def test_a_guard_stops_every_rank_with_one_message_and_a_failed_checkpoint(tmp_path):
    """Two beads thrown at 2 m/s through a pipe that only carries the fluid (walls =
    false): on 2 ranks the run stops at the same step everywhere, prints one line,
    gathers the failed state and exits 1, without an abort."""
    from coupling.checkpoint import read_checkpoint
    (tmp_path / "pipe.toml").write_text(PIPE_ESCAPE)
    r = run_cli("run", "pipe.toml", "--np", "2", "--out", "out", "--quiet", cwd=tmp_path)
    assert r.returncode == 1
    lines = error_lines(r.stderr)
    assert len(lines) == 1 and lines[0].startswith("bfcdem: error: step 600: particle id 0 at ["), r.stderr
    assert "has left the grid, not through an inlet or outlet" in lines[0]
    failed = read_checkpoint(tmp_path / "out" / "checkpoint-failed.npz")
    assert failed["meta"]["step"] == 600 and len(failed["particle_ids"]) == 2


def bend_final_snapshot(ranks, folder):
    """The last snapshot of the bend example's first 4000 steps on ``ranks`` ranks."""
    from coupling.output import read_snapshot
    example = HERE.parent / "examples" / "bend_transport.toml"
    out = folder / f"r{ranks}"
    r = run_cli("run", str(example), "--np", str(ranks), "--steps", "4000", "--out", str(out), "--quiet", cwd=folder)
    assert r.returncode == 0, r.stderr
    return read_snapshot(sorted(out.glob("particles_*.vtu"))[-1])


@pytest.fixture(scope="module")
def bend_on_one_rank(tmp_path_factory):
    return bend_final_snapshot(1, tmp_path_factory.mktemp("bend"))


# 4 ranks (oversubscribed here, the longest run of the file) checks nothing that 2 do not
@pytest.mark.parametrize("ranks", [2, pytest.param(4, marks=pytest.mark.slow)])
def test_bend_grid_split_over_ranks_matches_one_rank(bend_on_one_rank, ranks, tmp_path):
    """The bend example (BFC grid walls, Stokes flow, fluid forces) on 2 and 4 ranks
    gives bitwise the particles of 1 rank: a particle that changes rank is located in the
    grid afresh, and location answers independently of where its search started."""
    ref = bend_on_one_rank
    got = bend_final_snapshot(ranks, tmp_path)
    scale = np.abs(ref["position"]).max()
    assert np.array_equal(got["id"], ref["id"])
    assert np.array_equal(got["position"], ref["position"]), np.abs(got["position"] - ref["position"]).max() / scale
    assert np.array_equal(got["velocity"], ref["velocity"])


def test_output_rank_writes_the_same_snapshots(tmp_path):
    """--output-rank: the last rank writes while 2 compute ranks go on; the files are
    bitwise those of a plain 2-rank run."""
    from coupling.output import read_snapshot
    (tmp_path / "tiny.toml").write_text(CASE)
    r1 = run_cli("run", "tiny.toml", "--np", "3", "--output-rank", "--out", "orank", "--quiet", cwd=tmp_path)
    assert r1.returncode == 0, r1.stderr
    assert "2 compute ranks and an output rank" in r1.stdout
    r2 = run_cli("run", "tiny.toml", "--np", "2", "--out", "plain", "--quiet", cwd=tmp_path)
    assert r2.returncode == 0, r2.stderr
    a = sorted((tmp_path / "orank").glob("particles_*.vtu"))
    b = sorted((tmp_path / "plain").glob("particles_*.vtu"))
    assert len(a) == len(b) == 3
    for x, y in zip(a, b, strict=True):
        sa, sb = read_snapshot(x), read_snapshot(y)
        for key in ("id", "position", "velocity", "angular_velocity"):
            assert np.array_equal(sa[key], sb[key]), key
    assert (tmp_path / "orank" / "bed.png").exists()
