"""bench/profile_kernels.py runs on a tiny bed and writes its table; bad arguments stop it
with a one-line usage error.  (No timing is checked: a benchmark measures.)"""
import csv
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"
sys.path.insert(0, str(BENCH))

import drum_uniform as du  # noqa: E402
import profile_kernels as pk  # noqa: E402

COLUMNS = {"n", "walls", "part", "seconds_per_step", "share_of_step", "ns_per_item", "items_per_step", "repeats",
           "min", "max", "candidates_per_particle", "contacts_per_particle"}


def test_profile_of_a_tiny_bed_writes_every_part(tmp_path):
    bed = du.lattice_fill(200, False)
    rows = pk.profile_bed(bed, "analytic", steps=20, repeats=2, calls=3, log=lambda text: None)
    assert [r["part"] for r in rows] == [name for name, _, _ in pk.PARTS]
    out = tmp_path / "profile.csv"
    pk.write_table(out, rows)
    with open(out, newline="") as f:
        written = list(csv.DictReader(f))
    assert COLUMNS <= set(written[0]) and len(written) == len(pk.PARTS)
    assert all(r["repeats"] == "2" and r["n"] == "200" for r in written)
    whole = next(r for r in written if r["part"].startswith("whole step"))
    assert float(whole["share_of_step"]) == 1.0
    assert "| 200 | analytic | pair: candidates" in pk.markdown(written)


@pytest.mark.parametrize("argv", [["--n", "ten"], ["--n", "0"], ["--walls", "grid"], ["--repeats", "0"],
                                  ["--steps", "-1"]])
def test_bad_arguments_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as stop:
        pk.parse_args(argv)
    assert stop.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()[-1]) > 0


def test_the_float_sum_copy_gives_the_kernels_forces():
    """The measuring device times the fixed-point sums by difference: it must compute
    the forces the kernel does (one species: the coefficients filled once), to the
    sums' rounding."""
    from particles.dem import DEM
    settling = DEM(du.species_for(du.KN_SOFT, False), du.lattice_fill(300, False), walls=[du.DRUM], dt=du.DT_SOFT)
    settling.step(24000)                 # the lattice has fallen into a bed in contact
    probe = pk.KernelProbe(pk.new_dem(settling.state, "analytic"))
    state = probe.counts()
    assert state["largest_pair_force"] > 0.0
    assert state["float_sum_deviation"] <= 1e-9 * state["largest_pair_force"]
