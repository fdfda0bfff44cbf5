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
    for a, b in zip(by_id(again), by_id(straight)):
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
