"""The script API, case files and the command line."""
import numpy as np
import pytest

from coupling import CaseError, Simulation, Species, parse_case
from coupling.output import read_snapshot

from conftest import run_cli, tiny_drum


def test_readme_two_sphere_collision():
    glass = Species("glass", diameter=2e-3, density=2500.0, restitution=0.9, friction=0.3,
                    normal_stiffness=1e5)
    sim = Simulation([glass], dt=1e-7, gravity=(0, 0, 0))
    sim.add_particles("glass", positions=[[0, 0, 0], [2.05e-3, 0, 0]],
                      velocities=[[0.5, 0, 0], [-0.5, 0, 0]])
    sim.run(steps=3000)
    s = sim.state()
    assert s["ids"].tolist() == [0, 1]
    e = (s["velocity"][1, 0] - s["velocity"][0, 0]) / 1.0
    assert e == pytest.approx(0.9, rel=5e-3)
    assert len(sim.contacts().pairs) == 0          # they have separated


def test_contacts_report_pairs_overlaps_and_forces():
    sp = Species("s", diameter=2e-3, density=1000.0, restitution=0.5, friction=0.3, normal_stiffness=1e4)
    sim = Simulation([sp], dt=1e-6, gravity=(0, 0, 0))
    sim.add_particles("s", positions=[[0, 0, 0], [1.99e-3, 0, 0], [5e-3, 0, 0]])
    sim.run(steps=1)
    c = sim.contacts()
    assert c.pairs.tolist() == [[0, 1]]
    x = sim.state()["position"]
    assert c.overlap[0] == pytest.approx(2e-3 - np.linalg.norm(x[1] - x[0]), rel=1e-12)
    # repulsive: the force on particle 0 points away from particle 1 (−x), ≈ k δ
    assert c.force[0, 0] == pytest.approx(-1e4 * c.overlap[0], rel=0.05)


def test_unknown_species_name_lists_valid_ones():
    sp = Species("s", diameter=2e-3, density=1000.0, restitution=0.5, friction=0.3, normal_stiffness=1e4)
    sim = Simulation([sp])
    with pytest.raises(ValueError, match=r"species 'glas' is unknown; valid: s"):
        sim.add_particles("glas", positions=[[0, 0, 0]])


CASE = tiny_drum("[output]\nsnapshots = 4\n", duration="0.004")


def _parse(text):
    import tomllib
    return parse_case(tomllib.loads(text))


def test_case_parses_and_counts_steps():
    case = _parse(CASE)
    assert case.steps == 400
    assert case.snapshot_every == 100
    assert case.drum.angular_velocity == pytest.approx(0.93 * 2 * np.pi)


@pytest.mark.parametrize("edit, message", [
    (("[drum]", "[drum]\ndiametre = 1.0"), r"drum: unknown key 'diametre' \(did you mean 'diameter'\?\)"),
    (("step = 1.0e-5", "step = -1.0"), r"time.step = -1.0 is invalid; allowed: a number > 0"),
    (("restitution = 0.77", "restitution = 1.2"), r"restitution = 1.2 is invalid; allowed: 0 < e <= 1"),
    (("counts = { N3 = 40 }", "counts = { N4 = 40 }"), r"fill.counts: unknown key 'N4' \(did you mean 'N3'\?\)"),
    (("density = 1140.0", 'density = "heavy"'), r"species\[0\].density = 'heavy' is invalid; allowed: a number"),
    (("[fill]", '[fill]\nmethod = "poured"'), r"fill.method = 'poured' is unknown; valid: lattice, random"),
])
def test_case_errors_name_the_key(edit, message):
    text = CASE.replace(*edit)
    with pytest.raises(CaseError, match=message):
        _parse(text)


def test_cli_runs_a_case_file_and_writes_paraview_files(tmp_path):
    (tmp_path / "tiny.toml").write_text(CASE)
    out = tmp_path / "out"
    r = run_cli("run", "tiny.toml", "--out", str(out), "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert f"output in {out}" in r.stdout
    snaps = sorted(out.glob("particles_*.vtu"))
    assert len(snaps) == 5
    last = read_snapshot(snaps[-1])
    assert last["position"].shape == (40, 3)
    assert sorted(last["id"].tolist()) == list(range(40))
    assert (out / "bed.png").stat().st_size > 1000
    assert "particles_000004.vtu" in (out / "particles.pvd").read_text()
    # a second run into the same folder is refused and overwrites nothing
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    r2 = run_cli("run", "tiny.toml", "--out", str(out), "--quiet", cwd=tmp_path)
    assert r2.returncode == 2
    assert "exists and is not empty" in r2.stderr
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before


def test_cli_bad_case_is_one_line_exit_2(tmp_path):
    (tmp_path / "bad.toml").write_text(CASE.replace("[drum]", "[drum]\nradius = 0.02"))
    r = run_cli("run", "bad.toml", "--quiet", cwd=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("bfcdem: error: drum: unknown key 'radius'")
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "bfcdem-output").exists()


@pytest.mark.parametrize("counts, arrangement", [([12000, 12000], "mixed"), ([300, 300], "axial"),
                                                  ([0, 500], "layered")])
def test_lattice_fill_packs_mixtures_without_overlap(counts, arrangement):
    from scipy.spatial import cKDTree

    from coupling import Drum, fill_drum
    drum = Drum(0.05, 0.09)
    sp = [Species("small", diameter=1e-3, density=1140.0, restitution=0.77, friction=0.4, normal_stiffness=5e4),
          Species("large", diameter=2e-3, density=1140.0, restitution=0.77, friction=0.4, normal_stiffness=5e4)]
    st = fill_drum(drum, sp, counts, gap=0.1, jitter=0.04, arrangement=arrangement)
    assert np.bincount(st.species, minlength=2).tolist() == counts
    assert drum.contains(st.position, st.radius).all()
    pairs = cKDTree(st.position).query_pairs(2e-3, output_type="ndarray")
    d = np.linalg.norm(st.position[pairs[:, 0]] - st.position[pairs[:, 1]], axis=1)
    assert np.all(d > st.radius[pairs[:, 0]] + st.radius[pairs[:, 1]])
    assert np.all(np.abs(st.velocity) == 0)
    if arrangement == "axial":
        assert st.position[st.species == 0, 0].mean() < 0 < st.position[st.species == 1, 0].mean()


def test_log_lines_unless_quiet(tmp_path):
    (tmp_path / "tiny.toml").write_text(CASE.replace("snapshots = 4", "snapshots = 4\nlog_interval = 0.001"))
    loud = run_cli("run", "tiny.toml", "--out", "loud", cwd=tmp_path)
    assert loud.returncode == 0, loud.stderr
    lines = [line for line in (loud.stdout + loud.stderr).replace("\r", "\n").splitlines()
             if "kinetic energy" in line]
    assert len(lines) == 4                               # 0.004 s of run, one line per 0.001 s
    assert lines[-1].startswith("bfcdem: t = 0.004 s, step 400, ")
    quiet = run_cli("run", "tiny.toml", "--out", "quiet", "--quiet", cwd=tmp_path)
    assert "kinetic energy" not in quiet.stdout + quiet.stderr


def test_default_drum_run_keeps_every_particle_inside(tmp_path):
    """The built-in case, two revolutions of the drum: every snapshot holds all 1,000
    particles, inside the drum (the run's escape guard checks every 100 steps too)."""
    from coupling import Drum
    r = run_cli("run", "--out", "d", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    drum = Drum(0.05, 0.09)
    snaps = sorted((tmp_path / "d").glob("particles_*.vtu"))
    assert len(snaps) >= 40
    for s in snaps:
        st = read_snapshot(s)
        assert sorted(st["id"].tolist()) == list(range(1000))
        assert drum.contains(st["position"], np.zeros(len(st["id"]))).all()


@pytest.mark.parametrize("name, counts", [("drum-default", {"N3": 1000}), ("drum-uniform", {"nylon-1mm": 10000}),
                                          ("drum-case1", {"N3": 150, "A3": 150}),
                                          ("drum-case2", {"N6": 50, "A3": 250}),
                                          ("drum-case1-axial", {"N3": 150, "A3": 150}),
                                          ("drum-case1-rolling-0.02", {"N3": 150, "A3": 150}),
                                          ("drum-case1-rolling-0.1", {"N3": 150, "A3": 150})])
def test_built_in_cases(name, counts):
    from coupling import fill_drum, load_case
    case = load_case(name)
    names = [s.name for s in case.species]
    assert dict(zip(names, case.fill["counts"], strict=True)) == counts
    assert case.sub_blocks == 4
    if name != "drum-default" and name != "drum-uniform":
        # Table 1 of the paper
        table = {"N3": (3.3e-3, 1140.0, 0.77), "N6": (6.4e-3, 1140.0, 0.78), "A3": (3.3e-3, 3600.0, 0.82)}
        for s in case.species:
            assert (s.diameter, s.density, s.restitution) == table[s.name]
            assert (s.normal_stiffness, s.friction) == (5.0e4, 0.4)
        assert case.dt == 1e-5 and case.steps == 4_000_000
        assert case.fluid["medium"] == "air" and case.grid["walls"] is False
        rolling = float(name.rsplit("-", 1)[1]) if "rolling" in name else 0.0
        assert all(s.rolling_friction == rolling and s.mu_roll_wall == rolling for s in case.species)
    if name in ("drum-case1", "drum-case1-axial"):
        st = fill_drum(case.drum, case.species, case.fill["counts"], method=case.fill["method"],
                       arrangement=case.fill["arrangement"], seed=case.fill["seed"])
        # separated across the drum (y) or along it (x): N3 on the minus side, A3 on the
        # plus side, sharing at most the one lattice layer where the count runs out
        axis = 1 if name == "drum-case1" else 0
        layer = np.round(st.position[:, axis] / (1.05 * 3.3e-3)).astype(int)
        shared = set(layer[st.species == 0]) & set(layer[st.species == 1])
        assert len(shared) <= 1
        assert st.position[st.species == 1, axis].mean() - st.position[st.species == 0, axis].mean() > 0.01
