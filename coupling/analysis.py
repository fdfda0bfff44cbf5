"""Analysis of turning-drum runs: the paper's maps and the indices that go with them.

Everything here works on a run's position samples (:mod:`coupling.samples`) in the
drum's own frame: the axial coordinate ``s`` from the first end wall (0 to L), the
horizontal coordinate ``h`` across the axis and the vertical ``v`` (up = against
gravity).  For the paper's drum (axis along x, z up) these are x + L/2, y and z, so the
top view (h against s) is the paper's x–y plane seen from above.

* :func:`top_view_maps` — time-averaged maps of the positions projected on the x–y
  plane, counted in square cells (2.5 mm in the paper) and normalised per species: each
  species' map sums to 1 (SPEC §6.2, Figs. 8, 9, 11, 12).
* :func:`axial_profiles` — per species, its share in each axial slice and its number
  fraction there.
* :func:`lacey_index` — Lacey's mixing index M(t) = (σ₀² − σ²)/(σ₀² − σᵣ²) of one
  species against the rest, over cubic bins: 0 when separated, about 1 when random.
* :func:`end_slice_fraction` — the number fraction of one species (the large one) among
  the particles whose centres lie within a width of either end wall.
* :func:`angle_of_repose` — the dynamic angle of repose of the bed surface.
* :func:`cross_section_position` — where each species sits in the cross-section
  (distance from the axis, horizontal position), in the axial middle and at the ends.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .samples import Samples


@dataclass(frozen=True)
class DrumFrame:
    """The drum's axis, horizontal and vertical unit vectors and its size."""

    centre: np.ndarray
    axial: np.ndarray
    horizontal: np.ndarray
    vertical: np.ndarray
    diameter: float
    length: float
    angular_velocity: float

    @classmethod
    def of(cls, samples: Samples) -> DrumFrame:
        d = samples.drum
        if d is None:
            raise ValueError("the drum analysis needs a run with a [drum]; this run has none")
        axial = np.asarray(d["axis"], float)
        axial /= np.linalg.norm(axial)
        g = np.asarray(samples.gravity, float)
        up = -g / np.linalg.norm(g) if np.linalg.norm(g) > 0 else np.array([0.0, 0.0, 1.0])
        vertical = up - np.dot(up, axial) * axial
        if np.linalg.norm(vertical) < 1e-6:
            raise ValueError("the drum analysis needs a drum axis that is not vertical")
        vertical /= np.linalg.norm(vertical)
        horizontal = np.cross(vertical, axial)
        return cls(np.asarray(d["centre"], float), axial, horizontal, vertical, float(d["diameter"]),
                   float(d["length"]), float(d["angular_velocity"]))

    def coordinates(self, position: np.ndarray):
        """(s, h, v) of positions (..., 3): axial from the first end wall, horizontal, vertical."""
        rel = np.asarray(position, float) - self.centre
        return rel @ self.axial + 0.5 * self.length, rel @ self.horizontal, rel @ self.vertical

    @property
    def rising_side(self) -> float:
        """+1 if the wall at +h moves up (the bed climbs the +h side), −1 if at −h."""
        return 1.0 if self.angular_velocity >= 0 else -1.0


def _present(samples: Samples):
    """Mask (T, N) of particles in the run at each frame."""
    return np.isfinite(samples.position[..., 0])


def top_view_maps(samples: Samples, cell: float = 2.5e-3):
    """Time-averaged top-view maps, one per species, each normalised to sum 1.

    Returns (s_edges, h_edges, maps) with maps[name] of shape (len(s_edges)−1, len(h_edges)−1):
    the share of that species' sampled positions in each cell."""
    frame = DrumFrame.of(samples)
    s, h, _ = frame.coordinates(samples.position)
    present = _present(samples)
    s_edges = np.linspace(0.0, frame.length, max(1, int(round(frame.length / cell))) + 1)
    r = 0.5 * frame.diameter
    h_edges = np.linspace(-r, r, max(1, int(round(frame.diameter / cell))) + 1)
    maps = {}
    for k, name in enumerate(samples.species_names):
        sel = present & (samples.species[None, :] == k)
        if not sel.any():
            continue
        counts, _, _ = np.histogram2d(s[sel], h[sel], bins=(s_edges, h_edges))
        maps[name] = counts / counts.sum()
    return s_edges, h_edges, maps


def map_difference(a: np.ndarray, b: np.ndarray) -> float:
    """Total-variation distance ½Σ|a − b| of two normalised maps: 0 alike, 1 disjoint."""
    return 0.5 * float(np.abs(a - b).sum())


def axial_profiles(samples: Samples, bin_width: float = 2.5e-3):
    """Per species: its share of the time-averaged positions in each axial slice (sums to 1)
    and its number fraction among the particles in the slice.

    Returns (edges, share, fraction): dicts by species name of arrays (n_bins,)."""
    frame = DrumFrame.of(samples)
    s, _, _ = frame.coordinates(samples.position)
    present = _present(samples)
    edges = np.linspace(0.0, frame.length, max(1, int(round(frame.length / bin_width))) + 1)
    total, _ = np.histogram(s[present], bins=edges)
    share, fraction = {}, {}
    for k, name in enumerate(samples.species_names):
        sel = present & (samples.species[None, :] == k)
        if not sel.any():
            continue
        counts, _ = np.histogram(s[sel], bins=edges)
        share[name] = counts / counts.sum()
        fraction[name] = np.divide(counts, total, out=np.full(len(counts), np.nan), where=total > 0)
    return edges, share, fraction


def lacey_index(samples: Samples, cell: float = 1.0e-2, species: int = 0):
    """Lacey's mixing index of ``species`` against the rest, at every frame.

    The drum's bounding box is cut into cubic bins of side ``cell``; over the occupied
    bins i with n_i particles and number fraction c_i, σ² = Σ (n_i/N)(c_i − p)², with p
    the overall fraction; σ₀² = p(1 − p) (fully separated) and σᵣ² = p(1 − p)/n̄ with
    n̄ = N/(occupied bins) (random).  Returns (time, M, mean particles per occupied bin)."""
    frame = DrumFrame.of(samples)
    s, h, v = frame.coordinates(samples.position)
    present = _present(samples)
    r = 0.5 * frame.diameter
    dims = (max(1, math.ceil(frame.length / cell)), max(1, math.ceil(frame.diameter / cell)),
            max(1, math.ceil(frame.diameter / cell)))
    index = []
    for c, lo, n in ((s, 0.0, dims[0]), (h, -r, dims[1]), (v, -r, dims[2])):
        index.append(np.clip(np.floor((np.where(present, c, lo) - lo) / cell).astype(np.int64), 0, n - 1))
    n_cells = dims[0] * dims[1] * dims[2]
    n_frames = samples.n_frames
    key = (np.arange(n_frames)[:, None] * n_cells + (index[0] * dims[1] + index[1]) * dims[2] + index[2])
    is_a = (samples.species[None, :] == species) & present
    n_i = np.bincount(key[present], minlength=n_frames * n_cells).reshape(n_frames, n_cells).astype(float)
    a_i = np.bincount(key[is_a], minlength=n_frames * n_cells).reshape(n_frames, n_cells).astype(float)
    n_total = n_i.sum(axis=1)
    p = a_i.sum(axis=1) / np.maximum(n_total, 1.0)
    c_i = np.divide(a_i, n_i, out=np.zeros_like(a_i), where=n_i > 0)
    sigma2 = (n_i * (c_i - p[:, None]) ** 2).sum(axis=1) / np.maximum(n_total, 1.0)
    sigma0 = p * (1.0 - p)
    occupied = (n_i > 0).sum(axis=1)
    sigma_r = sigma0 * occupied / np.maximum(n_total, 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = (sigma0 - sigma2) / (sigma0 - sigma_r)
    return samples.time.copy(), m, n_total / np.maximum(occupied, 1)


def end_slice_fraction(samples: Samples, width: float, species: int):
    """Number fraction of ``species`` among the particles whose centres lie within
    ``width`` of an end wall, at every frame.

    Returns a dict of arrays over frames: ``time``, ``first_end``, ``second_end``,
    ``both_ends`` (the fractions), ``overall`` (its fraction in the whole drum), and the
    counts ``in_ends`` and ``species_in_ends`` for pooled averages."""
    frame = DrumFrame.of(samples)
    s, _, _ = frame.coordinates(samples.position)
    present = _present(samples)
    mine = (samples.species[None, :] == species) & present
    low = present & (s < width)
    high = present & (s > frame.length - width)

    def frac(sel):
        n = sel.sum(axis=1)
        return np.divide((sel & mine).sum(axis=1), n, out=np.full(len(n), np.nan), where=n > 0)

    both = low | high
    return {"time": samples.time.copy(), "first_end": frac(low), "second_end": frac(high),
            "both_ends": frac(both), "overall": mine.sum(axis=1) / np.maximum(present.sum(axis=1), 1),
            "in_ends": both.sum(axis=1), "species_in_ends": (both & mine).sum(axis=1)}


def angle_of_repose(samples: Samples, column_width: float | None = None, central_fraction: float = 0.6,
                    axial_margin: float | None = None):
    """The dynamic angle of repose of the bed surface at every frame, in degrees.

    Method: the particles more than ``axial_margin`` (default three largest diameters)
    from both end walls are projected on the cross-section; the cross-section is cut
    into vertical columns ``column_width`` wide (default two mean diameters); the surface
    height of a column is the top of its highest particle (v + r); a straight line is
    fitted by least squares to the columns in the middle ``central_fraction`` of the
    surface's horizontal extent (the curved toe and shoulder near the wall are left
    out); the angle is its slope against the horizontal, positive when the surface
    rises toward the rising wall.  Returns (time, angle)."""
    frame = DrumFrame.of(samples)
    s, h, v = frame.coordinates(samples.position)
    present = _present(samples)
    d_max = 2.0 * float(samples.radius.max())
    margin = 3.0 * d_max if axial_margin is None else axial_margin
    width = 2.0 * 2.0 * float(samples.radius.mean()) if column_width is None else column_width
    r = 0.5 * frame.diameter
    n_columns = max(1, int(math.ceil(frame.diameter / width)))
    use = present & (s > margin) & (s < frame.length - margin)
    column = np.clip(np.floor((np.where(use, h, 0.0) + r) / width).astype(np.int64), 0, n_columns - 1)
    top = np.full((samples.n_frames, n_columns), -np.inf)
    rows = np.broadcast_to(np.arange(samples.n_frames)[:, None], use.shape)
    np.maximum.at(top, (rows[use], column[use]), (v + samples.radius[None, :])[use])
    centres = -r + (np.arange(n_columns) + 0.5) * width
    angles = np.full(samples.n_frames, np.nan)
    for t in range(samples.n_frames):
        filled = np.isfinite(top[t])
        if filled.sum() < 3:
            continue
        lo, hi = centres[filled].min(), centres[filled].max()
        mid = 0.5 * (lo + hi)
        half = 0.5 * central_fraction * (hi - lo)
        fit = filled & (np.abs(centres - mid) <= half + 1e-12)
        if fit.sum() < 3:
            continue
        slope = np.polyfit(centres[fit], top[t, fit], 1)[0]
        angles[t] = math.degrees(math.atan(slope * frame.rising_side))
    return samples.time.copy(), angles


def cross_section_position(samples: Samples, end_width: float | None = None):
    """Where each species sits in the cross-section, over all frames: the mean distance
    of its centres from the axis and its mean horizontal position toward the rising wall
    (positive: on the rising side), in the axial middle third (|s − L/2| < L/6) and,
    with ``end_width``, in the end slices (within ``end_width`` of an end wall).

    Returns {name: {"middle": (distance, horizontal), "ends": (distance, horizontal)}}."""
    frame = DrumFrame.of(samples)
    s, h, v = frame.coordinates(samples.position)
    present = _present(samples)
    regions = {"middle": present & (np.abs(s - 0.5 * frame.length) < frame.length / 6.0)}
    if end_width is not None:
        regions["ends"] = present & ((s < end_width) | (s > frame.length - end_width))
    out = {}
    for k, name in enumerate(samples.species_names):
        mine = samples.species[None, :] == k
        for region, sel in regions.items():
            sel = sel & mine
            if sel.any():
                out.setdefault(name, {})[region] = (float(np.mean(np.hypot(h[sel], v[sel]))),
                                                    float(np.mean(h[sel])) * frame.rising_side)
    return out


# ---------------------------------------------------------------- the flow regime

#: a wall-layer particle rides with the wall when its speed around the axis is at least
#: this fraction of the wall's there (a bed sliding at half the wall speed does not ride)
RIDING_RATIO = 0.8
#: the wall layer: centres within this many of their own diameters of the drum's side wall
WALL_LAYER_DIAMETERS = 0.6


@dataclass(frozen=True)
class Polar:
    """Positions and velocities in the drum's cross-section, per frame and particle:
    ``rho`` the distance from the axis, ``angle`` the angle from the bottom toward the
    rising side (degrees: 0 at the bottom, 90 level with the axis on the rising side, 180
    at the top, negative on the falling side), ``speed_ratio`` the speed around the axis,
    in the drum's turning sense, over that of solid-body rotation Ω ρ, ``h``, ``v`` the
    cross-section coordinates and ``vh``, ``vv`` the velocity's components in them."""

    rho: np.ndarray
    angle: np.ndarray
    speed_ratio: np.ndarray
    h: np.ndarray
    v: np.ndarray
    vh: np.ndarray
    vv: np.ndarray
    present: np.ndarray


def polar(samples: Samples) -> Polar:
    frame = DrumFrame.of(samples)
    _, h, v = frame.coordinates(samples.position)
    vel = np.asarray(samples.velocity, float)
    vh, vv = vel @ frame.horizontal, vel @ frame.vertical
    rho = np.hypot(h, v)
    angle = np.degrees(np.arctan2(h * frame.rising_side, -v))
    omega = abs(frame.angular_velocity)
    # (axial × r)·u / ρ is the speed around the axis in the positive sense; its sign
    # follows the turning of the drum
    around = (h * vv - v * vh) / np.maximum(rho, 1e-12) * frame.rising_side
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = around / (omega * rho) if omega > 0 else np.full_like(rho, np.nan)
    return Polar(rho, angle, ratio, h, v, vh, vv, _present(samples))


#: bins of the speed ratio centred on multiples of 0.05 (so 0, 0.5 and 1 are bin centres)
SPEED_RATIO_EDGES = np.linspace(-0.525, 1.525, 42)


def regime(samples: Samples, layer_diameters: float = WALL_LAYER_DIAMETERS) -> dict:
    """Which flow regime the bed is in, over all the frames of ``samples``:

    * ``wall_layer`` — the particles whose centres lie within ``layer_diameters`` of their
      own diameters of the side wall: the distribution of their speed ratio v_θ/(Ω ρ)
      (``histogram`` over :data:`SPEED_RATIO_EDGES`, shares summing to 1), its mean and
      median, and ``riding_fraction``, the share moving with the wall
      (ratio ≥ :data:`RIDING_RATIO`);
    * ``carry_angle_deg`` — how far the wall carries the bed: the angle from the bottom
      (toward the rising side) below which 95 % of the riding wall-layer particles are
      (None when none rides);
    * ``bed_angle_deg`` — the angle of the bed's centroid from the bottom;
    * ``rotation_ratio`` — the bed's angular momentum about the axis over that of the
      same particles in solid-body rotation with the drum (1: turning with it, 0: still);
    * ``mobile_fraction`` — the share of particles that move more than one of their own
      diameters in a second (displacements over 1 s between frames, so that the
      vibration of a resting bed does not count; None when the frames span less)."""
    p = polar(samples)
    frame = DrumFrame.of(samples)
    d = 2.0 * samples.radius[None, :]
    present = p.present
    layer = present & (0.5 * frame.diameter - p.rho < layer_diameters * d)
    ratios = p.speed_ratio[layer]
    ratios = ratios[np.isfinite(ratios)]
    riding = layer & (p.speed_ratio >= RIDING_RATIO)
    hist = np.histogram(np.clip(ratios, SPEED_RATIO_EDGES[0], SPEED_RATIO_EDGES[-1]), bins=SPEED_RATIO_EDGES)[0]
    omega = abs(frame.angular_velocity)
    h, v = p.h[present], p.v[present]
    around = ((p.h * p.vv - p.v * p.vh) * frame.rising_side)[present]
    out = {"wall_layer": {
        "diameters": layer_diameters, "samples": int(ratios.size),
        "histogram": (hist / max(hist.sum(), 1)).tolist(),
        "mean_speed_ratio": float(np.mean(ratios)) if ratios.size else None,
        "median_speed_ratio": float(np.median(ratios)) if ratios.size else None,
        "riding_fraction": float(riding.sum() / max(layer.sum(), 1)) if layer.any() else None},
        "riding_ratio": RIDING_RATIO,
        "carry_angle_deg": float(np.percentile(p.angle[riding], 95)) if riding.sum() >= 10 else None,
        "bed_angle_deg": float(np.degrees(np.arctan2(np.mean(h) * frame.rising_side, -np.mean(v))))
        if h.size else None,
        "rotation_ratio": float(around.sum() / (omega * np.sum(h * h + v * v))) if omega > 0 and h.size else None,
        "mobile_fraction": mobile_fraction(samples)}
    return out


def mobile_fraction(samples: Samples, seconds: float = 1.0) -> float | None:
    """The share of (particle, frame) pairs whose displacement over the next ``seconds``
    exceeds the particle's diameter."""
    lag = int(round(seconds / samples.interval)) if samples.interval > 0 else 0
    if lag < 1 or samples.n_frames <= lag:
        return None
    step = np.linalg.norm(samples.position[lag:] - samples.position[:-lag], axis=-1)
    ok = np.isfinite(step)
    if not ok.any():
        return None
    return float(np.mean(step[ok] > 2.0 * np.broadcast_to(samples.radius[None, :], step.shape)[ok]))


def end_view(samples: Samples, cell: float = 2.5e-3):
    """The time-averaged end view (the cross-section seen along the axis): particles per
    frame in square cells, and their mean velocity there.

    Returns (h_edges, v_edges, density, mean_vh, mean_vv), arrays (n_h, n_v); the mean
    velocities are NaN in empty cells."""
    frame = DrumFrame.of(samples)
    p = polar(samples)
    r = 0.5 * frame.diameter
    edges = np.linspace(-r, r, max(1, int(round(frame.diameter / cell))) + 1)
    sel = p.present
    h, v = p.h[sel], p.v[sel]
    counts = np.histogram2d(h, v, bins=(edges, edges))[0]
    sum_h = np.histogram2d(h, v, bins=(edges, edges), weights=p.vh[sel])[0]
    sum_v = np.histogram2d(h, v, bins=(edges, edges), weights=p.vv[sel])[0]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_h = np.where(counts > 0, sum_h / counts, np.nan)
        mean_v = np.where(counts > 0, sum_v / counts, np.nan)
    return edges, edges.copy(), counts / max(samples.n_frames, 1), mean_h, mean_v
