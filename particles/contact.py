"""The contact laws' kernels and the particle–particle force kernel.

The linear law (:func:`spring_dashpot`, registered as ``"linear"`` in ``particles.laws``),
for a contact of body A with body B along the unit
normal n (from A towards B), overlap δ > 0 and the velocity of A's contact point
relative to B's, v_rel:

* normal:  f_n = max(0, k_n δ + c_n v_n), v_n = v_rel·n; force on A is −f_n n.
  The force is clipped at zero so that dry grains never pull on each other; the
  damping c_n is calibrated for that clipped law (``species.damping_ratio``), so a
  collision restores exactly the restitution it was given.
* tangential: a spring on the accumulated tangential displacement ξ (the history),
  kept on the current tangent plane by projecting and rescaling to its old length
  each step, plus a dashpot:  F_t = −k_t ξ − c_t v_t, limited by Coulomb's
  |F_t| ≤ μ f_n; when sliding, ξ is reset to the spring length the slider allows.
* torques: a contact force acts at the contact point, ℓ_A = r_A − δ/2 from A's centre
  (ℓ_A + ℓ_B = |x_B − x_A| for a pair, so angular momentum is conserved exactly);
  r − δ for a wall contact.

Decomposition-independent sums: a pair is always evaluated with A the particle of the
lower global id (the list keeps each pair in the row of that particle), and the
per-particle sums are accumulated in 64-bit fixed point (``force_quantum`` newtons per
unit).  Integer addition is associative, so the total
on every particle is bitwise the same whatever the order in which its contacts are
visited, whatever the memory order of the particles and whatever the split over MPI
ranks.  The quantum is set so that no credible contact force can overflow
(:func:`fixed_point_quanta`); the resolution it leaves is about 1e-11 of the weight of
the lightest particle.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.extending import overload

from .bundles import FORCE, SUM_COLUMNS, TORQUE, HertzMindlinOnly, LinearOnly
from .cache_hints import prefetch
from .laws import HERTZ_MINDLIN

#: a contact's force beyond its elastic force at this many largest diameters of overlap
#: (half a diameter) is a blow-up
FORCE_LIMIT_OVERLAP = 0.5
#: headroom: contacts that may sum on one particle before an int64 could overflow
MAX_CONTACTS_PER_PARTICLE = 64


def fixed_point_quanta(force_limit: float, max_radius: float) -> tuple[float, float, float]:
    """(force quantum [N], torque quantum [N m], per-contact force limit [N]) for the
    given limit (the largest elastic force at ``FORCE_LIMIT_OVERLAP`` diameters)."""
    quantum = force_limit * MAX_CONTACTS_PER_PARTICLE / 2.0**62
    return quantum, quantum * max_radius, force_limit


# inlined in numba's IR: compiled as a function of its own, LLVM left it a call per
# contact, its tuples passed through memory (12 % of the pair kernel).  Its branches are
# selects, so that the pair kernel's loop over a block of contacts is vectorised.
@njit(cache=True, inline="always")
def spring_dashpot(n, overlap, v, spring, coefficients, dt, update, spring_slides=False):
    """The linear law of one contact: (force on A (fx, fy, fz), tangential force F_t
    (ftx, fty, ftz), f_n, the spring ξ after the step).

    n: unit normal from A to B; v: velocity of A's contact point relative to B's;
    ``spring``: the tangential displacement ξ of A relative to B the last step left,
    moved on by this step's when ``update`` (else the force is the one the last
    evaluation at the same state applied); ``coefficients``: (k_n, k_t, c_n, c_t, μ).
    When the contact slides, the spring is reset to the length that gives the Coulomb
    force with the dashpot's force, or with ``spring_slides`` to the length that gives it
    alone (the history scaled back to the limit, which a spring that stiffens as the
    contact loads needs: see :func:`hertz_mindlin_contact`).
    """
    nx, ny, nz = n
    vx, vy, vz = v
    kn, kt, cn, ct, mu = coefficients
    vn = vx * nx + vy * ny + vz * nz
    fn = kn * overlap + cn * vn
    fn = 0.0 if fn < 0.0 else fn
    # tangential relative velocity
    vtx = vx - vn * nx
    vty = vy - vn * ny
    vtz = vz - vn * nz
    sx, sy, sz = spring
    if update:
        # history: project onto the current tangent plane, keep its length, then add
        # this step's tangential displacement
        old2 = sx * sx + sy * sy + sz * sz
        sn = sx * nx + sy * ny + sz * nz
        px = sx - sn * nx
        py = sy - sn * ny
        pz = sz - sn * nz
        new2 = px * px + py * py + pz * pz
        held = old2 > 0.0
        rescaled = held & (new2 > 0.0)
        scale = math.sqrt(old2 / (new2 if rescaled else 1.0))
        sx = px * scale if rescaled else (px if held else sx)
        sy = py * scale if rescaled else (py if held else sy)
        sz = pz * scale if rescaled else (pz if held else sz)
        sx += vtx * dt
        sy += vty * dt
        sz += vtz * dt
    ftx = -kt * sx - ct * vtx
    fty = -kt * sy - ct * vty
    ftz = -kt * sz - ct * vtz
    ft2 = ftx * ftx + fty * fty + ftz * ftz
    limit = mu * fn
    slides = ft2 > limit * limit
    ratio = limit / math.sqrt(ft2 if slides else 1.0)
    ftx = ftx * ratio if slides else ftx
    fty = fty * ratio if slides else fty
    ftz = ftz * ratio if slides else ftz
    # the spring length the slider allows (one division, off the force's path)
    compliance = -1.0 / (kt if slides else 1.0)
    if spring_slides:
        rx, ry, rz = ftx * compliance, fty * compliance, ftz * compliance
    else:
        rx, ry, rz = (ftx + ct * vtx) * compliance, (fty + ct * vty) * compliance, (ftz + ct * vtz) * compliance
    sx = rx if slides else sx
    sy = ry if slides else sy
    sz = rz if slides else sz
    return (-fn * nx + ftx, -fn * ny + fty, -fn * nz + ftz), (ftx, fty, ftz), fn, (sx, sy, sz)


@njit(cache=True, inline="always")
def hertz_mindlin_contact(n, overlap, v, spring, coefficients, dt, update):
    """The Hertz–Mindlin law (``particles.laws``): the linear law's kernel with the
    stiffnesses K √δ and dampings C δ^{1/4} of the current overlap, from
    ``coefficients`` (K_n, K_t, C_n, C_t, μ).

    A sliding contact's spring is set to carry the whole Coulomb force.  Set to carry
    it with the dashpot's force (the linear law's slider), the spring would be stored
    pointing backwards whenever the dashpot alone exceeds the limit, as it does as a
    contact begins (both forces grow as δ^{1/4} there); the spring then stiffens as
    √δ, faster than the dashpot, and turns the friction against the slip."""
    return spring_dashpot(n, overlap, v, spring, hertz_mindlin_coefficients(coefficients, overlap), dt, update,
                          True)


@njit(cache=True, inline="always")
def hertz_mindlin_coefficients(coefficients, overlap):
    """(K_n √δ, K_t √δ, C_n δ^{1/4}, C_t δ^{1/4}, μ): the linear law's coefficients of a
    Hertz–Mindlin contact of overlap δ."""
    kn, kt, cn, ct, mu = coefficients
    root = math.sqrt(overlap)
    quarter = math.sqrt(root)
    return kn * root, kt * root, cn * quarter, ct * quarter, mu


def contact_law(kind, law, coefficients, n, overlap, v, spring, dt, update):
    """The force of one contact under the law with registry code ``law``
    (``particles.laws``), in a table of ``kind`` (``bundles.LinearOnly``,
    ``HertzMindlinOnly`` or ``PerPairLaws``): what :func:`spring_dashpot` returns.
    Compiled code is chosen by the kind's type: a table of one law compiles that law's
    kernel alone, with no branch; a table of several selects on each contact's code.
    (Python stand-in of the overload.)"""
    if law == HERTZ_MINDLIN:
        return hertz_mindlin_contact(n, overlap, v, spring, coefficients, dt, update)
    return spring_dashpot(n, overlap, v, spring, coefficients, dt, update)


@overload(contact_law, inline="always")
def _contact_law_of_kind(kind, law, coefficients, n, overlap, v, spring, dt, update):
    table = getattr(kind, "instance_class", None)
    if table is LinearOnly:
        def one_law(kind, law, coefficients, n, overlap, v, spring, dt, update):
            return spring_dashpot(n, overlap, v, spring, coefficients, dt, update)
    elif table is HertzMindlinOnly:
        def one_law(kind, law, coefficients, n, overlap, v, spring, dt, update):
            return hertz_mindlin_contact(n, overlap, v, spring, coefficients, dt, update)
    else:
        def one_law(kind, law, coefficients, n, overlap, v, spring, dt, update):
            hertz = law == HERTZ_MINDLIN
            scaled = hertz_mindlin_coefficients(coefficients, overlap if hertz else 1.0)
            return spring_dashpot(n, overlap, v, spring, scaled if hertz else coefficients, dt, update, hertz)
    return one_law


@njit(cache=True)
def rolling_torque(n, w, fn, mu_roll, r_eff, i_eff, dt):
    """Rolling resistance on A: the torque (mx, my, mz) of the constant directional
    torque model (type A of Ai et al., Powder Technol. 206, 2011), −μ_r R* F_n ω_r/|ω_r|.

    ω_r is the relative rolling velocity, w = ω_A − ω_B without its component along the
    normal n (twisting is left free); R* = r_A r_B/(r_A + r_B) (r_A for a wall).  The
    torque is limited to I* |ω_r|/Δt (I* the effective moment of inertia) so that in one
    step it can at most stop the relative rolling, never reverse it: without the limit
    the constant torque rocks a resting contact to and fro.
    """
    nx, ny, nz = n
    wx, wy, wz = w
    wn = wx * nx + wy * ny + wz * nz
    wx -= wn * nx
    wy -= wn * ny
    wz -= wn * nz
    w = math.sqrt(wx * wx + wy * wy + wz * wz)
    if w == 0.0:
        return 0.0, 0.0, 0.0
    m = mu_roll * r_eff * fn
    cap = i_eff * w / dt
    if m > cap:
        m = cap
    return -m * wx / w, -m * wy / w, -m * wz / w


@njit(cache=True, inline="always")
def quantised(x, inv_quantum):
    """x in units of the quantum, rounded to the nearest (a float holding an integer:
    exact, as every rounding is done by the time it is one)."""
    return np.floor(x * inv_quantum + 0.5)


@njit(cache=True)
def _to_fixed(x, inv_quantum):
    return np.int64(quantised(x, inv_quantum))


@njit(cache=True, inline="always")
def _fixed3(x, inv_quantum):
    """A 3-vector in units of the quantum."""
    return _to_fixed(x[0], inv_quantum), _to_fixed(x[1], inv_quantum), _to_fixed(x[2], inv_quantum)


@njit(cache=True, inline="always")
def _add_row(rows, i, column, q, sign):
    rows[i, column] += sign * q[0]
    rows[i, column + 1] += sign * q[1]
    rows[i, column + 2] += sign * q[2]


@njit(cache=True)
def add_fixed(rows, i, column, x, inv_quantum):
    """+x (a 3-vector) on row i of the sums ``rows`` (``Sums.rows``), at ``column``
    (``FORCE`` or ``TORQUE``)."""
    _add_row(rows, i, column, _fixed3(x, inv_quantum), 1)


@njit(cache=True)
def _add_opposite(rows, a, b, column, x, inv_quantum):
    """+x on a and −x on b, quantised once, so the pair's sum is exactly zero."""
    q = _fixed3(x, inv_quantum)
    _add_row(rows, a, column, q, 1)
    _add_row(rows, b, column, q, -1)


@njit(cache=True, inline="always")
def contact_velocity(n, la, lb, va, vb, wa, wb):
    """v_rel = v_a − v_b + (ℓ_a ω_a + ℓ_b ω_b) × n, the velocity of A's contact point
    relative to B's (ℓ_b = 0 and ω_b = 0 for a wall, whose own velocity is in v_b)."""
    nx, ny, nz = n
    wx = la * wa[0] + lb * wb[0]
    wy = la * wa[1] + lb * wb[1]
    wz = la * wa[2] + lb * wb[2]
    return (va[0] - vb[0] + (wy * nz - wz * ny), va[1] - vb[1] + (wz * nx - wx * nz),
            va[2] - vb[2] + (wx * ny - wy * nx))


@njit(cache=True, inline="always")
def tangential_torque(n, ft, lever):
    """ℓ n × F_t: the torque of the tangential force about a body's centre."""
    nx, ny, nz = n
    ftx, fty, ftz = ft
    return lever * (ny * ftz - nz * fty), lever * (nz * ftx - nx * ftz), lever * (nx * fty - ny * ftx)


@njit(cache=True)
def record_contact(report, k, overlap, f):
    """Entry k's overlap and force into a report (zeros where it is not in contact)."""
    report.overlap[k] = overlap
    report.force[k, 0] = f[0]
    report.force[k, 1] = f[1]
    report.force[k, 2] = f[2]


@njit(cache=True)
def relax_spring(history, k):
    history[k, 0] = 0.0
    history[k, 1] = 0.0
    history[k, 2] = 0.0


#: the near list's skin as a fraction of the list's (``Motion.near_skin``)
NEAR_SKIN_FRACTION = 1.0 / 6.0


@njit(cache=True, inline="always")
def _gap_below(position, radius, pairs, k, margin):
    """Whether entry k's spheres are closer than ``margin`` (overlap for 0)."""
    i = pairs.row[k]
    j = pairs.neighbour[k]
    dx = position[j, 0] - position[i, 0]
    dy = position[j, 1] - position[i, 1]
    dz = position[j, 2] - position[i, 2]
    r = radius[i] + radius[j] + margin
    return dx * dx + dy * dy + dz * dz < r * r


@njit(cache=True)
def list_near_entries(bodies, pairs, near_skin):
    """The near entries into ``pairs.near`` (and their particles into
    ``pairs.near_particles``): those among owned particles whose spheres are closer
    than ``near_skin``, and those touching.

    Only they are tested for contact, until the particles may have moved half the near
    skin since (:func:`keep_near_entries`): in a dense bed about 60 % of the list's
    entries lie within a sixth of its skin, most of them within microns of contact.
    The entries with a ghost are left out; every call that evaluates them tests them
    all (:func:`listed_ghost_contacts`)."""
    ghosts, touching, near, particles = pairs.ghost_entries, pairs.touching, pairs.near, pairs.near_particles
    position, radius = bodies.position, bodies.radius
    g = 0
    count = 0
    for k in range(pairs.neighbour.shape[0]):
        if g < ghosts.shape[0] and ghosts[g] == k:      # (ghost_entries are sorted)
            g += 1
            continue
        near[count] = k
        particles[count, 0] = pairs.row[k]
        particles[count, 1] = pairs.neighbour[k]
        count += _gap_below(position, radius, pairs, k, near_skin) | (touching[k] != 0)
    pairs.near_count[0] = count
    pairs.near_moved[0] = 0.0


@njit(cache=True)
def keep_near_entries(bodies, pairs, fastest, dt, near_skin):
    """After a drift in which no particle moved more than ``fastest`` × Δt: the near
    entries listed anew once two particles may together have closed the near skin (an
    entry left out could then touch)."""
    moved = pairs.near_moved[0] + fastest * dt
    pairs.near_moved[0] = moved
    if 2.0 * moved >= near_skin:
        list_near_entries(bodies, pairs, near_skin)


@njit(cache=True)
def mark_contacts(bodies, pairs, update):
    """The near entries in contact, in list order, into ``pairs.contacts``; returns how
    many.  With ``update`` the others stop touching (their springs are relaxed when
    they touch again); the contacts keep their flags, which the evaluation reads.

    One flat pass over the near entries that only stores, without a branch: rows hold
    about five entries, too few for a loop over a row's entries to run well (its exit
    is mispredicted at every row), and a contact among ~25 entries is a mispredicted
    branch of its own.  It reads each entry's particles from ``pairs.near_particles``,
    in the order of the pass, not through the entry's index (two dependent loads less:
    a quarter of the pass).  In a bed of one size the reach is ``pairs.reach``, and no
    radius is read (B's is a random access: a sixth of the pass)."""
    near, out, touching = pairs.near, pairs.contacts, pairs.touching
    particles = pairs.near_particles.reshape(pairs.near_particles.size)
    flat = bodies.position.reshape(bodies.position.size)
    radius = bodies.radius
    reach = pairs.reach[0]
    uniform = reach > 0.0
    three = np.uint64(3)
    count = 0
    for q in range(pairs.near_count[0]):
        # unsigned indices into flat rows: no wraparound tests, no multiply by a stride
        # (a third of the pass)
        a = np.uint64(particles[2 * q])
        b = np.uint64(particles[2 * q + 1])
        i, j = three * a, three * b
        dx = flat[j] - flat[i]
        dy = flat[j + 1] - flat[i + 1]
        dz = flat[j + 2] - flat[i + 2]
        r = reach if uniform else radius[a] + radius[b]     # (loop-invariant: LLVM unswitches the loop)
        mark = np.uint8(dx * dx + dy * dy + dz * dz < r * r)
        k = near[q]
        out[count] = k
        count += mark
        if update:
            touching[k] &= mark
    return count


@njit(cache=True)
def listed_ghost_contacts(bodies, pairs, first, update):
    """The ghost entries in contact into ``pairs.contacts`` from ``first`` on (how many);
    with ``update`` the others stop touching.  (They are few, at the sub-domain's faces.)"""
    count = 0
    for q in range(pairs.ghost_entries.shape[0]):
        k = pairs.ghost_entries[q]
        inside = _gap_below(bodies.position, bodies.radius, pairs, k, 0.0)
        pairs.contacts[first + count] = k
        count += inside
        if update:
            pairs.touching[k] &= np.uint8(inside)
    return count


@njit(cache=True)
def find_contacts(bodies, pairs, update):
    """The entries in contact, listed in ``pairs.contacts``; returns how many.  Of the
    entries among owned particles only the near ones are tested, then every entry with
    a ghost; with ``update`` those that have parted stop touching, as they are tested."""
    count = mark_contacts(bodies, pairs, update)
    return count + listed_ghost_contacts(bodies, pairs, count, update)


#: contacts evaluated together: gathered into a block, their geometry and law computed in
#: one loop over the block that LLVM vectorises, then added into the sums.  A block of 32
#: (11 KB) stays in the L1 cache; 256 ran 15 % slower.
BLOCK = 32
# a block's fields, each a run of BLOCK lanes of one flat float64 array (constant offsets,
# so that LLVM sees that the fields never overlap and vectorises without runtime checks).
# In: the canonical pair's separation x_B − x_A, r_A + r_B, the radii, v_A − v_B, ω_A,
# ω_B, the spring, the law's coefficients and code; out: the unit normal, the overlap,
# f_n, the force on A, and the quantised force on A and torques on A and on B.  The
# spring is updated in place.
(_DX, _DY, _DZ, _REACH, _RA, _RB, _DVX, _DVY, _DVZ, _WAX, _WAY, _WAZ, _WBX, _WBY, _WBZ, _SX, _SY, _SZ,
 _KN, _KT, _CN, _CT, _MU, _LAW, _NX, _NY, _NZ, _OVERLAP, _FN, _FX, _FY, _FZ, _QFX, _QFY, _QFZ,
 _QAX, _QAY, _QAZ, _QBX, _QBY, _QBZ) = range(0, 41 * BLOCK, BLOCK)
BLOCK_FIELDS = 41


@njit(cache=True)
def new_block():
    """Scratch for one block of contacts (``pair_forces``): its fields, and the entry and
    the particles A and B of each lane."""
    return np.zeros(BLOCK_FIELDS * BLOCK), np.zeros(3 * BLOCK, np.uint64)


class FlatRows(NamedTuple):
    """Flat views of the (N, 3) arrays and species tables a block reads and writes, made
    once per call of :func:`pair_forces`: a flat row is three consecutive elements,
    whose index costs no multiply by a stride."""

    position: np.ndarray
    velocity: np.ndarray
    omega: np.ndarray
    history: np.ndarray
    sums: np.ndarray             # Sums.rows flat: a particle's row is SUM_COLUMNS elements
    law: np.ndarray
    kn: np.ndarray
    kt: np.ndarray
    cn: np.ndarray
    ct: np.ndarray
    mu: np.ndarray
    mu_roll: np.ndarray


@njit(cache=True)
def _flat(a):
    return a.reshape(a.size)


@njit(cache=True)
def flat_rows(bodies, sums, pairs, table):
    return FlatRows(_flat(bodies.position), _flat(bodies.velocity), _flat(bodies.angular_velocity),
                    _flat(pairs.history), _flat(sums.rows), _flat(table.law), _flat(table.kn),
                    _flat(table.kt), _flat(table.cn), _flat(table.ct), _flat(table.mu), _flat(table.mu_roll))


@njit(cache=True, inline="always")
def _gather_block(bodies, pairs, flat, n_species, first, count, update, block, lanes):
    """The contacts ``pairs.contacts[first:first + count]`` into the block's lanes, A
    the entry's row, which the list keeps to be its pair's lower-id particle
    (``neighbours.rows_by_lower_id``); a contact just begun starts with a relaxed
    spring.  Indices are unsigned and rows flat, so that an
    index costs no wraparound test and no multiply by a stride.  With one species
    (``n_species`` 1) the law's coefficients are the block's already
    (:func:`_fill_coefficients`): six loads and six stores a contact less; in a bed of
    one size so are the radii (:func:`_fill_radii`)."""
    position, velocity, omega, history = flat.position, flat.velocity, flat.omega, flat.history
    radius, species, touching = bodies.radius, bodies.species, pairs.touching
    law, kn, kt, cn, ct, mu = flat.law, flat.kn, flat.kt, flat.cn, flat.ct, flat.mu
    uniform = pairs.reach[0] > 0.0
    three = np.uint64(3)
    for c in range(count):
        k = np.uint64(pairs.contacts[first + c])
        a = np.uint64(pairs.row[k])        # (a row is its pairs' lower-id particle)
        b = np.uint64(pairs.neighbour[k])
        lanes[3 * c] = k
        lanes[3 * c + 1] = a
        lanes[3 * c + 2] = b
        a3, b3, k3 = three * a, three * b, three * k
        if not touching[k]:                # a contact just begun: a relaxed spring
            history[k3] = 0.0
            history[k3 + 1] = 0.0
            history[k3 + 2] = 0.0
            if update:
                touching[k] = 1
        block[_DX + c] = position[b3] - position[a3]
        block[_DY + c] = position[b3 + 1] - position[a3 + 1]
        block[_DZ + c] = position[b3 + 2] - position[a3 + 2]
        if not uniform:
            ra, rb = radius[a], radius[b]
            block[_REACH + c] = ra + rb
            block[_RA + c] = ra
            block[_RB + c] = rb
        block[_DVX + c] = velocity[a3] - velocity[b3]
        block[_DVY + c] = velocity[a3 + 1] - velocity[b3 + 1]
        block[_DVZ + c] = velocity[a3 + 2] - velocity[b3 + 2]
        block[_WAX + c] = omega[a3]
        block[_WAY + c] = omega[a3 + 1]
        block[_WAZ + c] = omega[a3 + 2]
        block[_WBX + c] = omega[b3]
        block[_WBY + c] = omega[b3 + 1]
        block[_WBZ + c] = omega[b3 + 2]
        block[_SX + c] = history[k3]
        block[_SY + c] = history[k3 + 1]
        block[_SZ + c] = history[k3 + 2]
        if n_species == 1:
            continue
        s = np.uint64(species[a]) * n_species + np.uint64(species[b])
        block[_KN + c] = kn[s]
        block[_KT + c] = kt[s]
        block[_CN + c] = cn[s]
        block[_CT + c] = ct[s]
        block[_MU + c] = mu[s]
        block[_LAW + c] = law[s]


@njit(cache=True)
def _fill_coefficients(flat, block):
    """Every lane's law coefficients and code those of the one species pair."""
    for c in range(BLOCK):
        block[_KN + c] = flat.kn[0]
        block[_KT + c] = flat.kt[0]
        block[_CN + c] = flat.cn[0]
        block[_CT + c] = flat.ct[0]
        block[_MU + c] = flat.mu[0]
        block[_LAW + c] = flat.law[0]


@njit(cache=True)
def _fill_radii(pairs, block):
    """Every lane's radii and reach those of the bed of one size (``pairs.reach`` > 0)."""
    reach = pairs.reach[0]
    for c in range(BLOCK):
        block[_REACH + c] = reach
        block[_RA + c] = 0.5 * reach
        block[_RB + c] = 0.5 * reach


@njit(cache=True)
def fill_shared_lanes(flat, pairs, n_species, block):
    """The lanes every contact of a call shares, written once (the gather skips them):
    the law's coefficients with one species, the radii in a bed of one size."""
    if n_species == 1:
        _fill_coefficients(flat, block)
    if pairs.reach[0] > 0.0:
        _fill_radii(pairs, block)


@njit(cache=True, inline="always")
def prefetch_sums(sum_rows, count, lanes):
    """The line of B's sums (``Sums.rows`` flat) asked for while the block's laws are
    computed: B is the lane's random access (A's rows come in list order), and its
    sums' read-modify-write waited on it (a fifth of the block's adding, 100,000
    particles)."""
    width = np.uint64(SUM_COLUMNS)
    for c in range(count):
        prefetch(sum_rows, width * lanes[3 * c + 2])


# error_model="numpy": a division is IEEE's, without the test for zero that would keep
# the loop scalar (every divisor here is a length or a stiffness, or selected away)
@njit(cache=True, error_model="numpy")
def _block_laws(block, kind, dt, update, inv_force_quantum, inv_torque_quantum):
    """Geometry, relative velocity, law and quantised sums of every lane of a block
    (lanes past the block's contacts compute on stale data, and are not read)."""
    for c in range(BLOCK):
        dx, dy, dz = block[_DX + c], block[_DY + c], block[_DZ + c]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        inv = 1.0 / dist
        n = (dx * inv, dy * inv, dz * inv)
        overlap = block[_REACH + c] - dist
        la = block[_RA + c] - 0.5 * overlap
        lb = block[_RB + c] - 0.5 * overlap
        # v_A − v_B is gathered as one difference, so B's velocity here is zero
        v = contact_velocity(n, la, lb, (block[_DVX + c], block[_DVY + c], block[_DVZ + c]), (0.0, 0.0, 0.0),
                             (block[_WAX + c], block[_WAY + c], block[_WAZ + c]),
                             (block[_WBX + c], block[_WBY + c], block[_WBZ + c]))
        coefficients = (block[_KN + c], block[_KT + c], block[_CN + c], block[_CT + c], block[_MU + c])
        f, ft, fn, spring = contact_law(kind, np.int64(block[_LAW + c]), coefficients, n, overlap, v,
                                        (block[_SX + c], block[_SY + c], block[_SZ + c]), dt, update)
        block[_SX + c], block[_SY + c], block[_SZ + c] = spring
        block[_NX + c], block[_NY + c], block[_NZ + c] = n
        block[_OVERLAP + c] = overlap
        block[_FN + c] = fn
        block[_FX + c], block[_FY + c], block[_FZ + c] = f
        block[_QFX + c] = quantised(f[0], inv_force_quantum)
        block[_QFY + c] = quantised(f[1], inv_force_quantum)
        block[_QFZ + c] = quantised(f[2], inv_force_quantum)
        ta = tangential_torque(n, ft, la)
        tb = tangential_torque(n, ft, lb)
        block[_QAX + c] = quantised(ta[0], inv_torque_quantum)
        block[_QAY + c] = quantised(ta[1], inv_torque_quantum)
        block[_QAZ + c] = quantised(ta[2], inv_torque_quantum)
        block[_QBX + c] = quantised(tb[0], inv_torque_quantum)
        block[_QBY + c] = quantised(tb[1], inv_torque_quantum)
        block[_QBZ + c] = quantised(tb[2], inv_torque_quantum)


@njit(cache=True, inline="always")
def _quanta_or_zero(block, field, ok):
    """A quantised lane field as an integer, or 0 where not ``ok`` (a field beyond the
    limit, or not a number, which no integer holds)."""
    return np.int64(block[field]) if ok else np.int64(0)


@njit(cache=True, inline="always")
def _add_block(sums, flat, count, block, lanes, report):
    """The block's springs into the list and its forces and torques into the sums (or,
    with a report, its forces and overlaps into the report); returns how many of its
    forces are beyond ``sums.force_limit`` (not a number counts as beyond), which are
    not added."""
    rows, history = flat.sums, flat.history
    three, width = np.uint64(3), np.uint64(SUM_COLUMNS)
    f0, t0 = np.uint64(FORCE), np.uint64(TORQUE)
    limit = sums.force_limit
    n_bad = 0
    for c in range(count):
        k, a, b = lanes[3 * c], lanes[3 * c + 1], lanes[3 * c + 2]
        if report is not None:             # (a branch numba removes from the step's version)
            record_contact(report, k, block[_OVERLAP + c], (block[_FX + c], block[_FY + c], block[_FZ + c]))
            continue
        k3 = three * k
        fa, fb = width * a + f0, width * b + f0
        ta, tb = width * a + t0, width * b + t0
        history[k3] = block[_SX + c]
        history[k3 + 1] = block[_SY + c]
        history[k3 + 2] = block[_SZ + c]
        # a force beyond the limit adds zeros: selects, not a branch
        ok = block[_FN + c] <= limit
        n_bad += not ok
        qx = _quanta_or_zero(block, _QFX + c, ok)
        qy = _quanta_or_zero(block, _QFY + c, ok)
        qz = _quanta_or_zero(block, _QFZ + c, ok)
        rows[fa] += qx
        rows[fa + 1] += qy
        rows[fa + 2] += qz
        rows[fb] -= qx
        rows[fb + 1] -= qy
        rows[fb + 2] -= qz
        rows[ta] += _quanta_or_zero(block, _QAX + c, ok)
        rows[ta + 1] += _quanta_or_zero(block, _QAY + c, ok)
        rows[ta + 2] += _quanta_or_zero(block, _QAZ + c, ok)
        rows[tb] += _quanta_or_zero(block, _QBX + c, ok)
        rows[tb + 1] += _quanta_or_zero(block, _QBY + c, ok)
        rows[tb + 2] += _quanta_or_zero(block, _QBZ + c, ok)
    return n_bad


@njit(cache=True)
def _add_rolling(bodies, sums, flat, n_species, dt, count, block, lanes):
    """The rolling resistance of the block's contacts on A, and its opposite on B."""
    radius, inertia, species = bodies.radius, bodies.inertia, bodies.species
    for c in range(count):
        a, b = np.int64(lanes[3 * c + 1]), np.int64(lanes[3 * c + 2])
        roll = flat.mu_roll[np.uint64(species[a]) * n_species + np.uint64(species[b])]
        fn = block[_FN + c]
        if roll > 0.0 and fn > 0.0 and fn <= sums.force_limit:
            ra, rb, ia, ib = radius[a], radius[b], inertia[a], inertia[b]
            w_rel = (block[_WAX + c] - block[_WBX + c], block[_WAY + c] - block[_WBY + c],
                     block[_WAZ + c] - block[_WBZ + c])
            n = (block[_NX + c], block[_NY + c], block[_NZ + c])
            m = rolling_torque(n, w_rel, fn, roll, ra * rb / (ra + rb), ia * ib / (ia + ib), dt)
            _add_opposite(sums.rows, a, b, TORQUE, m, sums.inv_torque_quantum)


@njit(cache=True)
def pair_forces(bodies, sums, pairs, table, dt, report=None):
    """Add the particle–particle contacts of the list's entries to the sums (on a
    parallel rank, those with ghosts too, once the ghosts have arrived).

    ``pairs.history[k]``: ξ of entry k, in the lower-id particle's frame, valid while
    ``pairs.touching[k]`` is 1 (a flag, so that the many entries not in contact cost one
    byte of memory traffic, not 24).
    The entries in contact are found first (:func:`find_contacts`), then evaluated
    ``BLOCK`` at a time: gathered, computed in one vectorised loop, added.
    Returns (number of contacts, number of forces beyond ``sums.force_limit``).

    With a ``report`` (a ``Report`` bundle) the springs and sums are left as they are
    and each entry's force on its lower-id particle and its overlap are written to it,
    as the last force evaluation applied them.  Without one (None) numba compiles the
    step's own version, in which the report's branches do not exist."""
    update = report is None
    if report is not None:
        report.overlap[:] = 0.0
        report.force[:] = 0.0
    n_contacts = find_contacts(bodies, pairs, update)
    block, lanes = new_block()
    flat = flat_rows(bodies, sums, pairs, table)
    n_species = np.uint64(table.kn.shape[1])
    rolling = table.mu_roll.max() > 0.0
    fill_shared_lanes(flat, pairs, n_species, block)
    n_bad = 0
    for first in range(0, n_contacts, BLOCK):
        count = min(BLOCK, n_contacts - first)
        _gather_block(bodies, pairs, flat, n_species, first, count, update, block, lanes)
        if report is None:
            prefetch_sums(flat.sums, count, lanes)
        _block_laws(block, table.kind, dt, update, sums.inv_force_quantum, sums.inv_torque_quantum)
        n_bad += _add_block(sums, flat, count, block, lanes, report)
        if rolling and report is None:     # (a call in _add_block's loop, even one never made, cost 8 %)
            _add_rolling(bodies, sums, flat, n_species, dt, count, block, lanes)
    return n_contacts, n_bad
