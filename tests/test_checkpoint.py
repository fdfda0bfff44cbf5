"""Checkpoints: a restarted run continues bitwise as if never stopped."""
import math
import warnings

import numpy as np
import pytest

from coupling.checkpoint import read_checkpoint, restore, write_checkpoint
from coupling.fill import fill_drum
from particles.dem import DEM
from particles.species import Species
from particles.timestep import ContactResolutionWarning
from particles.walls import Drum

from conftest import case_text, drum_table, fill_table, species_table


def make(st):
    # soft springs: a bed of lasting contacts, so that many springs cross the restart
    sp = [Species("N3", 3.3e-3, 1140.0, 0.77, 0.4, 500.0), Species("A3", 3.3e-3, 3600.0, 0.82, 0.4, 500.0)]
    drum = Drum(0.05, 0.09, angular_velocity=0.93 * 2 * math.pi)
    if st is None:
        st = fill_drum(drum, sp, [150, 150], seed=4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContactResolutionWarning)
        return DEM(sp, st, walls=[drum], dt=1e-5)


def by_id(dem):
    o = np.argsort(dem.state.ids)
    v, w = dem.synchronized_velocities()
    return dem.state.position[o], v[o], w[o]


def test_restart_continues_bitwise(tmp_path):
    straight = make(None)
    straight.step(40000)
    first = make(None)
    first.step(20000)
    path = write_checkpoint(tmp_path / "run.npz", first, case_source={"name": "test"})
    assert not (tmp_path / "run.npz.tmp").exists()
    data = read_checkpoint(path)
    assert data["meta"]["step"] == 20000 and data["meta"]["case"] == {"name": "test"}
    assert len(data["pair_keys"]) > 100 and len(data["wall_keys"]) > 20   # springs to carry over
    again = restore(make(None), data)
    assert again.step_count == 20000
    again.step(20000)
    assert again.time == straight.time
    for a, b in zip(by_id(again), by_id(straight), strict=True):
        assert np.array_equal(a, b)


def hertz_bed(st):
    """The two-species bed of ``make`` in contact under the Hertz–Mindlin law (soft
    material: lasting contacts), the unlike pairs under the linear law."""
    from particles.laws import ContactLaws, WallMaterial
    sp = [Species("N3", 3.3e-3, 1140.0, 0.77, 0.4, 500.0, youngs_modulus=2e6, poisson_ratio=0.3),
          Species("A3", 3.3e-3, 3600.0, 0.82, 0.4, 500.0, youngs_modulus=5e6, poisson_ratio=0.25)]
    drum = Drum(0.05, 0.09, angular_velocity=0.93 * 2 * math.pi)
    if st is None:
        st = fill_drum(drum, sp, [150, 150], seed=4)
    laws = ContactLaws("hertz-mindlin", pair_laws=(("A3", "N3", "linear"),), wall_material=WallMaterial(1e7, 0.3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContactResolutionWarning)
        return DEM(sp, st, walls=[drum], dt=1e-5, law=laws)


def test_restart_with_hertz_mindlin_continues_bitwise(tmp_path):
    straight = hertz_bed(None)
    straight.step(20000)
    first = hertz_bed(None)
    first.step(10000)
    data = read_checkpoint(write_checkpoint(tmp_path / "run.npz", first, case_source={"name": "hertz"}))
    assert len(data["pair_keys"]) > 100 and len(data["wall_keys"]) > 20
    again = restore(hertz_bed(None), data)
    again.step(10000)
    for a, b in zip(by_id(again), by_id(straight), strict=True):
        assert np.array_equal(a, b)


def mixer(st):
    """A paddle (a closed box mesh, its triangles turning at 2 rev/s about the drum's axis)
    stirring 200 beads in the drum, which turns the other way."""
    import grids
    from particles.walls import Triangles
    sp = [Species("N3", 3.3e-3, 1140.0, 0.77, 0.4, 500.0)]
    drum = Drum(0.05, 0.09, angular_velocity=-0.93 * 2 * math.pi)
    paddle = grids.box_surface((-0.04, -0.001, -0.02), (0.04, 0.001, 0.02))
    wall = Triangles(paddle.vertices, angular_velocity=(4 * math.pi, 0, 0), origin=(0, 0, 0), name="paddle",
                     moves=True)
    if st is None:
        st = fill_drum(drum, sp, [400], seed=5)
        st = st.take(np.flatnonzero(np.abs(st.position[:, 1]) > 0.001 + 0.6 * 3.3e-3)[:200])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContactResolutionWarning)
        return DEM(sp, st, walls=[drum, wall], dt=1e-5)


def test_restart_with_moving_triangles_continues_bitwise(tmp_path):
    """The paddle is placed from the step count, which the checkpoint holds: a restart
    lands on the same triangles and continues bitwise."""
    straight = mixer(None)
    straight.step(15000)
    first = mixer(None)
    first.step(7000)
    data = read_checkpoint(write_checkpoint(tmp_path / "run.npz", first, case_source={"name": "mixer"}))
    paddle = data["wall_keys"][:, 1] >= 3                        # elements 0-2: the drum
    assert paddle.sum() > 0 and (~paddle).sum() > 0               # springs on the paddle cross the restart
    again = restore(mixer(None), data)
    again.step(8000)
    assert again.time == straight.time
    np.testing.assert_array_equal(again.walls.element_params, straight.walls.element_params)
    for a, b in zip(by_id(again), by_id(straight), strict=True):
        assert np.array_equal(a, b)


def test_a_torn_write_leaves_the_last_checkpoint(tmp_path):
    dem = make(None)
    dem.step(100)
    path = write_checkpoint(tmp_path / "run.npz", dem)
    good = path.read_bytes()
    # a write killed half-way leaves only its temporary file behind
    (tmp_path / "run.npz.tmp").write_bytes(good[: len(good) // 2])
    assert read_checkpoint(path)["meta"]["step"] == 100
    (tmp_path / "broken.npz").write_bytes(good[: len(good) // 2])
    with pytest.raises(ValueError, match="cannot be read"):
        read_checkpoint(tmp_path / "broken.npz")


def ck_case(duration: str) -> str:
    """The case "ck": 150 N3 beads on soft springs (500 N/m) in the short drum, 4 snapshots."""
    return case_text("ck", species_table("N3", "3.3e-3", "1140.0", "0.77", "0.4", "500.0"), drum_table(),
                     fill_table(150), "[output]\nsnapshots = 4\n", duration=duration)


def last_snapshot(folder):
    from coupling.output import read_snapshot
    return read_snapshot(sorted(folder.glob("particles_*.vtu"))[-1])


def same(a, b):
    return all(np.array_equal(a[k], b[k]) for k in ("id", "position", "velocity", "angular_velocity"))


def test_cli_restart_continues_bitwise(tmp_path, cli):
    (tmp_path / "ck.toml").write_text(ck_case("0.05"))
    assert cli("run", "ck.toml", "--out", "A", "--quiet", cwd=tmp_path).returncode == 0
    assert cli("run", "ck.toml", "--out", "B", "--steps", "2500", "--quiet", cwd=tmp_path).returncode == 0
    r = cli("run", "--restart", "B/checkpoint.npz", "--out", "C", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "2500 steps" in r.stdout                    # the rest of the case's 5,000
    assert same(last_snapshot(tmp_path / "A"), last_snapshot(tmp_path / "C"))


def stop_with_sigterm(tmp_path, extra, sig=None):
    """Start ck.toml into T, send SIGTERM (or ``sig``) once its second snapshot is there;
    check it stopped with a checkpoint, the signal's exit code and no abort line."""
    import signal
    import subprocess
    import sys
    import time
    p = subprocess.Popen([sys.executable, "-m", "coupling.cli", "run", "ck.toml", *extra, "--out", "T", "--quiet"],
                         cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 180
    while not (tmp_path / "T" / "particles_000001.vtu").exists():
        assert time.time() < deadline and p.poll() is None, "the run ended before it could be stopped"
        time.sleep(0.05)
    sig = signal.SIGTERM if sig is None else sig
    p.send_signal(sig)
    out, err = p.communicate(timeout=180)
    assert p.returncode == 128 + sig, err
    assert "checkpoint written" in err
    assert "Abort" not in err and "BAD TERMINATION" not in out + err, err


def test_sigterm_writes_a_checkpoint_that_restarts(tmp_path, cli):
    (tmp_path / "ck.toml").write_text(ck_case("2.0"))
    stop_with_sigterm(tmp_path, [])
    r = cli("run", "--restart", "T/checkpoint.npz", "--out", "R", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    straight = cli("run", "ck.toml", "--out", "S", "--quiet", cwd=tmp_path)
    assert straight.returncode == 0
    assert same(last_snapshot(tmp_path / "S"), last_snapshot(tmp_path / "R"))


def test_restart_from_a_bad_file_is_one_line(tmp_path, cli):
    (tmp_path / "junk.npz").write_bytes(b"not a checkpoint")
    r = cli("run", "--restart", "junk.npz", "--quiet", cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.startswith("bfcdem: error: --restart: 'junk.npz' is not a checkpoint (not an .npz archive)")
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.mpi
def test_restart_onto_a_different_number_of_ranks(tmp_path, cli):
    """Checkpoints written on 2 ranks continue on 1 and on 2, one written on 1 continues
    on 2: all end bitwise at the straight run's final state."""
    (tmp_path / "ck.toml").write_text(ck_case("0.05") + "[parallel]\nsub_blocks = 2\n")
    assert cli("run", "ck.toml", "--out", "S", "--quiet", cwd=tmp_path).returncode == 0
    for write_np, read_np in ((2, 1), (1, 2), (2, 2)):
        half = f"half{write_np}"
        if not (tmp_path / half).exists():
            r = cli("run", "ck.toml", "--np", str(write_np), "--out", half, "--steps", "2500", "--quiet",
                    cwd=tmp_path)
            assert r.returncode == 0, r.stderr
        rest = f"rest{write_np}{read_np}"
        r = cli("run", "--restart", f"{half}/checkpoint.npz", "--np", str(read_np), "--out", rest, "--quiet",
                cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        assert same(last_snapshot(tmp_path / "S"), last_snapshot(tmp_path / rest)), (write_np, read_np)


def test_sigkill_leaves_the_last_checkpoint_readable_and_restartable(tmp_path, cli):
    """Checkpoints every 100 steps; the run is killed outright (no handler can run) at
    two moments while it writes them: the checkpoint left is whole and restarts."""
    import signal
    import subprocess
    import sys
    import time
    text = ck_case("2.0").replace("snapshots = 4", "snapshots = 4\ncheckpoint_interval = 0.001")
    (tmp_path / "ck.toml").write_text(text)
    for k, wait in enumerate((0.3, 0.9)):
        out = tmp_path / f"K{k}"
        p = subprocess.Popen([sys.executable, "-m", "coupling.cli", "run", "ck.toml", "--out", out.name, "--quiet"],
                             cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.time() + 120
        while not (out / "checkpoint.npz").exists():
            assert time.time() < deadline and p.poll() is None
            time.sleep(0.01)
        time.sleep(wait)
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=60)
        data = read_checkpoint(out / "checkpoint.npz")
        assert data["meta"]["step"] % 100 == 0 and data["meta"]["step"] > 0
        r = cli("run", "--restart", f"{out.name}/checkpoint.npz", "--out", f"R{k}", "--steps", "200", "--quiet",
                cwd=tmp_path)
        assert r.returncode == 0, r.stderr


@pytest.mark.mpi
def test_ctrl_c_to_a_two_rank_run_writes_a_checkpoint_that_restarts(tmp_path, cli):
    """``bfcdem run --np 2`` stopped by SIGINT (Ctrl-C): every rank stops at the same
    step, the checkpoint is written, exit code 130 and no abort line; the restart on 2
    ranks ends where the straight run ends."""
    import signal
    (tmp_path / "ck.toml").write_text(ck_case("2.0") + "[parallel]\nsub_blocks = 2\n")
    stop_with_sigterm(tmp_path, ["--np", "2"], signal.SIGINT)
    stopped_at = read_checkpoint(tmp_path / "T" / "checkpoint.npz")["meta"]["step"]
    assert 0 < stopped_at < 200000
    r = cli("run", "--restart", "T/checkpoint.npz", "--np", "2", "--out", "R", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    straight = cli("run", "ck.toml", "--out", "S", "--quiet", cwd=tmp_path)
    assert straight.returncode == 0
    assert same(last_snapshot(tmp_path / "S"), last_snapshot(tmp_path / "R"))


@pytest.mark.mpi
def test_a_run_with_an_output_rank_checkpoints_stops_and_restarts(tmp_path, cli):
    """``--output-rank``: the compute ranks write the checkpoints (the output rank flushes
    its samples first); SIGTERM stops the job with a checkpoint, the output rank writes
    what it has and ends; the restart, with an output rank again, ends where the straight
    run ends, and the samples of the two parts join without a gap."""
    from coupling.samples import read_samples
    text = (ck_case("2.0") + "[parallel]\nsub_blocks = 2\n").replace(
        "snapshots = 4", "snapshots = 4\nsample_interval = 0.01")
    (tmp_path / "ck.toml").write_text(text)
    stop_with_sigterm(tmp_path, ["--np", "3", "--output-rank"])
    stopped = read_checkpoint(tmp_path / "T" / "checkpoint.npz")["meta"]["step"]
    assert 0 < stopped < 200000
    first = read_samples(tmp_path / "T")          # every sample up to the stop is on disk
    assert stopped - 1000 < round(first.time[-1] / 1e-5) <= stopped
    r = cli("run", "--restart", "T/checkpoint.npz", "--np", "3", "--output-rank", "--out", "R", "--quiet",
            cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    straight = cli("run", "ck.toml", "--out", "S", "--quiet", cwd=tmp_path)
    assert straight.returncode == 0
    assert same(last_snapshot(tmp_path / "S"), last_snapshot(tmp_path / "R"))
    joined, whole = read_samples(tmp_path / "T", tmp_path / "R"), read_samples(tmp_path / "S")
    on_schedule = np.rint(joined.time / 1e-5).astype(np.int64) % 1000 == 0   # (the restart adds its start)
    assert np.array_equal(joined.time[on_schedule], whole.time)
    assert np.array_equal(joined.position[on_schedule], whole.position)
