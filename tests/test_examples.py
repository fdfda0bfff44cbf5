"""The examples run, and give what they say."""
import subprocess
import sys
from pathlib import Path

import numpy as np

from coupling.output import read_snapshot

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def test_bend_transport_carries_the_beads_round_the_bend(tmp_path):
    out = tmp_path / "bend"
    r = subprocess.run([sys.executable, "-m", "coupling.cli", "run", str(EXAMPLES / "bend_transport.toml"),
                        "--out", str(out), "--steps", "30000", "--quiet"],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    snaps = sorted(out.glob("particles_*.vtu"))
    first, last = read_snapshot(snaps[0]), read_snapshot(snaps[-1])
    assert len(first["id"]) == 30
    # 0.3 s in a 0.08 m/s mean flow along +y: every bead has been carried downstream
    start = dict(zip(first["id"], first["position"]))
    moved = np.array([p[1] - start[i][1] for i, p in zip(last["id"], last["position"])])
    assert len(moved) + sum(1 for _ in open(out / "exits.csv")) - 1 == 30     # none lost
    assert np.all(moved > 5e-3)
    # the beads stay inside the pipe: the centreline of the inlet leg is x = 0.03, z = 0
    radial = np.hypot(last["position"][:, 0] - 0.03, last["position"][:, 2])
    in_leg = last["position"][:, 1] < 0
    assert np.all(radial[in_leg] <= 0.01)
    assert (out / "trajectories.png").stat().st_size > 10000
    assert (out / "grid.vtu").exists()
