"""Ensembles over fill seeds: the case overrides, the pooling with Student's t intervals,
and a shortened case-2 run as two members, continued without rerunning and pooled."""
import json
import math

import numpy as np
import pytest

from coupling import ensemble
from coupling.cli import main
from coupling.samples import read_samples


def test_interval_is_students_t_over_the_members():
    out = ensemble.interval([1.0, 2.0, 3.0])
    half = 4.302652729911275 * 1.0 / math.sqrt(3)        # t(0.975, 2) * s / sqrt(K)
    assert out["mean"] == pytest.approx(2.0)
    assert out["low"] == pytest.approx(2.0 - half) and out["high"] == pytest.approx(2.0 + half)
    one = ensemble.interval([0.7, None])
    assert one["mean"] == 0.7 and one["low"] is None and one["members"] == 1


def test_pool_takes_every_number_leaf_by_leaf():
    a = {"x": 1.0, "name": "N3", "deep": {"y": 2.0, "none": None}, "hist": [0.2, 0.8]}
    b = {"x": 3.0, "name": "N3", "deep": {"y": 4.0, "none": None}, "hist": [0.4, 0.6]}
    out = ensemble.pool([a, b])
    assert out["x"]["mean"] == 2.0 and out["x"]["values"] == [1.0, 3.0]
    assert out["deep"]["y"]["mean"] == 3.0 and out["deep"]["none"] is None
    assert out["name"] == "N3"
    assert out["hist"] == pytest.approx([0.3, 0.7])


def test_overrides_set_remove_and_reach_every_species():
    data = {"time": {"step": 1e-5, "duration": 40.0}, "species": [{"name": "a"}, {"name": "b"}],
            "output": {"snapshot_interval": 0.1}, "fill": {"seed": 4}}
    out = ensemble.override(data, {"time.duration": 10.0, "species.*.rolling_friction": 0.1,
                                   "species.1.wall_friction": 0.8, "output.snapshot_interval": None,
                                   "output.snapshots": 1})
    assert out["time"]["duration"] == 10.0 and data["time"]["duration"] == 40.0      # a copy
    assert [s["rolling_friction"] for s in out["species"]] == [0.1, 0.1]
    assert "wall_friction" not in out["species"][0] and out["species"][1]["wall_friction"] == 0.8
    assert out["output"] == {"snapshots": 1}
    assert ensemble.member_seeds(data, 3) == [4, 5, 6]
    assert ensemble.member_case(data, 6)["fill"]["seed"] == 6


@pytest.fixture(scope="module")
def case2_ensemble(tmp_path_factory):
    out = tmp_path_factory.mktemp("ens") / "case2"
    assert main(["run", "drum-case2", "--seeds", "2", "--jobs", "2", "--steps", "3000", "--out", str(out),
                 "--quiet"]) == 0
    return out


def test_members_differ_by_their_seed_and_are_pooled(case2_ensemble):
    out = case2_ensemble
    runs = ensemble.members(out)
    assert [r.name for r in runs] == ["seed-1", "seed-2"]
    first = [read_samples(r).position[0] for r in runs]
    assert not np.allclose(first[0], first[1])          # another fill
    pooled = json.loads((out / "ensemble" / "summary.json").read_text())
    assert pooled["member_count"] == 2
    values = [json.loads((r / "analysis" / "summary.json").read_text())["lacey"]["first"] for r in runs]
    assert pooled["lacey"]["first"]["values"] == pytest.approx(values)
    assert pooled["lacey"]["first"]["mean"] == pytest.approx(np.mean(values))
    assert pooled["end_slices"]["overall_fraction"]["mean"] == pytest.approx(50 / 300)
    for name in ("lacey.png", "regime.png", "circulation.png", "maps.png", "lacey.csv", "regime.csv"):
        assert (out / "ensemble" / name).stat().st_size > 0, name


def test_analyse_pools_an_ensemble_folder_again(case2_ensemble, tmp_path, capsys):
    again = tmp_path / "again"
    assert main(["analyse", str(case2_ensemble), "--out", str(again)]) == 0
    pooled = json.loads((again / "summary.json").read_text())
    first = json.loads((case2_ensemble / "ensemble" / "summary.json").read_text())
    assert pooled["lacey"]["first"] == first["lacey"]["first"]
    assert "members; mean [95 % interval over the seeds]" in capsys.readouterr().out
    assert main(["analyse", str(case2_ensemble), str(case2_ensemble / "seed-1")]) == 2


def test_a_finished_member_is_not_run_again_and_another_case_is_refused(case2_ensemble, capsys):
    out = case2_ensemble
    stamps = {r.name: (r / "run.json").stat().st_mtime_ns for r in ensemble.members(out)}
    assert main(["run", "drum-case2", "--seeds", "3", "--steps", "3000", "--out", str(out), "--quiet"]) == 0
    runs = ensemble.members(out)
    assert [r.name for r in runs] == ["seed-1", "seed-2", "seed-3"]
    assert all((out / n / "run.json").stat().st_mtime_ns == t for n, t in stamps.items())
    capsys.readouterr()
    assert main(["run", "drum-case1", "--seeds", "2", "--steps", "3000", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds an ensemble of another case" in err[0]


@pytest.mark.parametrize("args, message", [
    (["--seeds", "0"], "--seeds = 0 is invalid"),
    (["--jobs", "2"], "--jobs is for ensembles"),
    (["--seeds", "2", "--jobs", "0"], "--jobs = 0 is invalid"),
])
def test_bad_ensemble_options_are_one_line(tmp_path, capsys, args, message):
    out = tmp_path / "never"
    assert main(["run", "drum-case2", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not out.exists()


def test_block_angle_solves_the_wall_balance():
    from coupling.calibration import block_angle
    assert block_angle(0.4, 0.0) == pytest.approx(math.degrees(math.atan(0.4)), abs=1e-9)
    theta = math.radians(block_angle(0.4, 0.087))
    assert math.sin(theta) == pytest.approx(0.4 * (math.cos(theta) + 0.087), abs=1e-12)
    assert block_angle(0.8, 0.087) > block_angle(0.6, 0.087) > block_angle(0.4, 0.087)
