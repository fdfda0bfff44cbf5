"""Filling a drum with non-overlapping particles at rest.

* ``lattice``: a simple-cubic lattice of spacing (1 + gap)·d_max filling the drum from
  the bottom (lowest sites first), each site jittered by a small random offset so the
  bed does not stay crystalline; species assigned to sites by ``arrangement``.
* ``random``: random sequential addition in the lower part of the drum (largest
  particles first), each new sphere tried at random until it overlaps nothing.

Arrangements of the species: ``mixed`` (random order), ``axial`` (species in turn
along the drum axis: the first species in x < 0, the second in x > 0 for two),
``sided`` (species in turn across the drum, horizontally: for the paper's drum the first
in y < 0, the second in y > 0) and ``layered`` (the first species at the bottom).
"""
from __future__ import annotations

import numpy as np

from particles.species import Species
from particles.state import ParticleState
from particles.walls import Drum

ARRANGEMENTS = ("mixed", "axial", "sided", "layered")
METHODS = ("lattice", "random")
#: the most lattice sites a fill may lay out (each costs about 100 bytes while filling)
MAX_LATTICE_SITES = 10**7
#: the most particles placed one by one at random (each try is tested against all placed)
MAX_RANDOM_PARTICLES = 20_000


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
    for s, c in zip(species, counts, strict=True):
        if not (isinstance(c, (int, np.integer)) and c >= 0):
            raise ValueError(f"count of species {s.name!r} = {c!r} is invalid; allowed: an integer >= 0")
    if method == "random" and sum(counts) > MAX_RANDOM_PARTICLES:
        raise ValueError(f"method 'random' places at most {MAX_RANDOM_PARTICLES} particles and fill.counts asks "
                         f"for {sum(counts)}; allowed: method = 'lattice' for more")
    rng = np.random.default_rng(seed)
    centre, axis, side, up = _drum_frame(drum)
    R, H = 0.5 * drum.diameter, 0.5 * drum.length
    if method == "lattice":
        local, species_index = _lattice_fill(species, counts, R, H, rng, gap, jitter, arrangement)
    else:
        species_index, local = _random_fill(species, counts, R, H, rng, gap)
        if arrangement != "mixed":
            species_index = _arrange(counts, local, arrangement, rng)
    position = centre + local[:, 0:1] * axis + local[:, 1:2] * side + local[:, 2:3] * up
    return ParticleState.from_species(species, species_index, position)


def _lattice_fill(species, counts, R, H, rng, gap, jitter, arrangement):
    """Sites of a simple-cubic lattice of *super-cells* of edge (1 + gap)·d_max, lowest
    first; a super-cell holds one particle of the largest size or k³ of a smaller one
    (k = how many fit along an edge), so a mixture packs as densely as its parts."""
    present = [s for s, c in enumerate(counts) if c > 0]
    d_max = max(species[s].diameter for s in present) if present else 1.0
    a = (1.0 + gap) * d_max
    edge = a * (1.0 + 2.0 * jitter)          # room for the jitter of a full super-cell
    _check_lattice_size(R, H, a, edge)
    xs = np.arange(-H + 0.5 * edge, H - 0.5 * edge + 1e-15, a)
    ys = np.arange(-R + 0.5 * edge, R - 0.5 * edge + 1e-15, a)
    X, Y, Z = np.meshgrid(xs, ys, ys, indexing="ij")
    centres = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    # a super-cell is usable when its whole cube lies inside the drum
    corner = np.hypot(np.abs(centres[:, 1]) + 0.5 * edge, np.abs(centres[:, 2]) + 0.5 * edge)
    centres = centres[corner <= R]
    centres = centres[np.lexsort((centres[:, 0], centres[:, 1], centres[:, 2]))]
    per_cell = {s: max(1, int(a // ((1.0 + gap) * species[s].diameter)) ** 3) for s in present}
    # super-cells needed by each species, then dealt out (mixed: at random; axial/layered
    # by position, see _arrange) from the bottom up
    need = {s: -(-counts[s] // per_cell[s]) for s in present}
    n_cells = sum(need.values())
    if n_cells > len(centres):
        raise ValueError(f"the drum holds only {len(centres)} lattice super-cells of edge {a:.3g} m; "
                         f"the particles asked for need {n_cells}")
    cells = centres[:n_cells]
    owner = _arrange([need.get(s, 0) for s in range(len(counts))], cells, arrangement, rng)
    positions, labels = [], []
    for s in present:
        k = round(per_cell[s] ** (1 / 3))
        sub = (np.arange(k) + 0.5) / k - 0.5
        offsets = a * np.stack(np.meshgrid(sub, sub, sub, indexing="ij"), axis=-1).reshape(-1, 3)
        mine = cells[owner == s]
        p = (mine[:, None, :] + offsets[None, :, :]).reshape(-1, 3)
        p = p[np.lexsort((p[:, 0], p[:, 1], p[:, 2]))][: counts[s]]
        positions.append(p)
        labels.append(np.full(len(p), s, np.int64))
    local = np.concatenate(positions) if positions else np.zeros((0, 3))
    species_index = np.concatenate(labels) if labels else np.zeros(0, np.int64)
    # jitter each particle within its site (by its own diameter, so that the gaps of
    # every size stay positive), then order bottom-first
    own = np.array([species[s].diameter for s in range(len(species))])[species_index]
    local = local + rng.uniform(-jitter, jitter, local.shape) * own[:, None]
    order = np.lexsort((local[:, 0], local[:, 1], local[:, 2]))
    return local[order], species_index[order]


def _check_lattice_size(R, H, a, edge):
    """The lattice's site count, from the drum's size alone, before any site is made."""
    along = max(0.0, (2 * H - edge) / a) + 1
    across = max(0.0, (2 * R - edge) / a) + 1
    sites = along * across * across
    if not sites <= MAX_LATTICE_SITES:
        raise ValueError(f"the lattice over the drum (drum.diameter = {2 * R:g} m, drum.length = {2 * H:g} m) "
                         f"would have {sites:.3g} sites of {a:.3g} m; allowed: at most {MAX_LATTICE_SITES:.0e} "
                         f"(lengths are in metres)")


def _arrange(counts, local, arrangement, rng):
    n = len(local)
    labels = np.repeat(np.arange(len(counts)), counts)
    if arrangement == "mixed":
        return rng.permutation(labels)
    key = local[:, {"axial": 0, "sided": 1, "layered": 2}[arrangement]]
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
                placed.append(p)
                radii.append(r)
                labels.append(s)
                break
            else:
                raise ValueError(f"could not place all particles of species {species[s].name!r} "
                                 f"at random; the drum is too full for a random fill")
    return np.array(labels, np.int64), np.array(placed).reshape(-1, 3)
