"""The drum analysis against configurations whose answers are known: separated and
random mixtures (Lacey), a tilted bed (angle of repose), counted cells and slices, and
the sample files (parts, restarts, particles that left)."""
import json
import math

import numpy as np
import pytest

from coupling import analysis
from coupling.samples import SampleRecorder, Samples, read_samples
from particles.walls import Drum

D, L = 0.05, 0.09
DRUM = {"diameter": D, "length": L, "centre": [0.0, 0.0, 0.0], "axis": [1.0, 0.0, 0.0],
        "angular_velocity": 5.84}


def samples_of(position, species, radius=1.65e-3, drum=DRUM, times=None):
    position = np.asarray(position, np.float32)
    if position.ndim == 2:
        position = position[None]
    n = position.shape[1]
    t = np.arange(position.shape[0]) * 0.01 if times is None else np.asarray(times, float)
    return Samples(t, np.arange(n), np.asarray(species, np.int64), np.full(n, radius), position,
                   np.zeros_like(position), ["a", "b"], drum, np.array([0.0, 0.0, -9.81]), 0.01)


def bed(n, rng):
    """n points spread in the lower half of the drum (a bed), away from the walls."""
    x = rng.uniform(-0.5 * L + 2e-3, 0.5 * L - 2e-3, n)
    r = 0.5 * D - 2e-3
    y = rng.uniform(-r, r, n)
    z = -np.sqrt(r * r - y * y) * rng.uniform(0.0, 1.0, n)
    return np.column_stack([x, y, z])


def test_lacey_index_is_zero_when_separated_and_one_when_random():
    rng = np.random.default_rng(3)
    pos = bed(20000, rng)
    # bins are 10 mm from the end wall: the cut at x = -0.005 (40 mm from it) is a bin face
    separated = (pos[:, 0] > -0.005).astype(int)
    _, m, _ = analysis.lacey_index(samples_of(pos, separated), cell=0.01, species=0)
    assert abs(m[0]) < 1e-12
    random = rng.permutation(separated)
    _, m, n_bar = analysis.lacey_index(samples_of(pos, random), cell=0.01, species=0)
    assert n_bar[0] > 100
    assert abs(m[0] - 1.0) < 0.02


def test_maps_are_normalised_per_species_and_count_the_right_cell():
    pos = np.array([[-0.044, -0.024, -0.01], [-0.044, -0.024, -0.01], [0.001, 0.001, -0.02],
                    [0.0442, 0.0234, -0.01]])
    s_edges, h_edges, maps = analysis.top_view_maps(samples_of(pos, [0, 0, 0, 1]), cell=2.5e-3)
    assert len(s_edges) == 37 and len(h_edges) == 21
    assert maps["a"].sum() == pytest.approx(1.0) and maps["b"].sum() == pytest.approx(1.0)
    # x = -0.044 is 1 mm from the first end wall: slice 0; y = -0.024: cell 0
    assert maps["a"][0, 0] == pytest.approx(2 / 3)
    assert maps["a"][18, 10] == pytest.approx(1 / 3)       # x = 46 mm, y = 1 mm
    assert maps["b"][35, 19] == pytest.approx(1.0)
    assert analysis.map_difference(maps["a"], maps["a"]) == 0.0
    assert analysis.map_difference(maps["a"], maps["b"]) == pytest.approx(1.0)


@pytest.mark.parametrize("omega, sign", [(5.84, 1.0), (-5.84, -1.0)])
def test_angle_of_repose_of_a_tilted_bed(omega, sign):
    """A packed bed whose surface is the plane z = z0 + tan(30°) y: 30° against the rising
    wall for a drum turning one way; −30° for the other way."""
    d = 1.0e-3
    xs = np.arange(-0.04, 0.04, d)
    ys = np.arange(-0.024, 0.024, d)
    zs = np.arange(-0.024, 0.024, d)
    X, Y, Z = np.meshgrid(xs, ys, zs, indexing="ij")
    pos = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    surface = -0.008 + math.tan(math.radians(30.0)) * pos[:, 1]
    inside = (pos[:, 2] <= surface) & (np.hypot(pos[:, 1], pos[:, 2]) < 0.5 * D - d)
    pos = pos[inside]
    drum = dict(DRUM, angular_velocity=omega)
    _, angle = analysis.angle_of_repose(samples_of(pos, np.zeros(len(pos), int), radius=0.5 * d, drum=drum))
    assert angle[0] == pytest.approx(30.0 * sign, abs=1.0)


def test_end_slice_fraction_counts_within_the_width():
    # widths 9.6 mm: particles at 5 mm from the first wall and 3 mm from the second count
    x = np.array([-0.040, -0.040, -0.040, 0.042, 0.0, 0.0, 0.0, 0.0])
    pos = np.column_stack([x, np.zeros(8), np.full(8, -0.02)])
    species = [1, 0, 0, 1, 0, 0, 0, 1]
    ends = analysis.end_slice_fraction(samples_of(pos, species), 9.6e-3, species=1)
    assert ends["first_end"][0] == pytest.approx(1 / 3)
    assert ends["second_end"][0] == pytest.approx(1.0)
    assert ends["both_ends"][0] == pytest.approx(2 / 4)
    assert ends["overall"][0] == pytest.approx(3 / 8)


def test_axial_profiles_share_and_fraction():
    x = np.array([-0.044, -0.044, -0.044, 0.044])
    pos = np.column_stack([x, np.zeros(4), np.full(4, -0.02)])
    edges, share, fraction = analysis.axial_profiles(samples_of(pos, [0, 0, 1, 1]), bin_width=0.045)
    assert len(edges) == 3
    assert share["a"].tolist() == [1.0, 0.0] and share["b"].tolist() == [0.5, 0.5]
    assert fraction["a"][0] == pytest.approx(2 / 3) and fraction["b"][1] == 1.0


def test_the_drum_frame_of_a_drum_along_y():
    """The analysis works in the drum's frame: a drum along y is analysed like one along x."""
    drum = dict(DRUM, axis=[0.0, 1.0, 0.0], centre=[0.1, 0.2, 0.3])
    frame = analysis.DrumFrame.of(samples_of(np.zeros((1, 3)), [0], drum=drum))
    s, h, v = frame.coordinates(np.array([[0.1, 0.2 - 0.045, 0.3 + 0.01]]))
    assert s[0] == pytest.approx(0.0) and v[0] == pytest.approx(0.01) and h[0] == pytest.approx(0.0)
    with pytest.raises(ValueError, match="not vertical"):
        analysis.DrumFrame.of(samples_of(np.zeros((1, 3)), [0], drum=dict(DRUM, axis=[0.0, 0.0, 1.0])))


def frame_state(ids, t):
    ids = np.asarray(ids)
    pos = np.column_stack([ids * 1e-3 + t, np.zeros(len(ids)), np.zeros(len(ids))])
    return {"ids": ids, "species": ids % 2, "radius": np.full(len(ids), 1e-3), "position": pos,
            "velocity": pos * 0 + 1.0}


def test_samples_written_in_parts_and_joined_across_a_restart(tmp_path):
    drum = Drum(D, L, angular_velocity=5.84)
    first = SampleRecorder(tmp_path / "run", ["a", "b"], drum, interval=0.01, frames_per_part=2)
    for k in range(5):                        # t = 0 .. 0.04; id 3 leaves after t = 0.02
        first.add(0.01 * k, frame_state([0, 1, 2, 3] if k < 3 else [0, 1, 2], 0.01 * k))
    first.flush()
    assert len(list((tmp_path / "run" / "samples").glob("part_*.npz"))) == 3
    # a restart from the checkpoint at t = 0.03 into its own folder
    second = SampleRecorder(tmp_path / "restart", ["a", "b"], drum, interval=0.01)
    for k in range(3, 7):
        second.add(0.01 * k, frame_state([0, 1, 2, 3] if k < 3 else [0, 1, 2], 0.01 * k + 1.0))
    second.flush()
    meta = json.loads((tmp_path / "restart" / "samples" / "meta.json").read_text())
    assert meta["drum"]["length"] == L
    joined = read_samples(tmp_path / "restart", tmp_path / "run")      # any order
    assert np.allclose(joined.time, 0.01 * np.arange(7))
    # frames from t = 0.03 on are the restart's (later start wins)
    assert joined.position[3, 0, 0] == pytest.approx(0.03 + 1.0)
    assert joined.position[2, 0, 0] == pytest.approx(0.02)
    assert np.isnan(joined.position[3, 3]).all() and not np.isnan(joined.position[2, 3]).any()
    with pytest.raises(ValueError, match="no position samples"):
        read_samples(tmp_path)


def test_cross_section_position_by_region():
    # a drum turning +x: the wall at +y rises; one particle in the middle on the rising side,
    # one at an end on the falling side
    pos = np.array([[0.0, 0.01, -0.02], [-0.044, -0.01, -0.02]])
    where = analysis.cross_section_position(samples_of(pos, [0, 0]), end_width=5e-3)
    assert where["a"]["middle"] == pytest.approx((math.hypot(0.01, 0.02), 0.01), rel=1e-6)
    assert where["a"]["ends"] == pytest.approx((math.hypot(0.01, 0.02), -0.01), rel=1e-6)
    turned = analysis.cross_section_position(samples_of(pos, [0, 0], drum=dict(DRUM, angular_velocity=-1.0)))
    assert turned["a"]["middle"][1] == pytest.approx(-0.01, rel=1e-6)


# ---------------------------------------------------------------- the flow regime

def ring_bed(n_ring=400, n_inner=400, omega=5.84, speed=1.0, lo=-30.0, hi=120.0, rng=None):
    """A bed with a wall layer: n_ring particles touching the side wall at angles from the
    bottom spread evenly over [lo, hi] degrees toward the rising side (+y for omega > 0),
    and n_inner further in; all moving at ``speed`` times solid-body rotation with the drum."""
    rng = rng or np.random.default_rng(5)
    r = 1.65e-3
    rising = 1.0 if omega >= 0 else -1.0
    ang = np.radians(np.linspace(lo, hi, n_ring))
    rho = np.concatenate([np.full(n_ring, 0.5 * D - r), rng.uniform(0.012, 0.018, n_inner)])
    ang = np.concatenate([ang, np.radians(rng.uniform(-20.0, 60.0, n_inner))])
    y, z = rising * rho * np.sin(ang), -rho * np.cos(ang)
    x = rng.uniform(-0.04, 0.04, len(rho))
    pos = np.column_stack([x, y, z])
    vel = speed * omega * np.column_stack([np.zeros_like(x), -z, y])      # omega x_hat × r
    drum = dict(DRUM, angular_velocity=omega)
    s = samples_of(pos, np.zeros(len(rho), int), drum=drum)
    s.velocity[:] = vel[None].astype(np.float32)
    return s, n_ring


@pytest.mark.parametrize("omega", [5.84, -5.84])
def test_regime_of_a_bed_turning_with_the_drum(omega):
    s, n_ring = ring_bed(omega=omega)
    out = analysis.regime(s)
    assert out["wall_layer"]["samples"] == n_ring
    assert out["wall_layer"]["riding_fraction"] == 1.0
    assert out["wall_layer"]["mean_speed_ratio"] == pytest.approx(1.0, abs=1e-5)
    assert out["rotation_ratio"] == pytest.approx(1.0, abs=1e-5)
    # ring angles evenly over [-30, 120]: the 95th percentile is at -30 + 0.95 * 150
    assert out["carry_angle_deg"] == pytest.approx(112.5, abs=0.5)
    assert out["bed_angle_deg"] > 0      # the bed sits toward the rising side
    hist = np.asarray(out["wall_layer"]["histogram"])
    assert hist.sum() == pytest.approx(1.0)
    k = np.searchsorted(analysis.SPEED_RATIO_EDGES, 1.0, side="right") - 1
    assert hist[k] == pytest.approx(1.0)


def test_regime_of_a_still_bed_and_of_one_sliding_at_half_the_wall_speed():
    still = analysis.regime(ring_bed(speed=0.0)[0])
    assert still["wall_layer"]["riding_fraction"] == 0.0
    assert still["carry_angle_deg"] is None
    assert still["rotation_ratio"] == 0.0
    half = analysis.regime(ring_bed(speed=0.5)[0])
    assert half["wall_layer"]["riding_fraction"] == 0.0
    assert half["wall_layer"]["median_speed_ratio"] == pytest.approx(0.5, abs=1e-5)
    assert half["rotation_ratio"] == pytest.approx(0.5, abs=1e-5)


def test_mobile_fraction_counts_displacements_beyond_one_diameter_in_a_second():
    t = np.arange(201) * 0.01                   # 2 s of frames
    start = np.array([[0.0, 0.0, -0.02], [0.01, 0.0, -0.02], [-0.01, 0.0, -0.02]])
    drift = np.array([0.9, 1.1, 0.0]) * 3.3e-3   # diameters per second
    pos = start[None] + t[:, None, None] * np.column_stack([drift, np.zeros(3), np.zeros(3)])[None]
    pos[:, 2, 1] += 1e-3 * np.sin(2 * np.pi * 50 * t)      # a vibration of 1 mm that goes nowhere
    s = samples_of(pos, [0, 0, 0], times=t)
    assert analysis.mobile_fraction(s) == pytest.approx(1 / 3)
    assert analysis.mobile_fraction(s.window(0.0, 0.5)) is None     # shorter than a second


def test_end_view_counts_a_particle_in_its_cell_with_its_velocity():
    s = samples_of(np.array([[[0.0, 0.0101, -0.0201]], [[0.0, 0.0101, -0.0201]]]), [0], times=[0.0, 0.01])
    s.velocity[:, 0] = [0.0, 0.2, -0.1]
    h_edges, v_edges, density, mean_h, mean_v = analysis.end_view(s, cell=2.5e-3)
    i = np.searchsorted(h_edges, 0.0101) - 1
    j = np.searchsorted(v_edges, -0.0201) - 1
    assert density[i, j] == 1.0 and density.sum() == 1.0       # one particle per frame
    assert mean_h[i, j] == pytest.approx(0.2) and mean_v[i, j] == pytest.approx(-0.1)
    assert np.isnan(mean_h[0, 0])


def test_report_of_a_bed_whose_mixing_index_is_undefined_in_every_frame(tmp_path):
    """Two particles of two species, each alone in its bin: sigma_0 = sigma_r, so the
    Lacey index is undefined; the report says None instead of failing."""
    from coupling.drum_report import ReportOptions, write_report
    t = np.arange(5) * 0.01
    pos = np.tile(np.array([[[-0.03, 0.0, -0.02], [0.03, 0.0, -0.02]]]), (5, 1, 1))
    summary = write_report(samples_of(pos, [0, 1], times=t), tmp_path, ReportOptions(average_from=0.0))
    assert summary["lacey"]["max"] is None and summary["lacey"]["time_of_max"] is None
    assert summary["lacey"]["window_mean"] is None
    assert (tmp_path / "summary.json").exists()
