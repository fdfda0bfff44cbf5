"""The contact laws' kernels and the particle–particle force kernel.

The linear law (:func:`linear_contact`, registered as ``"linear"`` in ``particles.laws``),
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
lower global id, and the per-particle sums are accumulated in 64-bit fixed point
(``force_quantum`` newtons per unit).  Integer addition is associative, so the total
on every particle is bitwise the same whatever the order in which its contacts are
visited, whatever the memory order of the particles and whatever the split over MPI
ranks.  The quantum is set so that no credible contact force can overflow
(:func:`fixed_point_quanta`); the resolution it leaves is about 1e-11 of the weight of
the lightest particle.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.extending import overload

from .bundles import HertzMindlinOnly, LinearOnly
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
# contact, its tuples passed through memory (12 % of the pair kernel)
@njit(cache=True, inline="always")
def linear_contact(n, overlap, v, hist, h, coefficients, dt, update, spring_slides=False):
    """Force on A and the tangential force F_t of one contact, ((fx, fy, fz), (ftx, fty,
    ftz), f_n); updates ``hist[h]`` when ``update`` (else reports the force of the last
    update at the same state).

    n: unit normal from A to B; v: velocity of A's contact point relative to B's;
    ``hist[h]``: tangential displacement ξ of A relative to B; ``coefficients``:
    (k_n, k_t, c_n, c_t, μ) of the contact.  When the contact slides, the spring is
    reset to the length that gives the Coulomb force with the dashpot's force, or with
    ``spring_slides`` to the length that gives it alone (the history scaled back to
    the limit, which a spring that stiffens as the contact loads needs: see
    :func:`hertz_mindlin_contact`).
    """
    nx, ny, nz = n
    vx, vy, vz = v
    kn, kt, cn, ct, mu = coefficients
    vn = vx * nx + vy * ny + vz * nz
    fn = kn * overlap + cn * vn
    if fn < 0.0:
        fn = 0.0
    # tangential relative velocity
    vtx = vx - vn * nx
    vty = vy - vn * ny
    vtz = vz - vn * nz
    sx = hist[h, 0]
    sy = hist[h, 1]
    sz = hist[h, 2]
    if update:
        # history: project onto the current tangent plane, keep its length, then add
        # this step's tangential displacement
        old2 = sx * sx + sy * sy + sz * sz
        if old2 > 0.0:
            sn = sx * nx + sy * ny + sz * nz
            sx -= sn * nx
            sy -= sn * ny
            sz -= sn * nz
            new2 = sx * sx + sy * sy + sz * sz
            if new2 > 0.0:
                scale = math.sqrt(old2 / new2)
                sx *= scale
                sy *= scale
                sz *= scale
        sx += vtx * dt
        sy += vty * dt
        sz += vtz * dt
    # (without ``update`` the stored ξ is the one the last force evaluation left, so the
    # force below is exactly the one that evaluation applied)
    ftx = -kt * sx - ct * vtx
    fty = -kt * sy - ct * vty
    ftz = -kt * sz - ct * vtz
    ft2 = ftx * ftx + fty * fty + ftz * ftz
    limit = mu * fn
    if ft2 > limit * limit:
        if ft2 > 0.0:
            ratio = limit / math.sqrt(ft2)
            ftx *= ratio
            fty *= ratio
            ftz *= ratio
            # the spring length the slider allows (one division, off the force's path)
            compliance = -1.0 / kt
            if spring_slides:
                sx, sy, sz = ftx * compliance, fty * compliance, ftz * compliance
            else:
                sx = (ftx + ct * vtx) * compliance
                sy = (fty + ct * vty) * compliance
                sz = (ftz + ct * vtz) * compliance
    if update:
        hist[h, 0] = sx
        hist[h, 1] = sy
        hist[h, 2] = sz
    return (-fn * nx + ftx, -fn * ny + fty, -fn * nz + ftz), (ftx, fty, ftz), fn


@njit(cache=True, inline="always")
def hertz_mindlin_contact(n, overlap, v, hist, h, coefficients, dt, update):
    """The Hertz–Mindlin law (``particles.laws``): the linear law's kernel with the
    stiffnesses K √δ and dampings C δ^{1/4} of the current overlap, from
    ``coefficients`` (K_n, K_t, C_n, C_t, μ).

    A sliding contact's spring is set to carry the whole Coulomb force.  Set to carry
    it with the dashpot's force (the linear law's slider), the spring would be stored
    pointing backwards whenever the dashpot alone exceeds the limit, as it does as a
    contact begins (both forces grow as δ^{1/4} there); the spring then stiffens as
    √δ, faster than the dashpot, and turns the friction against the slip."""
    kn, kt, cn, ct, mu = coefficients
    root = math.sqrt(overlap)
    quarter = math.sqrt(root)
    return linear_contact(n, overlap, v, hist, h, (kn * root, kt * root, cn * quarter, ct * quarter, mu), dt,
                          update, True)


def contact_force(kind, law, coefficients, n, overlap, v, hist, h, dt, update):
    """The force of one contact under the law with registry code ``law``
    (``particles.laws``), in a table of ``kind`` (``bundles.LinearOnly``,
    ``HertzMindlinOnly`` or ``PerPairLaws``).  Compiled code is chosen by the kind's
    type: a table of one law compiles that law's kernel alone, with no branch; a table
    of several branches on each contact's code.  (Python stand-in of the overload.)"""
    if law == HERTZ_MINDLIN:
        return hertz_mindlin_contact(n, overlap, v, hist, h, coefficients, dt, update)
    return linear_contact(n, overlap, v, hist, h, coefficients, dt, update)


@overload(contact_force, inline="always")
def _contact_force_of_kind(kind, law, coefficients, n, overlap, v, hist, h, dt, update):
    table = getattr(kind, "instance_class", None)
    if table is LinearOnly:
        def one_law(kind, law, coefficients, n, overlap, v, hist, h, dt, update):
            return linear_contact(n, overlap, v, hist, h, coefficients, dt, update)
    elif table is HertzMindlinOnly:
        def one_law(kind, law, coefficients, n, overlap, v, hist, h, dt, update):
            return hertz_mindlin_contact(n, overlap, v, hist, h, coefficients, dt, update)
    else:
        def one_law(kind, law, coefficients, n, overlap, v, hist, h, dt, update):
            if law == HERTZ_MINDLIN:
                return hertz_mindlin_contact(n, overlap, v, hist, h, coefficients, dt, update)
            return linear_contact(n, overlap, v, hist, h, coefficients, dt, update)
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


@njit(cache=True)
def _to_fixed(x, inv_quantum):
    return np.int64(math.floor(x * inv_quantum + 0.5))


@njit(cache=True, inline="always")
def _fixed3(x, inv_quantum):
    """A 3-vector in units of the quantum."""
    return _to_fixed(x[0], inv_quantum), _to_fixed(x[1], inv_quantum), _to_fixed(x[2], inv_quantum)


@njit(cache=True, inline="always")
def _add_row(acc, i, q, sign):
    acc[i, 0] += sign * q[0]
    acc[i, 1] += sign * q[1]
    acc[i, 2] += sign * q[2]


@njit(cache=True)
def add_fixed(acc, i, x, inv_quantum):
    """+x (a 3-vector) on row i of a fixed-point sum."""
    _add_row(acc, i, _fixed3(x, inv_quantum), 1)


@njit(cache=True)
def _add_opposite(acc, a, b, x, inv_quantum):
    """+x on a and −x on b, quantised once, so the pair's sum is exactly zero."""
    q = _fixed3(x, inv_quantum)
    _add_row(acc, a, q, 1)
    _add_row(acc, b, q, -1)


@njit(cache=True, inline="always")
def _add_torques(acc, a, b, n, ft, la, lb, inv_quantum):
    """ℓ_a n × F_t on a and ℓ_b n × F_t on b; equal levers (a pair of like spheres) are
    one torque, quantised once."""
    qa = _fixed3(tangential_torque(n, ft, la), inv_quantum)
    _add_row(acc, a, qa, 1)
    _add_row(acc, b, qa if lb == la else _fixed3(tangential_torque(n, ft, lb), inv_quantum), 1)


@njit(cache=True)
def row3(a, i):
    """Row i of an (N, 3) array as a tuple (no view is made)."""
    return a[i, 0], a[i, 1], a[i, 2]


@njit(cache=True)
def contact_velocity(n, la, lb, va, vb, wa, wb):
    """v_rel = v_a − v_b + (ℓ_a ω_a + ℓ_b ω_b) × n, the velocity of A's contact point
    relative to B's (ℓ_b = 0 and ω_b = 0 for a wall, whose own velocity is in v_b)."""
    nx, ny, nz = n
    wx = la * wa[0] + lb * wb[0]
    wy = la * wa[1] + lb * wb[1]
    wz = la * wa[2] + lb * wb[2]
    return (va[0] - vb[0] + (wy * nz - wz * ny), va[1] - vb[1] + (wz * nx - wx * nz),
            va[2] - vb[2] + (wx * ny - wy * nx))


@njit(cache=True)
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


#: the list entries a call of :func:`pair_forces` evaluates: all of them; those among
#: owned particles (a parallel step, while the ghosts are on their way); those with a
#: ghost (``PairList.ghost_entries``, once the ghosts have arrived)
ALL_PAIRS, OWNED_PAIRS, GHOST_PAIRS = 0, 1, 2
#: ``PairList.marks`` of an entry: its spheres overlap (1), they do not (0), or the entry
#: is not among the call's (2)
MARK_CONTACT, MARK_NOT_CALLED = np.uint8(1), np.uint8(2)


@njit(cache=True, inline="always")
def _overlaps(position, pairs, k):
    i = pairs.row[k]
    j = pairs.neighbour[k]
    dx = position[j, 0] - position[i, 0]
    dy = position[j, 1] - position[i, 1]
    dz = position[j, 2] - position[i, 2]
    r = pairs.reach[k]
    return dx * dx + dy * dy + dz * dz < r * r


@njit(cache=True)
def mark_contacts(position, pairs):
    """``pairs.marks`` of every entry: overlapping or not.

    One flat pass over the whole list that only stores, without a branch: rows hold
    about five entries, too few for a loop over a row's entries to run well (its exit
    is mispredicted at every row), and a contact among ~25 entries is a mispredicted
    branch of its own."""
    marks = pairs.marks
    for k in range(marks.shape[0]):
        marks[k] = np.uint8(_overlaps(position, pairs, k))


@njit(cache=True)
def listed_contacts(marks, out):
    """The entries marked ``MARK_CONTACT``, in list order, into ``out``; returns how many."""
    count = 0
    for k in range(marks.shape[0]):
        out[count] = k
        count += marks[k] & MARK_CONTACT
    return count


@njit(cache=True)
def end_parted_contacts(marks, touching):
    """The call's entries not in contact stop touching (their springs are relaxed when
    they touch again); the others keep their flag."""
    for k in range(marks.shape[0]):
        m = marks[k]
        touching[k] &= (m | (m >> 1)) & MARK_CONTACT


@njit(cache=True)
def listed_ghost_contacts(position, pairs, update):
    """The ghost entries in contact into ``pairs.contacts`` (how many); with ``update``
    the others stop touching.  (They are few, at the sub-domain's faces.)"""
    count = 0
    for q in range(pairs.ghost_entries.shape[0]):
        k = pairs.ghost_entries[q]
        inside = _overlaps(position, pairs, k)
        pairs.contacts[count] = k
        count += inside
        if update:
            pairs.touching[k] &= np.uint8(inside)
    return count


@njit(cache=True)
def find_contacts(position, pairs, part, update):
    """The entries of ``part`` in contact, listed in ``pairs.contacts``; returns how many.
    With ``update`` the entries of ``part`` that have parted stop touching: at once for
    ghost entries, by :func:`end_parted_contacts` after the evaluation for the others
    (whose flags the evaluation still reads)."""
    if part == GHOST_PAIRS:
        return listed_ghost_contacts(position, pairs, update)
    mark_contacts(position, pairs)
    if part == OWNED_PAIRS:
        for k in pairs.ghost_entries:
            pairs.marks[k] = MARK_NOT_CALLED
    return listed_contacts(pairs.marks, pairs.contacts)


@njit(cache=True)
def pair_forces(bodies, sums, pairs, table, dt, part, report=None):
    """Add the particle–particle contacts of the list entries of ``part`` (``ALL_PAIRS``
    ...; a parallel step evaluates the pairs among owned particles while the ghosts are
    on their way, then those with ghosts: the fixed-point sums make the split invisible
    in the result) to the sums.

    ``pairs.history[k]``: ξ of entry k, in the lower-id particle's frame, valid while
    ``pairs.touching[k]`` is 1 (a flag, so that the many entries not in contact cost one
    byte of memory traffic, not 24).  ``pairs.reach[k]``: r_i + r_j, kept with the list
    so that the many entries not in contact need not look up the radius of j.
    The entries in contact are found first (:func:`find_contacts`), then evaluated
    one after another.
    Returns (number of contacts, number of forces beyond ``sums.force_limit``).

    With a ``report`` (a ``Report`` bundle) the springs and sums are left as they are
    and each entry's force on its lower-id particle and its overlap are written to it,
    as the last force evaluation applied them.  Without one (None) numba compiles the
    step's own version, in which the report's branches do not exist."""
    position, velocity, omega = bodies.position, bodies.velocity, bodies.angular_velocity
    radius, inertia, species, ids = bodies.radius, bodies.inertia, bodies.species, bodies.ids
    neighbour, row, reach, history, touching = pairs.neighbour, pairs.row, pairs.reach, pairs.history, pairs.touching
    force, torque = sums.force, sums.torque
    kind, law, kn, kt, cn, ct, mu, mu_roll = table
    update = report is None
    if report is not None:
        report.overlap[:] = 0.0
        report.force[:] = 0.0
    n_contacts = find_contacts(position, pairs, part, update)
    n_bad = 0
    for c in range(n_contacts):
        k = pairs.contacts[c]
        i = row[k]
        j = neighbour[k]
        dx = position[j, 0] - position[i, 0]
        dy = position[j, 1] - position[i, 1]
        dz = position[j, 2] - position[i, 2]
        rsum = reach[k]
        d2 = dx * dx + dy * dy + dz * dz
        # canonical orientation: A has the lower global id
        if ids[i] < ids[j]:
            a, b = i, j
        else:
            a, b = j, i
            dx, dy, dz = -dx, -dy, -dz
        if not touching[k]:                # a contact just begun: a relaxed spring
            relax_spring(history, k)
            if update:
                touching[k] = 1
        dist = math.sqrt(d2)
        inv = 1.0 / dist
        n = (dx * inv, dy * inv, dz * inv)
        overlap = rsum - dist
        la = radius[a] - 0.5 * overlap
        lb = radius[b] - 0.5 * overlap
        v = contact_velocity(n, la, lb, row3(velocity, a), row3(velocity, b), row3(omega, a), row3(omega, b))
        sa, sb = species[a], species[b]
        coefficients = (kn[sa, sb], kt[sa, sb], cn[sa, sb], ct[sa, sb], mu[sa, sb])
        f, ft, fn = contact_force(kind, law[sa, sb], coefficients, n, overlap, v, history, k, dt, update)
        if report is not None:             # (a branch numba removes from the step's version)
            record_contact(report, k, overlap, f)
            continue
        if fn > sums.force_limit:
            n_bad += 1
            continue
        _add_opposite(force, a, b, f, sums.inv_force_quantum)
        _add_torques(torque, a, b, n, ft, la, lb, sums.inv_torque_quantum)
        roll = mu_roll[sa, sb]
        if roll > 0.0 and fn > 0.0:
            ra, rb, ia, ib = radius[a], radius[b], inertia[a], inertia[b]
            w_rel = (omega[a, 0] - omega[b, 0], omega[a, 1] - omega[b, 1], omega[a, 2] - omega[b, 2])
            m = rolling_torque(n, w_rel, fn, roll, ra * rb / (ra + rb), ia * ib / (ia + ib), dt)
            _add_opposite(torque, a, b, m, sums.inv_torque_quantum)
    if update and part != GHOST_PAIRS:
        end_parted_contacts(pairs.marks, touching)
    return n_contacts, n_bad
