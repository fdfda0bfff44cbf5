"""Filling a drum with non-overlapping particles at rest.

* ``lattice``: a simple-cubic lattice of spacing (1 + gap)·d_max filling the drum from
  the bottom (lowest sites first), each site jittered by a small random offset so the
  bed does not stay crystalline; species assigned to sites by ``arrangement``.
* ``random``: random sequential addition in the lower part of the drum (largest
  particles first), each new sphere tried at random until it overlaps nothing.

Arrangements of the species: ``mixed`` (random order), ``axial`` (species in turn
along the drum axis: the first species in x < 0, the second in x > 0 for two) and
``layered`` (the first species at the bottom).
"""
from __future__ import annotations

import numpy as np

from particles.species import Species
from particles.state import ParticleState
from particles.walls import Drum

ARRANGEMENTS = ("mixed", "axial", "layered")
METHODS = ("lattice", "random")


def _drum_frame(drum: Drum):
    axis = np.asarray(drum.axis, float)
    axis = axis / np.linalg.norm(axis)
    # "up" is +z unless the axis is vertical
    up = np.array([0.0, 0.0, 1.0])
    if abs(axis @ up) > 0.99:
        up = np.array([0.0, 1.0, 0.0])
    up = up - (up @ axis) * axis
    up /= np.linalg.norm(up)
    side = np.cross(up, axis)
    return np.asarray(drum.centre, float), axis, side, up


def fill_drum(drum: Drum, species: list[Species], counts: list[int], method: str = "lattice",
              arrangement: str = "mixed", seed: int = 0, gap: float = 0.05,
              jitter: float = 0.02) -> ParticleState:
    """``counts[s]`` particles of ``species[s]`` inside ``drum``, at rest, non-overlapping."""
    if method not in METHODS:
        raise ValueError(f"fill method {method!r} is unknown; valid: {', '.join(METHODS)}")
    if arrangement not in ARRANGEMENTS:
        raise ValueError(f"fill arrangement {arrangement!r} is unknown; valid: {', '.join(ARRANGEMENTS)}")
    if len(counts) != len(species):
        raise ValueError(f"fill counts has {len(counts)} entries for {len(species)} species")
    for s, c in zip(species, counts):
        if not (isinstance(c, (int, np.integer)) and c >= 0):
            raise ValueError(f"count of species {s.name!r} = {c!r} is invalid; allowed: an integer >= 0")
    rng = np.random.default_rng(seed)
    total = int(sum(counts))
    centre, axis, side, up = _drum_frame(drum)
    R, H = 0.5 * drum.diameter, 0.5 * drum.length
    d_max = max(s.diameter for s, c in zip(species, counts) if c > 0) if total else 1.0
    if method == "lattice":
        a = (1.0 + gap) * d_max
        r_site = 0.5 * d_max + jitter * d_max
        xs = np.arange(-H + r_site, H - r_site + 1e-15, a)
        ys = np.arange(-R + r_site, R - r_site + 1e-15, a)
        X, Y, Z = np.meshgrid(xs, ys, ys, indexing="ij")
        u, v, w = X.ravel(), Y.ravel(), Z.ravel()
        inside = np.hypot(v, w) + r_site <= R
        u, v, w = u[inside], v[inside], w[inside]
        order = np.lexsort((u, v, w))       # lowest first (w is "up")
        if len(order) < total:
            raise ValueError(f"the drum holds only {len(order)} lattice sites of spacing {a:.3g} m; "
                             f"asked for {total} particles")
        order = order[:total]
        u, v, w = u[order], v[order], w[order]
        u = u + rng.uniform(-jitter, jitter, total) * d_max
        v = v + rng.uniform(-jitter, jitter, total) * d_max
        w = w + rng.uniform(-jitter, jitter, total) * d_max
        local = np.stack([u, v, w], axis=1)
        species_index = _arrange(counts, local, arrangement, rng)
    else:
        species_index, local = _random_fill(species, counts, R, H, rng, gap)
        if arrangement != "mixed":
            species_index = _arrange(counts, local, arrangement, rng)
    position = centre + local[:, 0:1] * axis + local[:, 1:2] * side + local[:, 2:3] * up
    return ParticleState.from_species(species, species_index, position)


def _arrange(counts, local, arrangement, rng):
    n = len(local)
    labels = np.repeat(np.arange(len(counts)), counts)
    if arrangement == "mixed":
        return rng.permutation(labels)
    key = local[:, 0] if arrangement == "axial" else local[:, 2]
    out = np.empty(n, np.int64)
    out[np.argsort(key, kind="stable")] = labels
    return out


def _random_fill(species, counts, R, H, rng, gap):
    order = sorted(range(len(species)), key=lambda s: -species[s].diameter)
    placed, radii, labels = [], [], []
    for s in order:
        r = 0.5 * species[s].diameter * (1.0 + gap)
        for _ in range(counts[s]):
            for attempt in range(20000):
                # lower part of the drum first, rising as attempts fail
                top = -R + 2 * R * min(1.0, 0.5 + attempt / 4000)
                p = np.array([rng.uniform(-H + r, H - r), rng.uniform(-R + r, R - r),
                              rng.uniform(-R + r, top)])
                if np.hypot(p[1], p[2]) + r > R:
                    continue
                if placed:
                    d = np.linalg.norm(np.asarray(placed) - p, axis=1)
                    if np.any(d < np.asarray(radii) + r):
                        continue
                placed.append(p); radii.append(r); labels.append(s)
                break
            else:
                raise ValueError(f"could not place all particles of species {species[s].name!r} "
                                 f"at random; the drum is too full for a random fill")
    return np.array(labels, np.int64), np.array(placed).reshape(-1, 3)
