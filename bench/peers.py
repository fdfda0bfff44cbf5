"""The dense drum bed timed in bfcdem, LIGGGHTS and LAMMPS in one sitting, taking turns,
with both contact laws.

Each round times, as separate processes one after the other, 1,000 steps at Δt = 5e-7 s on
one core of:

* bfcdem (``bench/drum_uniform.py``, its cached dense bed) with the linear law and with
  ``hertz-mindlin`` (E = 1.31e10 Pa, ν = 0.3: the material whose Hertz impact at the bed's
  0.05 m/s lasts as long as the linear contact), on the analytic drum and on the anchor's
  STL as a static mesh whose surface turns;
* LIGGGHTS 3.8 on its own dense bed of the same protocol (the anchor's ``run.sh
  dense-settle``), static STL mesh with a turning surface, with ``hooke/stiffness``
  (``in.time_dense`` with ``in.common_sav``) and with ``hertz`` of the same material
  (``bench/liggghts/in.hertz_sav``); with ``--liggghts-beds own,bfcdem`` also on
  bfcdem's bed settled in the same mesh, written as a data file (``in.time_data``,
  linear law: 1,000 steps rebuild the tangential histories, then 1,000 are timed), so
  that the growth with N compares the same beds;
* LAMMPS (``lmp``, GRANULAR ``gran/hooke/history`` with an analytic turning cylinder
  region, the anchor's ``../lammps/in.drum``) on bfcdem's own dense bed written as a data
  file: 1,000 steps rebuild the tangential histories, then 1,000 are timed; also on
  ``--lammps-ranks`` ranks.

Every run records its contacts per particle and mean speed at the end, so a reader can
check that the codes timed alike states.

    python bench/peers.py --n 10000,30000 --rounds 3 --liggghts-run /path/to/liggghts-run --lammps

``--liggghts-run`` is the anchor's scratch folder (``SCRATCH`` of ``run.sh``), holding
``dense_N.restart`` and ``drum.stl``; without it LIGGGHTS is left out, as LAMMPS is
without ``--lammps``.  Writes bench/results/peers.csv (``--out``; code,law,walls,ranks,bed,n,round,
seconds,contacts_per_particle,mean_speed; bed: whose bed was timed, "own" for LIGGGHTS's
restarts, "bfcdem" for bfcdem's), LAMMPS's rows also into lammps_dense.csv
(N,np,rep,loop_s,..., replacing the rows of the sizes timed), and prints the median,
minimum and maximum of each.
"""
from __future__ import annotations

import argparse
import csv
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from table import write_rows  # noqa: E402

ANCHOR = HERE.parents[1] / "shared" / "anchors" / "liggghts"
LAMMPS_ANCHOR = ANCHOR.parent / "lammps"
RESULTS = HERE / "results"
HERTZ_MODULUS, POISSON = 1.3112e10, 0.3     # drum_uniform.matching_modulus(5e4)
ONE_THREAD = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")


def timed_figures(text: str, n: int) -> dict:
    """The loop time, contacts per particle and mean speed of a LIGGGHTS or LAMMPS log's
    timed run (its thermo: step atoms ke contacts (each pair twice) vmean cpu)."""
    timed = text[text.index("TIMED_RUN_BEGIN"):]
    seconds = float(re.search(r"^Loop time of (\S+)", timed, re.M).group(1))
    last = [line.split() for line in timed.splitlines() if re.match(r"^\s*\d+\s+\d+\s", line)][-1]
    return dict(seconds=seconds, contacts_per_particle=float(last[3]) / 2 / n, mean_speed=float(last[4]))


def bfcdem_run(n: int, law: str, walls: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "row.csv"
        subprocess.run([sys.executable, str(HERE / "drum_uniform.py"), "--n", str(n), "--repeats", "1",
                        "--law", law, "--walls", walls, "--out", str(out)], check=True, capture_output=True,
                       env=ONE_THREAD, cwd=HERE.parent)
        with open(out, newline="") as f:
            row = next(r for r in csv.DictReader(f) if int(r["n"]) == n)
    return dict(seconds=float(row["seconds"]), contacts_per_particle=float(row["contacts_per_particle"]),
                mean_speed=float(row["mean_speed_end"]))


def liggghts_run(folder: Path, n: int, law: str, scratch: Path, bed: str = "own") -> dict:
    """LIGGGHTS on its own dense bed (the anchor's restart) or, with ``bed="bfcdem"``,
    on bfcdem's bed settled in the same STL mesh (linear law; 1,000 steps rebuild the
    histories a data file does not carry)."""
    common = dict(stl=folder / "drum.stl", dt="5e-7", nsteps="1000")
    if bed == "bfcdem":
        script = HERE / "liggghts" / "in.time_data"
        extra = dict(data=bed_data(n, scratch, "mesh", atom_types=2), indir=ANCHOR, kn="5.0e4", nwarm="1000")
    elif law == "linear":
        script = ANCHOR / "in.time_dense"
        extra = dict(rst=folder / f"dense_{n}.restart", indir=ANCHOR, common="in.common_sav", kn="5.0e4", nwarm="0")
    else:
        script = HERE / "liggghts" / "in.hertz_sav"
        extra = dict(rst=folder / f"dense_{n}.restart", E=f"{HERTZ_MODULUS:.6g}", nu=str(POISSON))
    args = ["liggghts", "-in", str(script), "-log", "none"]
    for key, value in {**common, **extra}.items():
        args += ["-var", key, str(value)]
    text = subprocess.run(args, capture_output=True, text=True, env=ONE_THREAD, cwd=folder).stdout
    return timed_figures(text, n)


def bed_data(n: int, folder: Path, walls: str = "analytic", atom_types: int = 1) -> Path:
    """bfcdem's cached dense bed of N (settled in the analytic drum or the STL mesh) as a
    data file (the LAMMPS anchor's bed_to_data.py); LIGGGHTS's wants a second atom type,
    the mesh's material."""
    mesh = "_mesh" if walls == "mesh" else ""
    data = folder / f"dense_{n}{mesh}_types{atom_types}.data"
    if not data.exists():
        bed = RESULTS / "cache" / f"dense_uni_{n}_{20000 if n >= 100000 else 30000}{mesh}.npz"
        if not bed.exists():
            raise SystemExit(f"no dense bed of N = {n} in {bed.parent}: run bench/drum_uniform.py --n {n} "
                             f"--walls {walls} first")
        subprocess.run([sys.executable, str(LAMMPS_ANCHOR / "bed_to_data.py"), str(bed), str(data)], check=True,
                       capture_output=True)
        if atom_types != 1:
            text = data.read_text()
            data.write_text(text.replace("\n1 atom types\n", f"\n{atom_types} atom types\n", 1))
    return data


def lammps_run(folder: Path, n: int, ranks: int) -> dict:
    args = ["lmp", "-in", str(LAMMPS_ANCHOR / "in.drum"), "-var", "data", str(bed_data(n, folder)),
            "-var", "nrelax", "1000", "-var", "nsteps", "1000", "-log", "none"]
    if ranks > 1:
        args = ["mpirun", "--allow-run-as-root", "-np", str(ranks), *args]
    text = subprocess.run(args, capture_output=True, text=True, env=ONE_THREAD, cwd=folder).stdout
    return timed_figures(text, n)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", default="10000,30000", help="comma-separated particle counts")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--liggghts-run", type=Path, default=None, help="the anchor's run.sh scratch folder")
    ap.add_argument("--lammps", action="store_true", help="time LAMMPS too (lmp on the PATH)")
    ap.add_argument("--out", type=Path, default=RESULTS / "peers.csv", help="the CSV of this sitting")
    ap.add_argument("--laws", default="linear,hertz-mindlin", help="the contact laws to time (LAMMPS: linear)")
    ap.add_argument("--walls", default="analytic,mesh", help="bfcdem's drums to time (a mesh bed is settled "
                    "in the mesh: it must be cached or is settled first)")
    ap.add_argument("--lammps-ranks", default="1,2", help="comma-separated rank counts of the LAMMPS runs")
    ap.add_argument("--liggghts-beds", default="own", help="LIGGGHTS's beds: its own (the anchor's restarts), "
                    "bfcdem's (settled in the same STL mesh; linear law), or both: own,bfcdem")
    args = ap.parse_args(argv)
    try:
        ns = [int(x) for x in args.n.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--n must be comma-separated integers; got {args.n!r}")
    if not ns or min(ns) <= 0 or args.rounds <= 0:
        ap.error("--n must list positive counts and --rounds be > 0")
    laws, drums = args.laws.split(","), args.walls.split(",")
    if not set(laws) <= {"linear", "hertz-mindlin"} or not set(drums) <= {"analytic", "mesh"}:
        ap.error(f"--laws {args.laws!r} / --walls {args.walls!r}: allowed: linear, hertz-mindlin / analytic, mesh")
    beds = args.liggghts_beds.split(",")
    if not beds or not set(beds) <= {"own", "bfcdem"}:
        ap.error(f"--liggghts-beds {args.liggghts_beds!r}: allowed: own, bfcdem, or both comma-separated")
    runs = [("bfcdem", law, walls, 1, "bfcdem") for law in laws for walls in drums]
    if args.liggghts_run is not None:
        if shutil.which("liggghts") is None:
            ap.error("--liggghts-run: no liggghts on the PATH (the anchor's run.sh install stage puts it there)")
        missing = [n for n in ns if not (args.liggghts_run / f"dense_{n}.restart").exists()]
        if missing:
            ap.error(f"--liggghts-run: no dense_N.restart for N = {missing}; run the anchor's run.sh dense-settle")
        runs += [("liggghts", law, "mesh", 1, bed) for bed in beds for law in laws
                 if bed == "own" or law == "linear"]
    if args.lammps:
        if shutil.which("lmp") is None:
            ap.error("--lammps: no lmp on the PATH (Debian's lammps package)")
        runs += [("lammps", "linear", "analytic", int(p), "bfcdem") for p in args.lammps_ranks.split(",")
                 if "linear" in laws]
    scratch = Path(tempfile.mkdtemp(prefix="peers-"))
    rows = []
    for rnd in range(1, args.rounds + 1):
        for n in ns:
            for code, law, walls, ranks, bed in runs:
                if code == "bfcdem":
                    got = bfcdem_run(n, law, walls)
                elif code == "liggghts":
                    got = liggghts_run(args.liggghts_run, n, law, scratch, bed)
                else:
                    got = lammps_run(scratch, n, ranks)
                rows.append(dict(code=code, law=law, walls=walls, ranks=ranks, bed=bed, n=n, round=rnd, **got))
                print(f"round {rnd} N={n} {code:8} {law:13} {walls:8} {ranks} {bed:6} {got['seconds']:.3f} s  "
                      f"{got['contacts_per_particle']:.3f} contacts/particle  {got['mean_speed']:.4f} m/s", flush=True)
    shutil.rmtree(scratch)
    write(rows, ns, runs, args.out)


def write(rows, ns, runs, out: Path):
    write_rows(out, rows)
    lammps = [dict(N=r["n"], np=r["ranks"], rep=r["round"], loop_s=r["seconds"],
                   contacts_per_particle=round(r["contacts_per_particle"], 4), mean_speed=round(r["mean_speed"], 5))
              for r in rows if r["code"] == "lammps"]
    if lammps:
        # lammps_dense.csv keeps the other sizes' rows (from their own sittings)
        path = RESULTS / "lammps_dense.csv"
        sizes = {r["N"] for r in lammps}
        kept = []
        if path.exists():
            with open(path, newline="") as f:
                kept = [r for r in csv.DictReader(f) if int(r["N"]) not in sizes and set(r) == set(lammps[0])]
        write_rows(path, sorted(kept + lammps, key=lambda r: (int(r["N"]), int(r["np"]), int(r["rep"]))))
    for n in ns:
        for run in runs:
            t = [r["seconds"] for r in rows
                 if (r["code"], r["law"], r["walls"], r["ranks"], r["bed"], r["n"]) == (*run, n)]
            print(f"N={n} {' '.join(map(str, run)):36} median {statistics.median(t):.3f} s "
                  f"(min {min(t):.3f}, max {max(t):.3f}) over {len(t)}")


if __name__ == "__main__":
    main()
