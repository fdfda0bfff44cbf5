"""Cundall–Strack contact law and the particle–particle force kernel.

The law (:func:`linear_contact`), for a contact of body A with body B along the unit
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

#: a force above this many times k_n·d_max (half a diameter of overlap) is a blow-up
FORCE_LIMIT_OVERLAPS = 0.5
#: headroom: contacts that may sum on one particle before an int64 could overflow
MAX_CONTACTS_PER_PARTICLE = 64


def fixed_point_quanta(max_stiffness: float, max_radius: float) -> tuple[float, float, float]:
    """(force quantum [N], torque quantum [N m], per-contact force limit [N])."""
    force_limit = max_stiffness * FORCE_LIMIT_OVERLAPS * 2.0 * max_radius
    quantum = force_limit * MAX_CONTACTS_PER_PARTICLE / 2.0**62
    return quantum, quantum * max_radius, force_limit


@njit(cache=True)
def linear_contact(nx, ny, nz, overlap, vx, vy, vz, hist, h, kn, kt, cn, ct, mu, dt, update):
    """Force on A and the tangential force F_t of one contact; updates ``hist[h]``
    when ``update`` (else reports the force of the last update at the same state).

    n (nx, ny, nz): unit normal from A to B; v (vx, vy, vz): velocity of A's contact
    point relative to B's; ``hist[h]``: tangential displacement ξ of A relative to B.
    """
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
            # the spring length the slider allows
            sx = -(ftx + ct * vtx) / kt
            sy = -(fty + ct * vty) / kt
            sz = -(ftz + ct * vtz) / kt
    if update:
        hist[h, 0] = sx
        hist[h, 1] = sy
        hist[h, 2] = sz
    return (-fn * nx + ftx, -fn * ny + fty, -fn * nz + ftz, ftx, fty, ftz, fn)


@njit(cache=True)
def rolling_torque(nx, ny, nz, wx, wy, wz, fn, mu_roll, r_eff, i_eff, dt):
    """Rolling resistance on A: the torque (mx, my, mz) of the constant directional
    torque model (type A of Ai et al., Powder Technol. 206, 2011), −μ_r R* F_n ω_r/|ω_r|.

    ω_r is the relative rolling velocity, ω_A − ω_B without its component along the
    normal n (twisting is left free); R* = r_A r_B/(r_A + r_B) (r_A for a wall).  The
    torque is limited to I* |ω_r|/Δt (I* the effective moment of inertia) so that in one
    step it can at most stop the relative rolling, never reverse it: without the limit
    the constant torque rocks a resting contact to and fro.
    """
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


@njit(cache=True)
def _add_opposite(acc, a, b, x, y, z, inv_quantum):
    """+(x, y, z) on a and −(x, y, z) on b, quantised once, so the pair's sum is exactly zero."""
    qx = _to_fixed(x, inv_quantum)
    qy = _to_fixed(y, inv_quantum)
    qz = _to_fixed(z, inv_quantum)
    acc[a, 0] += qx
    acc[a, 1] += qy
    acc[a, 2] += qz
    acc[b, 0] -= qx
    acc[b, 1] -= qy
    acc[b, 2] -= qz


@njit(cache=True)
def pair_forces(position, velocity, angular_velocity, radius, inertia, species, ids,
                row_start, neighbour, reach, history, touching, kn, kt, cn, ct, mu, mu_roll, dt,
                force_acc, torque_acc, inv_force_quantum, inv_torque_quantum, force_limit,
                report, report_force, report_overlap):
    """Add every particle–particle contact of the half neighbour list to the sums
    (:func:`pair_forces_in_ranges` over whole rows)."""
    return pair_forces_in_ranges(position, velocity, angular_velocity, radius, inertia, species, ids,
                                 row_start[:-1], row_start[1:], neighbour, reach, history, touching, kn, kt, cn,
                                 ct, mu, mu_roll, dt, force_acc, torque_acc, inv_force_quantum,
                                 inv_torque_quantum, force_limit, report, report_force, report_overlap)


@njit(cache=True)
def pair_forces_in_ranges(position, velocity, angular_velocity, radius, inertia, species, ids,
                          first, last, neighbour, reach, history, touching, kn, kt, cn, ct, mu, mu_roll, dt,
                          force_acc, torque_acc, inv_force_quantum, inv_torque_quantum, force_limit,
                          report, report_force, report_overlap):
    """Add the particle–particle contacts of list entries first[i] <= k < last[i] of
    every row i to the sums.  (A parallel step splits each row in two, the pairs with
    ghosts last, and evaluates the first part while the ghosts are on their way; the
    fixed-point sums make the split invisible in the result.)

    ``row_start``/``neighbour``: CSR half list (row i holds the j of each candidate
    pair once).  ``history[k]``: ξ of entry k, in the lower-id particle's frame, valid
    while ``touching[k]`` is 1 (a flag, so that the many entries not in contact cost one
    byte of memory traffic, not 24).
    ``reach[k]``: r_i + r_j of entry k (:func:`particles.neighbours.pair_reach`), kept with
    the list so that the many entries not in contact need not look up the radius of j.
    Returns (number of contacts, number of forces beyond ``force_limit``).
    With ``report`` the history is left untouched and each entry's force on the
    lower-id particle and its overlap are written to ``report_force``/``report_overlap``.
    """
    n_contacts = 0
    n_bad = 0
    n = first.shape[0]
    for i in range(n):
        for k in range(first[i], last[i]):
            j = neighbour[k]
            dx = position[j, 0] - position[i, 0]
            dy = position[j, 1] - position[i, 1]
            dz = position[j, 2] - position[i, 2]
            rsum = reach[k]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 >= rsum * rsum:
                if touching[k] and not report:
                    touching[k] = 0
                if report:
                    report_overlap[k] = 0.0
                    report_force[k, 0] = 0.0
                    report_force[k, 1] = 0.0
                    report_force[k, 2] = 0.0
                continue
            # canonical orientation: A has the lower global id
            if ids[i] < ids[j]:
                a = i
                b = j
            else:
                a = j
                b = i
                dx = -dx
                dy = -dy
                dz = -dz
            ra = radius[a]
            rb = radius[b]
            if not touching[k]:
                history[k, 0] = 0.0
                history[k, 1] = 0.0
                history[k, 2] = 0.0
                if not report:
                    touching[k] = 1
            dist = math.sqrt(d2)
            inv = 1.0 / dist
            nx = dx * inv
            ny = dy * inv
            nz = dz * inv
            overlap = rsum - dist
            la = ra - 0.5 * overlap
            lb = rb - 0.5 * overlap
            # v_rel = v_a − v_b + (ℓ_a ω_a + ℓ_b ω_b) × n
            wx = la * angular_velocity[a, 0] + lb * angular_velocity[b, 0]
            wy = la * angular_velocity[a, 1] + lb * angular_velocity[b, 1]
            wz = la * angular_velocity[a, 2] + lb * angular_velocity[b, 2]
            vx = velocity[a, 0] - velocity[b, 0] + (wy * nz - wz * ny)
            vy = velocity[a, 1] - velocity[b, 1] + (wz * nx - wx * nz)
            vz = velocity[a, 2] - velocity[b, 2] + (wx * ny - wy * nx)
            sa = species[a]
            sb = species[b]
            fx, fy, fz, ftx, fty, ftz, fn = linear_contact(
                nx, ny, nz, overlap, vx, vy, vz, history, k,
                kn[sa, sb], kt[sa, sb], cn[sa, sb], ct[sa, sb], mu[sa, sb], dt, not report)
            n_contacts += 1
            if report:
                report_overlap[k] = overlap
                report_force[k, 0] = fx
                report_force[k, 1] = fy
                report_force[k, 2] = fz
                continue
            if fn > force_limit:
                n_bad += 1
                continue
            # n × F_t, the torque direction shared by both bodies
            tx = ny * ftz - nz * fty
            ty = nz * ftx - nx * ftz
            tz = nx * fty - ny * ftx
            _add_opposite(force_acc, a, b, fx, fy, fz, inv_force_quantum)
            torque_acc[a, 0] += _to_fixed(la * tx, inv_torque_quantum)
            torque_acc[a, 1] += _to_fixed(la * ty, inv_torque_quantum)
            torque_acc[a, 2] += _to_fixed(la * tz, inv_torque_quantum)
            torque_acc[b, 0] += _to_fixed(lb * tx, inv_torque_quantum)
            torque_acc[b, 1] += _to_fixed(lb * ty, inv_torque_quantum)
            torque_acc[b, 2] += _to_fixed(lb * tz, inv_torque_quantum)
            roll = mu_roll[sa, sb]
            if roll > 0.0 and fn > 0.0:
                mx, my, mz = rolling_torque(
                    nx, ny, nz, angular_velocity[a, 0] - angular_velocity[b, 0],
                    angular_velocity[a, 1] - angular_velocity[b, 1], angular_velocity[a, 2] - angular_velocity[b, 2],
                    fn, roll, ra * rb / (ra + rb), inertia[a] * inertia[b] / (inertia[a] + inertia[b]), dt)
                _add_opposite(torque_acc, a, b, mx, my, mz, inv_torque_quantum)
    return n_contacts, n_bad
