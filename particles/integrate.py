"""Explicit second-order time integration (velocity Verlet, kick–drift–kick).

Per step n → n+1, as in LAMMPS/LIGGGHTS ``nve/sphere``:

    v_{n+1/2} = v_n + Δt/2 · a_n,          x_{n+1} = x_n + Δt · v_{n+1/2}
    a_{n+1}   = a(x_{n+1}, v_{n+1/2})      (forces, dashpots with the half-step velocity)
    v_{n+1}   = v_{n+1/2} + Δt/2 · a_{n+1}

and likewise for ω with the torques and I.  Second order in Δt for conservative
forces; the closing half kick of one step and the opening half kick of the next are
fused into one pass over memory (:func:`kick_drift`), so the stored velocity is the
half-step one between steps and :func:`synchronized` gives v_n when it is read.

For the linear contact m*δ'' = −k δ − c δ' this scheme's amplification matrix has
trace 2 − (ω₀Δt)² − 2ζω₀Δt and determinant 1 − 2ζω₀Δt, stable while
ω₀Δt < 2(√(1 + ζ²) − ζ): 2 undamped, less with damping (see ``timestep``).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .bundles import FORCE, SUM_COLUMNS, TORQUE


# error_model="numpy": the divisions by the mass and the moment of inertia (both > 0)
# are IEEE's, without the test for zero that would keep the loop scalar (5 % of it)
@njit(cache=True, error_model="numpy")
def kick_drift(bodies, sums, motion, kick, n):
    """v += kick·a, ω += kick·α, x += Δt·v for the first ``n`` particles (the owned
    ones), then clear their contact sums.

    a = F/m + g with F the fixed-point contact sum plus ``motion.external_force`` (an
    (N, 3) array, or (0, 3) for none; it is held, not cleared: fluid forces are
    re-evaluated only every coupling interval).  Returns the largest squared speed after
    the kick (the drift's), +inf when a position or a spin is not finite (a NaN velocity
    makes its position NaN).  The displacement since the last list build is not
    measured here but when the bound this speed gives may pass the limit
    (:func:`bound_may_pass`, :func:`largest_displacement2`): reading the build's
    positions was a quarter of this pass.  In a bed of one mass and one moment of
    inertia (``motion.uniform_mass``, ``uniform_inertia``) the two divisions are made
    once, and neither array is read: the same quotients, 16 bytes a particle less."""
    position, velocity, angular_velocity = bodies.position, bodies.velocity, bodies.angular_velocity
    acc = sums.rows
    force_quantum, torque_quantum = sums.force_quantum, sums.torque_quantum
    external_force, external_torque = motion.external_force, motion.external_torque
    dt = motion.dt
    mass, inertia = bodies.mass, bodies.inertia
    uniform = motion.uniform_mass > 0.0 and motion.uniform_inertia > 0.0
    km_uniform = kick / motion.uniform_mass if uniform else 0.0
    ki_uniform = kick / motion.uniform_inertia if uniform else 0.0
    has_external = external_force.shape[0] >= n and n > 0
    gravity = motion.gravity
    gx, gy, gz = gravity[0], gravity[1], gravity[2]
    fastest2 = 0.0
    total = 0.0                    # not finite once a position or a spin is not
    for p in range(n):
        fx = acc[p, FORCE] * force_quantum
        fy = acc[p, FORCE + 1] * force_quantum
        fz = acc[p, FORCE + 2] * force_quantum
        tx = acc[p, TORQUE] * torque_quantum
        ty = acc[p, TORQUE + 1] * torque_quantum
        tz = acc[p, TORQUE + 2] * torque_quantum
        if has_external:
            fx += external_force[p, 0]
            fy += external_force[p, 1]
            fz += external_force[p, 2]
            tx += external_torque[p, 0]
            ty += external_torque[p, 1]
            tz += external_torque[p, 2]
        for c in range(SUM_COLUMNS):   # the row's force and torque
            acc[p, c] = 0
        km = km_uniform if uniform else kick / mass[p]      # (loop-invariant: LLVM unswitches the loop)
        vx = velocity[p, 0] + km * fx + kick * gx
        vy = velocity[p, 1] + km * fy + kick * gy
        vz = velocity[p, 2] + km * fz + kick * gz
        velocity[p, 0] = vx
        velocity[p, 1] = vy
        velocity[p, 2] = vz
        v2 = vx * vx + vy * vy + vz * vz
        fastest2 = v2 if v2 > fastest2 else fastest2
        ki = ki_uniform if uniform else kick / inertia[p]
        wx = angular_velocity[p, 0] + ki * tx
        wy = angular_velocity[p, 1] + ki * ty
        wz = angular_velocity[p, 2] + ki * tz
        angular_velocity[p, 0] = wx
        angular_velocity[p, 1] = wy
        angular_velocity[p, 2] = wz
        x = position[p, 0] + dt * vx
        y = position[p, 1] + dt * vy
        z = position[p, 2] + dt * vz
        position[p, 0] = x
        position[p, 1] = y
        position[p, 2] = z
        total += (x + y + z) + (wx + wy + wz)
    return fastest2 if total - total == 0.0 else np.inf


@njit(cache=True)
def largest_displacement2(bodies, motion, n):
    """The largest squared displacement of the first ``n`` particles from
    ``motion.reference`` (their positions at the last list build); +inf when one is not
    finite."""
    position, reference = bodies.position, motion.reference
    worst = 0.0
    for p in range(n):
        dx = position[p, 0] - reference[p, 0]
        dy = position[p, 1] - reference[p, 1]
        dz = position[p, 2] - reference[p, 2]
        d2 = dx * dx + dy * dy + dz * dz
        worst = d2 if not d2 <= worst else worst      # (NaN is taken, and stays)
        if worst != worst:
            return np.inf
    return worst


#: relative headroom of the displacement bound (:func:`bound_may_pass`) over the
#: rounding of its sum
BOUND_HEADROOM = 1e-6


@njit(cache=True)
def bound_may_pass(motion, speed, limit2):
    """Whether any particle may have moved past the rebuild limit (its square
    ``limit2``) since the last list build, after one more drift at most at ``speed``:
    the displacements must then be measured.  The bound (``motion.moved[0]``, updated)
    adds Δt × the fastest speed each step, and the rounding of x + Δt·v, at most 2⁻⁵²
    of the coordinates (``motion.extent`` bounds them at the build)."""
    moved = motion.moved[0]
    moved += motion.dt * speed * (1.0 + 1e-12) + 2.3e-16 * (motion.extent + moved)
    motion.moved[0] = moved
    reach = moved * (1.0 + BOUND_HEADROOM)
    return not reach * reach < limit2


@njit(cache=True)
def synchronized(bodies, sums, motion, half_dt):
    """(v_n, ω_n) from the stored half-step values and the current force sums."""
    velocity, angular_velocity = bodies.velocity, bodies.angular_velocity
    n = velocity.shape[0]
    has_external = motion.external_force.shape[0] == n and n > 0
    v = np.empty_like(velocity)
    w = np.empty_like(angular_velocity)
    for p in range(n):
        for c in range(3):
            f = sums.rows[p, FORCE + c] * sums.force_quantum
            t = sums.rows[p, TORQUE + c] * sums.torque_quantum
            if has_external:
                f += motion.external_force[p, c]
                t += motion.external_torque[p, c]
            v[p, c] = velocity[p, c] + half_dt * (f / bodies.mass[p] + motion.gravity[c])
            w[p, c] = angular_velocity[p, c] + half_dt * t / bodies.inertia[p]
    return v, w
