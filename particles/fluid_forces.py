"""Fluid forces and torques on spheres from the fluid velocity and vorticity at them.

At each particle (radius r, diameter d = 2r, volume V = 4/3 π r³) the fluid velocity
u_f and vorticity ω_f have been interpolated (SPEC §3).  With

    relative velocity   u_r = u_f − v_p
    relative rotation   Ω   = ½ ω_f − ω_p
    particle Reynolds number      Re_p = ρ_f d |u_r| / μ
    rotational Reynolds number    Re_R = ρ_f d² |Ω| / μ

the fluid acts on the particle with (equations (1)–(2) of SPEC §2)

    drag              F_D  = (π/8) ρ_f d² C_D |u_r| u_r = 3π μ d f(Re_p) u_r,
                             f = C_D Re_p / 24 (f = 1 is Stokes drag)
    rotational lift   F_LR = (π/8) ρ_f d² C_LR |u_r| (Ω × u_r) / |Ω|
                           = (π/8) ρ_f d³ g(Re_p, Re_R) (Ω × u_r),
                             g = C_LR / (Re_R/Re_p) (g = 1 is Rubinow–Keller)
    damping torque    T_L  = (ρ_f/2) r⁵ C_R |Ω| Ω = 8π μ r³ h(Re_R) Ω,
                             h = C_R Re_R / (64π) (h = 1 is the Stokes rotlet)
    buoyancy          F_B  = −ρ_f V g       (g the gravity vector; the DEM adds m g)

Each law is chosen by name from :data:`DRAG_LAWS`, :data:`LIFT_LAWS`,
:data:`TORQUE_LAWS`; an unknown name raises a ValueError listing the valid ones.
The laws are written as the dimensionless factors f, g, h so that every one is regular
at zero relative motion.

Numba specialisation and caching
--------------------------------
Closures returned by a factory are recompiled in every process: numba writes their
cache files but never hits them (checked with numba 0.68; it also fills ``__pycache__``
with a new file per process).  So the physics lives in one cached kernel,
:func:`fluid_force_kernel`, that takes integer law codes and marks them
``numba.literally``: numba compiles (and caches on disk) one specialisation per law
combination, with the law branches pruned at compile time — no branching on
configuration remains in the particle loop.  :func:`make_fluid_force_kernel` returns a
thin, uncached ``@njit`` closure with the codes baked in; compiling that wrapper costs
a fraction of a second per process and the kernel itself comes from the cache.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache, cached_property

import numpy as np
from numba import literally, njit

from . import vector_math

__all__ = [
    "DRAG_LAWS", "LIFT_LAWS", "TORQUE_LAWS",
    "stokes_drag_factor", "schiller_naumann_drag_factor", "schiller_naumann_drag_coefficient",
    "rubinow_keller_lift_factor", "oesterle_bui_dinh_lift_factor",
    "oesterle_bui_dinh_lift_coefficient",
    "stokes_torque_factor", "dennis_singh_ingham_torque_factor",
    "dennis_singh_ingham_torque_coefficient",
    "fluid_force_on", "fluid_force_kernel", "make_fluid_force_kernel", "law_codes", "FluidForceModel",
]


# --------------------------------------------------------------------------- drag laws

@njit(cache=True, inline="always")
def stokes_drag_factor(reynolds):
    """Stokes drag, f = 1, i.e. C_D = 24/Re_p and F_D = 3π μ d u_r.

    Source: G. G. Stokes (1851), Trans. Camb. Phil. Soc. 9, 8.
    Validity: creeping flow, Re_p ≪ 1 (about 10 % low at Re_p = 1).
    """
    return 1.0


@njit(cache=True)
def schiller_naumann_drag_coefficient(reynolds):
    """C_D = 24/Re_p (1 + 0.15 Re_p^0.687) for Re_p ≤ 1000, 0.44 above (Newton regime).

    Source: L. Schiller and A. Naumann (1933), Z. Ver. Dtsch. Ing. 77, 318; the 0.44
    plateau as in Clift, Grace & Weber, *Bubbles, Drops and Particles* (1978).
    Validity: rigid sphere, steady, Re_p < 2×10⁵ (below the drag crisis); within
    about 5 % of the standard drag curve for Re_p < 1000.  At Re_p = 1000 the two
    branches differ by 0.39 % (0.4383 vs 0.44).
    """
    if reynolds <= 1000.0:
        return 24.0 / reynolds * (1.0 + 0.15 * vector_math.power(reynolds, 0.687))
    return 0.44


@njit(cache=True, inline="always")
def schiller_naumann_drag_factor(reynolds):
    """f = C_D Re_p / 24 of Schiller–Naumann (see :func:`schiller_naumann_drag_coefficient`).
    (Both branches computed and one selected, as every law's factor here: the
    coupling's update evaluates the laws for many particles in one vectorised loop.)"""
    low = 1.0 + 0.15 * vector_math.power(reynolds, 0.687)
    return low if reynolds <= 1000.0 else 0.44 * reynolds / 24.0


# --------------------------------------------------------------------------- lift laws

@njit(cache=True, inline="always")
def rubinow_keller_lift_factor(reynolds, rotational_reynolds):
    """Rubinow–Keller rotational lift, g = 1: F_LR = π r³ ρ_f (Ω × u_r), C_LR = Re_R/Re_p.

    Source: S. I. Rubinow and J. B. Keller (1961), J. Fluid Mech. 11, 447.
    Validity: Re_p ≪ 1 (first order in Re_p).
    """
    return 1.0


@njit(cache=True, inline="always")
def oesterle_bui_dinh_lift_coefficient(reynolds, rotational_reynolds):
    """C_LR = 0.45 + (Re_R/Re_p − 0.45) exp(−0.05684 Re_R^0.4 Re_p^0.3).

    Source: B. Oesterlé and T. Bui Dinh (1998), Exp. Fluids 25, 16.
    Validity: fitted for 10 < Re_p < 140 and spin parameter d|Ω|/(2|u_r|) of about
    1 to 6; it tends to Rubinow–Keller (C_LR → Re_R/Re_p) as Re_p, Re_R → 0.
    Needs Re_p > 0.
    """
    spin_ratio = rotational_reynolds / reynolds
    # Re_R^0.4 Re_p^0.3 as one exponential of the logarithms
    return 0.45 + (spin_ratio - 0.45) * vector_math.exp(
        -0.05684 * vector_math.exp(0.4 * vector_math.log(rotational_reynolds) + 0.3 * vector_math.log(reynolds)))


@njit(cache=True, inline="always")
def oesterle_bui_dinh_lift_factor(reynolds, rotational_reynolds):
    """g = C_LR / (Re_R/Re_p) of Oesterlé & Bui Dinh; needs Re_p > 0 and Re_R > 0."""
    spin_ratio = rotational_reynolds / reynolds
    return oesterle_bui_dinh_lift_coefficient(reynolds, rotational_reynolds) / spin_ratio


# ------------------------------------------------------------------------- torque laws

@njit(cache=True, inline="always")
def stokes_torque_factor(rotational_reynolds):
    """Stokes (rotlet) torque, h = 1: T_L = 8π μ r³ Ω, i.e. C_R = 64π/Re_R.

    Source: the creeping-flow rotating sphere (e.g. J. Happel and H. Brenner, *Low
    Reynolds Number Hydrodynamics*, 1965).
    Validity: Re_R ≪ 1; used up to Re_R = 32 by Dennis, Singh & Ingham (1980).
    """
    return 1.0


@njit(cache=True)
def dennis_singh_ingham_torque_coefficient(rotational_reynolds):
    """C_R = 64π/Re_R for Re_R ≤ 32, 12.9/Re_R^½ + 128.4/Re_R for Re_R > 32.

    Source: S. C. R. Dennis, S. N. Singh and D. B. Ingham (1980), J. Fluid Mech. 101,
    257 (numerical solutions for a sphere rotating in a fluid at rest), in the form
    used by M. Sommerfeld (e.g. Crowe, Schwarzkopf, Sommerfeld & Tsuji, *Multiphase
    Flows with Droplets and Particles*, 2nd ed., 2012).
    Validity: 32 < Re_R < 1000 for the correlation; extrapolated beyond 1000.  At
    Re_R = 32 the branches differ by 0.16 %.
    """
    if rotational_reynolds <= 32.0:
        return 64.0 * math.pi / rotational_reynolds
    return 12.9 / math.sqrt(rotational_reynolds) + 128.4 / rotational_reynolds


@njit(cache=True, inline="always")
def dennis_singh_ingham_torque_factor(rotational_reynolds):
    """h = C_R Re_R / (64π) of Dennis, Singh & Ingham (see the coefficient)."""
    high = (12.9 * math.sqrt(rotational_reynolds) + 128.4) / (64.0 * math.pi)
    return 1.0 if rotational_reynolds <= 32.0 else high


# ------------------------------------------------------------------------- registries

#: name -> (integer code used by the kernel, dimensionless factor function)
DRAG_LAWS = {
    "stokes": (0, stokes_drag_factor),
    "schiller-naumann": (1, schiller_naumann_drag_factor),
}
LIFT_LAWS = {
    "none": (0, None),
    "rubinow-keller": (1, rubinow_keller_lift_factor),
    "oesterle-bui-dinh": (2, oesterle_bui_dinh_lift_factor),
}
TORQUE_LAWS = {
    "none": (0, None),
    "stokes": (1, stokes_torque_factor),
    "dennis-singh-ingham": (2, dennis_singh_ingham_torque_factor),
}
_REGISTRIES = {"drag": DRAG_LAWS, "lift": LIFT_LAWS, "torque": TORQUE_LAWS}


def _law_code(kind: str, name: str) -> int:
    laws = _REGISTRIES[kind]
    if name not in laws:
        valid = ", ".join(repr(n) for n in laws)
        raise ValueError(f"unknown {kind} law {name!r}; valid: {valid}")
    return laws[name][0]


def law_codes(drag: str, lift: str, torque: str) -> tuple[int, int, int]:
    """The kernel's integer codes for the named laws (ValueError on unknown names)."""
    return _law_code("drag", drag), _law_code("lift", lift), _law_code("torque", torque)


# ----------------------------------------------------------------------------- kernel

@njit(cache=True, inline="always")
def fluid_force_on(drag_law, lift_law, torque_law, buoyancy, fluid_velocity, fluid_vorticity, velocity,
                   angular_velocity, r, fluid_density, fluid_viscosity, gravity):
    """(F_D + F_LR + F_B, T_L) on one sphere of radius ``r``, as two 3-tuples, from the
    fluid's and the sphere's velocity and spin and the gravity (3-tuples: numba's
    inliner would reference-count arrays); the laws by their codes.

    The one place the laws are evaluated: :func:`fluid_force_kernel` and the coupling's
    fused update (``coupling.fluid_coupling``) both inline it, so their forces agree to
    the bit.  T_L is zero without a torque law.
    """
    rho = fluid_density
    mu = fluid_viscosity
    d = 2.0 * r
    # u_r = u_f − v_p
    urx = fluid_velocity[0] - velocity[0]
    ury = fluid_velocity[1] - velocity[1]
    urz = fluid_velocity[2] - velocity[2]
    # Ω = ½ ω_f − ω_p
    ox = 0.5 * fluid_vorticity[0] - angular_velocity[0]
    oy = 0.5 * fluid_vorticity[1] - angular_velocity[1]
    oz = 0.5 * fluid_vorticity[2] - angular_velocity[2]
    speed = math.sqrt(urx * urx + ury * ury + urz * urz)
    spin = math.sqrt(ox * ox + oy * oy + oz * oz)
    reynolds = rho * d * speed / mu
    rotational_reynolds = rho * d * d * spin / mu

    # drag  F_D = 3π μ d f(Re_p) u_r
    if drag_law == 0:
        f = stokes_drag_factor(reynolds)
    else:
        f = schiller_naumann_drag_factor(reynolds)
    drag = 3.0 * math.pi * mu * d * f
    fx = drag * urx
    fy = drag * ury
    fz = drag * urz

    # lift  F_LR = (π/8) ρ_f d³ g (Ω × u_r); none without relative motion or spin (the
    # law then evaluated at Re = 1 and selected away: no branch, no division by zero)
    if lift_law != 0:
        moving = (speed > 0.0) & (spin > 0.0)
        if lift_law == 1:
            g = rubinow_keller_lift_factor(reynolds, rotational_reynolds)
        else:
            g = oesterle_bui_dinh_lift_factor(reynolds if moving else 1.0, rotational_reynolds if moving else 1.0)
        lift = 0.125 * math.pi * rho * d * d * d * g if moving else 0.0
        fx += lift * (oy * urz - oz * ury)
        fy += lift * (oz * urx - ox * urz)
        fz += lift * (ox * ury - oy * urx)

    # buoyancy  F_B = −ρ_f V g
    if buoyancy != 0:
        displaced_mass = rho * (4.0 / 3.0) * math.pi * r * r * r
        fx -= displaced_mass * gravity[0]
        fy -= displaced_mass * gravity[1]
        fz -= displaced_mass * gravity[2]

    # damping torque  T_L = 8π μ r³ h(Re_R) Ω
    tx = ty = tz = 0.0
    if torque_law != 0:
        if torque_law == 1:
            h = stokes_torque_factor(rotational_reynolds)
        else:
            h = dennis_singh_ingham_torque_factor(rotational_reynolds)
        damping = 8.0 * math.pi * mu * r * r * r * h
        tx = damping * ox
        ty = damping * oy
        tz = damping * oz
    return (fx, fy, fz), (tx, ty, tz)


#: particles whose laws are evaluated together (:func:`laws_on_lanes`)
LAW_LANES = 64
#: the fields of the lanes, each a run of LAW_LANES values of one flat array: in, the
#: fluid's velocity and vorticity at the particle, its velocity, spin and radius; out,
#: the force and the torque of the laws
LANE_FLUID_VELOCITY, LANE_FLUID_VORTICITY, LANE_VELOCITY, LANE_SPIN, LANE_RADIUS, LANE_FORCE, LANE_TORQUE = \
    0, 3, 6, 9, 12, 13, 16
LANE_FIELDS = 19


@njit(cache=True, inline="always")
def _lane3(lanes, field, q):
    k = field * LAW_LANES + q
    return lanes[k], lanes[k + LAW_LANES], lanes[k + 2 * LAW_LANES]


@njit(cache=True, inline="always")
def laws_on_lanes(drag_law, lift_law, torque_law, buoyancy, lanes, count, fluid_density, fluid_viscosity, g):
    """:func:`fluid_force_on` for the first ``count`` lanes of ``lanes`` (fields as
    ``LANE_*``), in one loop that LLVM vectorises: the laws are selects and the
    arithmetic of ``particles.vector_math``, no call and no branch.  (A caller compiled
    with ``error_model="numpy"``: a division checked for zero would keep it scalar.)"""
    for q in range(count):
        force, torque = fluid_force_on(drag_law, lift_law, torque_law, buoyancy,
                                       _lane3(lanes, LANE_FLUID_VELOCITY, q), _lane3(lanes, LANE_FLUID_VORTICITY, q),
                                       _lane3(lanes, LANE_VELOCITY, q), _lane3(lanes, LANE_SPIN, q),
                                       lanes[LANE_RADIUS * LAW_LANES + q], fluid_density, fluid_viscosity, g)
        # (stored one by one: a tuple indexed in a loop keeps the loop scalar)
        lanes[LANE_FORCE * LAW_LANES + q] = force[0]
        lanes[(LANE_FORCE + 1) * LAW_LANES + q] = force[1]
        lanes[(LANE_FORCE + 2) * LAW_LANES + q] = force[2]
        lanes[LANE_TORQUE * LAW_LANES + q] = torque[0]
        lanes[(LANE_TORQUE + 1) * LAW_LANES + q] = torque[1]
        lanes[(LANE_TORQUE + 2) * LAW_LANES + q] = torque[2]


@njit(cache=True, inline="always")
def add_lane_forces(lanes, rows, count, with_torque, force_out, torque_out):
    """The laws' force (and with ``with_torque`` their torque) of the first ``count``
    lanes added to the rows ``rows[q]`` of ``force_out`` (``torque_out``)."""
    for q in range(count):
        p = rows[q]
        for d in range(3):
            force_out[p, d] += lanes[(LANE_FORCE + d) * LAW_LANES + q]
        if with_torque:
            for d in range(3):
                torque_out[p, d] += lanes[(LANE_TORQUE + d) * LAW_LANES + q]


@njit(cache=True, error_model="numpy")
def fluid_force_kernel(drag_law, lift_law, torque_law, buoyancy,
                       fluid_velocity, fluid_vorticity, velocity, angular_velocity,
                       radius, mass, fluid_density, fluid_viscosity, gravity,
                       force_out, torque_out):
    """Add F_D + F_LR + F_B to ``force_out`` and T_L to ``torque_out`` (all (N, 3)),
    ``LAW_LANES`` particles at a time (:func:`laws_on_lanes`).

    ``drag_law``, ``lift_law``, ``torque_law`` are the codes of :func:`law_codes`,
    ``buoyancy`` 0 or 1; each distinct combination is compiled (and cached) once with
    its branches removed.  ``mass`` is not read by the present laws; it is part of the
    signature so that laws that need it (added mass, response-time limiters) can be
    added without changing callers.
    """
    literally(drag_law)
    literally(lift_law)
    literally(torque_law)
    literally(buoyancy)
    g = (gravity[0], gravity[1], gravity[2])
    lanes = np.zeros(LANE_FIELDS * LAW_LANES)
    rows = np.empty(LAW_LANES, np.int64)
    n = radius.shape[0]
    for start in range(0, n, LAW_LANES):
        count = min(LAW_LANES, n - start)
        for q in range(count):
            p = start + q
            rows[q] = p
            for d in range(3):
                lanes[(LANE_FLUID_VELOCITY + d) * LAW_LANES + q] = fluid_velocity[p, d]
                lanes[(LANE_FLUID_VORTICITY + d) * LAW_LANES + q] = fluid_vorticity[p, d]
                lanes[(LANE_VELOCITY + d) * LAW_LANES + q] = velocity[p, d]
                lanes[(LANE_SPIN + d) * LAW_LANES + q] = angular_velocity[p, d]
            lanes[LANE_RADIUS * LAW_LANES + q] = radius[p]
        laws_on_lanes(drag_law, lift_law, torque_law, buoyancy, lanes, count, fluid_density, fluid_viscosity, g)
        add_lane_forces(lanes, rows, count, torque_law != 0, force_out, torque_out)


def make_fluid_force_kernel(drag: str = "schiller-naumann", lift: str = "oesterle-bui-dinh",
                            torque: str = "dennis-singh-ingham", buoyancy: bool = True):
    """An ``@njit`` function for the named laws, with signature

        kernel(fluid_velocity (N,3), fluid_vorticity (N,3), velocity (N,3),
               angular_velocity (N,3), radius (N,), mass (N,), fluid_density,
               fluid_viscosity, gravity (3,), force_out (N,3), torque_out (N,3))

    It ADDS the fluid force F_D + F_LR + F_B to ``force_out`` and the damping torque
    T_L to ``torque_out``; the DEM adds the weight m g itself.  All arrays float64,
    C-contiguous.  The wrapper is compiled once per process and law combination (it
    is not cacheable on disk, see the module docstring); the kernel it calls is cached.
    """
    drag_law, lift_law, torque_law = law_codes(drag, lift, torque)
    return _kernel_for_codes(drag_law, lift_law, torque_law, 1 if buoyancy else 0)


@cache
def _kernel_for_codes(drag_law: int, lift_law: int, torque_law: int, with_buoyancy: int):
    @njit
    def kernel(fluid_velocity, fluid_vorticity, velocity, angular_velocity, radius, mass,
               fluid_density, fluid_viscosity, gravity, force_out, torque_out):
        fluid_force_kernel(drag_law, lift_law, torque_law, with_buoyancy,
                           fluid_velocity, fluid_vorticity, velocity, angular_velocity,
                           radius, mass, fluid_density, fluid_viscosity, gravity,
                           force_out, torque_out)

    return kernel


@dataclass(frozen=True)
class FluidForceModel:
    """The fluid-force laws of a run, by name, and the fluid they act in.

    ``FluidForceModel(AIR, drag="schiller-naumann", lift="oesterle-bui-dinh",
    torque="dennis-singh-ingham")``; names are checked on construction.
    """

    fluid: object
    drag: str = "schiller-naumann"
    lift: str = "oesterle-bui-dinh"
    torque: str = "dennis-singh-ingham"
    buoyancy: bool = True

    def __post_init__(self):
        law_codes(self.drag, self.lift, self.torque)
        for attr in ("density", "viscosity"):
            if not hasattr(self.fluid, attr):
                raise ValueError(f"fluid = {self.fluid!r} is invalid; allowed: a fluid.Fluid "
                                 f"(with density and viscosity)")
        if not isinstance(self.buoyancy, bool):
            raise ValueError(f"buoyancy = {self.buoyancy!r} is invalid; allowed: True or False")

    @cached_property
    def kernel(self):
        """The compiled kernel of :func:`make_fluid_force_kernel` for these laws."""
        return make_fluid_force_kernel(self.drag, self.lift, self.torque, self.buoyancy)

    def add_to(self, fluid_velocity, fluid_vorticity, velocity, angular_velocity, radius, mass,
               gravity, force_out, torque_out) -> None:
        """Add the fluid force and torque to ``force_out`` / ``torque_out`` in place."""
        self.kernel(fluid_velocity, fluid_vorticity, velocity, angular_velocity, radius, mass,
                    float(self.fluid.density), float(self.fluid.viscosity),
                    np.ascontiguousarray(gravity, dtype=np.float64), force_out, torque_out)
