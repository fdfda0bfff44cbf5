"""The paper's case-2 shortened, end to end: run, samples, analysis, figures — on one
rank, on two, and with an output rank — and the results page drawn from such runs."""
import json
import os
from pathlib import Path

import numpy as np
import pytest

from coupling.cli import main
from coupling.samples import read_samples

from conftest import run_cli

HERE = Path(__file__).resolve().parent
STEPS = 3000            # 0.03 s: four samples 0.01 s apart

FIGURES = ("maps.png", "axial_profiles.png", "lacey.png", "end_slices.png", "repose.png", "top_views.png")
TABLES = ("maps_N6.csv", "maps_A3.csv", "axial_profiles.csv", "lacey.csv", "end_slices.csv", "repose.csv")


def mpi_run(args, n, tmp_path):
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    r = run_cli(*args, "--np", str(n), cwd=tmp_path, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("case2") / "run"
    assert main(["run", "drum-case2", "--steps", str(STEPS), "--out", str(out), "--quiet"]) == 0
    return out


def test_shortened_case2_gives_its_maps_and_indices(serial_run, capsys):
    out = serial_run
    report = out / "analysis"
    for name in FIGURES + TABLES + ("summary.json",):
        assert (report / name).stat().st_size > 0, name
    summary = json.loads((report / "summary.json").read_text())
    # the run ends long before t = 20 s: its second half is averaged, and the page says so
    assert summary["window"]["from"] == pytest.approx(0.015) and summary["window"]["to"] == pytest.approx(0.03)
    assert summary["notes"] and "before the averaging window" in summary["notes"][0]
    assert summary["counts"] == {"N6": 50, "A3": 250}
    assert summary["end_slices"]["species"] == "N6"
    assert summary["end_slices"]["overall_fraction"] == pytest.approx(50 / 300)
    assert summary["end_slices"]["width"] == pytest.approx(1.5 * 6.4e-3)
    # at rest after a random fill: well mixed, no segregation yet
    assert summary["lacey"]["first"] > 0.7
    assert 0.5 < summary["end_slices"]["ratio"] < 1.5
    # the maps hold every sampled position of each species once
    for name, count in (("N6", 50), ("A3", 250)):
        table = np.loadtxt(report / f"maps_{name}.csv", delimiter=",", skiprows=1)
        assert table.shape == (36 * 20, 3)
        assert table[:, 2].sum() == pytest.approx(1.0)
        assert np.all(np.isclose(table[:, 2] * count * 2, np.round(table[:, 2] * count * 2)))
    lacey = np.loadtxt(report / "lacey.csv", delimiter=",", skiprows=1)
    assert lacey.shape == (4, 5) and np.allclose(lacey[:, 0], [0.0, 0.01, 0.02, 0.03])
    samples = read_samples(out)
    assert samples.position.shape == (4, 300, 3) and np.isfinite(samples.position).all()
    record = json.loads((out / "run.json").read_text())
    assert record["steps"] == STEPS and record["ranks"] == 1 and record["particles"] == 300
    # drawn again, over a window given on the command line, into another folder
    capsys.readouterr()
    assert main(["analyse", str(out), "--average-from", "0.0", "--out", str(out / "again")]) == 0
    again = json.loads((out / "again" / "summary.json").read_text())
    assert again["window"]["frames"] == 4 and not again["notes"]
    assert "N6 in the end slices" in capsys.readouterr().out


def test_analyse_bad_input(serial_run, tmp_path, capsys):
    assert main(["analyse", str(tmp_path / "nowhere")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["analyse", str(tmp_path)]) == 2
    assert "has no position samples" in capsys.readouterr().err
    assert main(["analyse", str(serial_run), "--average-from", "0.02", "--average-to", "0.01",
                 "--out", str(tmp_path / "x")]) == 2
    assert "--average-to = 0.01 is invalid" in capsys.readouterr().err


def test_samples_are_the_same_on_two_ranks_and_with_an_output_rank(serial_run, tmp_path):
    """Decomposition changes nothing: the 2-rank run's samples equal the serial run's bit
    for bit; so do those written by an output rank."""
    serial = read_samples(serial_run)
    mpi_run(["run", "drum-case2", "--steps", str(STEPS), "--out", "two", "--quiet"], 2, tmp_path)
    two = read_samples(tmp_path / "two")
    assert np.array_equal(two.time, serial.time)
    assert np.array_equal(two.position, serial.position)
    assert np.array_equal(two.velocity, serial.velocity)
    assert (tmp_path / "two" / "analysis" / "summary.json").exists()
    mpi_run(["run", "drum-case2", "--steps", str(STEPS), "--out", "writer", "--quiet", "--output-rank"], 3,
            tmp_path)
    writer = read_samples(tmp_path / "writer")
    assert np.array_equal(writer.position, serial.position)
    assert (tmp_path / "writer" / "analysis" / "maps.png").exists()
    assert json.loads((tmp_path / "writer" / "run.json").read_text())["ranks"] == 2


def test_results_page_from_shortened_runs(tmp_path):
    """``bfcdem results``' pieces on two shortened studies (a screen point and case-2, one
    seed each): the members run, are pooled, and the page links figures that exist; a
    second pass reuses the finished members; an unfinished member is not silently used."""
    from coupling import results
    from coupling.results_page import write_page
    runs, docs = tmp_path / "runs", tmp_path / "docs"
    studies = (results.screen_studies()[0], next(s for s in results.STUDIES if s.name == "case2"))
    folders = results.run_studies(runs, studies, seeds=1, steps=1000, jobs=2, log=lambda *a: None)
    pooled = results.analyse_studies(folders, studies, log=lambda *a: None)
    page_path = write_page(pooled, folders, studies, runs, docs, shortened=True)
    page = page_path.read_text()
    assert "**These runs are shortened**" in page
    assert "## The calibration screen" in page and "## case-2" in page
    assert pooled["case2"]["end_slices"]["overall_fraction"]["mean"] == pytest.approx(50 / 300)
    for study in folders.values():
        assert json.loads((study / "seed-1" / "run.json").read_text())["steps"] == 1000
    links = [line.split("](")[1].rstrip(")") for line in page.splitlines() if line.startswith("![")]
    assert links
    for link in links:
        assert (docs / link).stat().st_size > 0, link
    stamp = (runs / "case2" / "seed-1" / "run.json").stat().st_mtime
    results.run_studies(runs, studies, seeds=1, steps=1000, jobs=2, log=lambda *a: None)
    assert (runs / "case2" / "seed-1" / "run.json").stat().st_mtime == stamp
    (runs / "case2" / "seed-1" / "run.json").unlink()
    with pytest.raises(ValueError, match="unfinished run"):
        results.run_studies(runs, studies, seeds=1, steps=1000, jobs=2, log=lambda *a: None)


@pytest.mark.parametrize("flag", ["--seeds", "--jobs", "--steps"])
def test_results_refuses_bad_counts(tmp_path, capsys, flag):
    assert main(["results", flag, "0", "--runs", str(tmp_path / "r"), "--docs", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{flag} = 0 is invalid" in err[0]
    assert not (tmp_path / "r").exists()
