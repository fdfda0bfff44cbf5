"""Time-step checks: the integrator's stability limit and contact resolution.

Every contact kind present (each species pair, each species against a wall) is a
damped oscillator twice over:

* normal: ω₀ = √(k_n / m*), ζ_n = c_n / (2√(k_n m*));
* tangential: the contact point of two free spheres moves with the effective mass
  (2/7) m* (translation plus rotation), so ω_t = √(k_t / (2/7 m*)),
  ζ_t = c_t / (2√(k_t · 2/7 m*)).

The velocity-Verlet scheme is stable while ωΔt < 2(√(1+ζ²) − ζ) (``integrate``).  A
step at or beyond that for any mode is an error stating the largest allowed step.  A
step that leaves fewer than :data:`MIN_STEPS_PER_CONTACT` steps in a contact is a
warning with the range of restitutions the discrete scheme will actually give, found
by integrating the head-on collision with the scheme itself.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

from .laws import HERTZ_MINDLIN, hertz_collision
from .species import ContactTables, Species, clipped_collision

MIN_STEPS_PER_CONTACT = 10.0


class TimeStepError(ValueError):
    """A step the scheme cannot take; ``key`` is the case key to change."""

    def __init__(self, message: str, key: str = "time.step"):
        super().__init__(message)
        self.key = key


class ContactResolutionWarning(UserWarning):
    pass


@dataclass(frozen=True)
class ContactMode:
    label: str
    omega: float        # ω [rad/s]
    damping: float      # ζ
    stiffness: float
    effective_mass: float
    restitution: float

    @property
    def critical_step(self) -> float:
        z = self.damping
        return 2.0 * (math.sqrt(1.0 + z * z) - z) / self.omega


@dataclass(frozen=True)
class HertzMode(ContactMode):
    """A Hertz contact's normal mode, linearised at the peak overlap of a head-on impact
    at ``speed`` [m/s], which lasts ``duration`` [s]."""

    duration: float = 0.0
    speed: float = 0.0
    hertz_stiffness: float = 0.0     # K_n [N/m^{3/2}]
    hertz_damping: float = 0.0       # C_n [N s/m^{5/4}]


def _linear_modes(label: str, kn, kt, cn, ct, m, e) -> list[ContactMode]:
    mt = 2.0 / 7.0 * m
    return [ContactMode(label + " normal", math.sqrt(kn / m), cn / (2 * math.sqrt(kn * m)), kn, m, e),
            ContactMode(label + " tangential", math.sqrt(kt / mt), ct / (2 * math.sqrt(kt * mt)), kt, mt, e)]


def _hertz_modes(label: str, kn, kt, cn, ct, m, e, speed: float) -> list[ContactMode]:
    """The Hertz–Mindlin contact linearised at the peak overlap of a head-on impact at
    ``speed``, where it is stiffest: k = dF/dδ = (3/2) K_n √δ_max, k_t = K_t √δ_max."""
    collision = hertz_collision(cn / math.sqrt(m * kn))
    peak = collision.peak_overlap * (m * speed * speed / kn) ** 0.4
    s, q = math.sqrt(peak), peak**0.25
    modes = _linear_modes(label, 1.5 * kn * s, kt * s, cn * q, ct * q, m, e)
    duration = collision.duration * (m * m / (kn * kn * speed)) ** 0.2
    return [HertzMode(**vars(modes[0]), duration=duration, speed=speed, hertz_stiffness=kn, hertz_damping=cn),
            modes[1]]


def contact_modes(species: list[Species], tables: ContactTables, walls: bool = True,
                  impact_speed: float = 0.0) -> list[ContactMode]:
    """The contact kinds of the run as oscillators (Hertz ones at ``impact_speed``)."""
    modes = []
    S = len(species)

    def add(label, law, kn, kt, cn, ct, m, e):
        if law == HERTZ_MINDLIN:
            modes.extend(_hertz_modes(label, kn, kt, cn, ct, m, e, impact_speed))
        else:
            modes.extend(_linear_modes(label, kn, kt, cn, ct, m, e))

    t = tables
    for a in range(S):
        for b in range(a, S):
            add(f"{species[a].name}-{species[b].name}", t.law[a, b], t.kn[a, b], t.kt[a, b], t.cn[a, b], t.ct[a, b],
                t.effective_mass[a, b], t.restitution[a, b])
        if walls:
            add(f"{species[a].name}-wall", t.wall_law[a], t.wall_kn[a], t.wall_kt[a], t.wall_cn[a], t.wall_ct[a],
                t.wall_effective_mass[a], t.wall_restitution[a])
    return modes


def contact_duration(mode: ContactMode) -> float:
    """Duration of a head-on collision [s]: the clipped linear contact's, or a Hertz
    contact's at its impact speed."""
    if isinstance(mode, HertzMode):
        return mode.duration
    return clipped_collision(mode.damping)[1] / mode.omega


def discrete_restitution(mode: ContactMode, dt: float, phases: int = 32):
    """(mean, lowest, highest) restitution the kick–drift–kick scheme gives for a
    head-on contact of ``mode``, over where in a step the contact begins."""
    if isinstance(mode, HertzMode):
        k, c, m, v0 = mode.hertz_stiffness, mode.hertz_damping, mode.effective_mass, mode.speed

        def deceleration(delta, v):
            return (k * delta**1.5 + c * delta**0.25 * v) / m
    else:
        w, z, v0 = mode.omega, mode.damping, 1.0

        def deceleration(delta, v):
            return w * w * delta + 2.0 * z * w * v
    values = []
    for ph in range(phases):
        delta = (ph + 0.5) / phases * v0 * dt     # first position inside the contact
        v = v0                                     # approach speed (δ' > 0), half-step
        for _ in range(100000):
            v -= dt * max(deceleration(delta, v), 0.0)
            delta += dt * v
            if delta <= 0.0:
                break
        values.append(-v / v0)
    return sum(values) / phases, min(values), max(values)


def check_time_step(species: list[Species], tables: ContactTables, dt: float, walls: bool = True,
                    impact_speed: float = 0.0, speed_source: str = ""):
    """Raise :class:`TimeStepError` if ``dt`` is unstable; warn if contacts are underresolved.

    Hertz contacts are checked at ``impact_speed`` [m/s], the largest the run can
    produce (``speed_source`` says where it comes from), since the faster the impact
    the stiffer and shorter the contact.  Returns the list of contact modes with their
    limits (for reports)."""
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise TimeStepError(f"time step = {dt!r} is invalid; allowed: a finite number > 0 (seconds)")
    modes = contact_modes(species, tables, walls, impact_speed)
    at = ""
    if any(isinstance(m, HertzMode) for m in modes):
        at = f" (Hertz contacts taken at an impact speed of {impact_speed:.3g} m/s, {speed_source})"
    for m in modes:
        if not 0.0 < m.critical_step < math.inf:
            raise TimeStepError(
                f"the {m.label} contact has no finite period (stiffness {m.stiffness:.3g} N/m, effective mass "
                f"{m.effective_mass:.3g} kg){at}; allowed: stiffnesses and masses whose ratio is a finite number > 0",
                "species")
    worst = min(modes, key=lambda m: m.critical_step)
    if dt >= worst.critical_step:
        raise TimeStepError(
            f"time step {dt:.3g} s is at or beyond the stability limit of the {worst.label} contact "
            f"(omega*dt = {worst.omega * dt:.3g}, limit {worst.omega * worst.critical_step:.3g}){at}; "
            f"largest allowed step: {worst.critical_step:.3g} s")
    for m in modes:
        if not m.label.endswith("normal"):
            continue
        steps = contact_duration(m) / dt
        if steps < MIN_STEPS_PER_CONTACT:
            mean, low, high = discrete_restitution(m, dt)
            warnings.warn(
                f"only {steps:.1f} steps per {m.label.removesuffix(' normal')} contact "
                f"(at least {MIN_STEPS_PER_CONTACT:g} recommended){at}: the restitution of a collision "
                f"will be between {low:.3f} and {high:.3f} ({100 * (low / m.restitution - 1):+.0f} % to "
                f"{100 * (high / m.restitution - 1):+.0f} %, mean {mean:.3f}) instead of {m.restitution:.3f}",
                ContactResolutionWarning, stacklevel=3)
    return modes


def impact_speed_estimate(particle_speed: float, wall_speed: float, extent: float, gravity: float) -> float:
    """The fastest impact a run can produce [m/s], estimated from its start: a body at
    its initial speed falls the run's whole extent (√(2 g L)) and meets another doing
    the same the other way, or a wall moving at its fastest.  (A drum lifts a body by
    at most its own height, so this holds for the drum; a fluid, a fast wall or a
    spring released from a deep overlap can exceed it: give the speed then.)"""
    body = particle_speed + math.sqrt(2.0 * abs(gravity) * extent)
    return max(2.0 * body, body + wall_speed)


# ------------------------------------------------------------------ fluid forces
#
# The fluid force is evaluated every ``interval`` steps from the particle's velocity
# and held in between (a zeroth-order hold).  With the kick–drift steps the velocity
# after a hold of h = interval·Δt is
#
#     v' − u_f = (v − u_f)(1 − h/τ)
#
# for a linear drag F = m (u_f − v)/τ, so the slip is damped while |1 − h/τ| < 1, i.e.
#
#     h < 2τ                                        (the stability limit)
#
# and decays by 1 − h/τ per interval instead of exp(−h/τ) (the accuracy).  The same
# holds for the spin under the damping torque with τ_R = I/(8π μ r³ h_R).  For a
# nonlinear law τ is that of its linearisation, τ = m / (∂F/∂v): Stokes drag
# 3π μ d gives τ_S = ρ_p d²/(18 μ); Schiller–Naumann multiplies ∂F/∂v by
# d(f·Re)/dRe = 1 + 0.15·1.687 Re^0.687 (0.44 Re/12 above Re = 1000), so the
# response is faster at the Reynolds number of the case's fastest slip.  Buoyancy is a
# constant force (no limit); the fluid's added mass is not modelled.  The Magnus lift
# turns the slip rather than damping it and is left out of the limit.

#: fewer holds than this per response time get a warning on the accuracy
MIN_INTERVALS_PER_RESPONSE = 10.0


class FluidTimeStepError(TimeStepError):
    """The coupling is unstable; ``key``: time.step, fluid.interval or fluid (what to change)."""


class CouplingAccuracyWarning(UserWarning):
    pass


@dataclass(frozen=True)
class FluidMode:
    label: str                  # "drag on N3", "damping torque on N3"
    response_time: float        # τ of the linearised law at the case's slip [s]
    reynolds: float             # the Reynolds number it was taken at

    @property
    def critical_hold(self) -> float:
        """The longest hold interval·Δt that is still stable (exclusive) [s]."""
        return 2.0 * self.response_time


def drag_slope(law: str, reynolds: float) -> float:
    """d(f·Re)/dRe of the drag law: ∂F/∂v over its Stokes value."""
    if law == "stokes":
        return 1.0
    if reynolds <= 1000.0:
        return 1.0 + 0.15 * 1.687 * reynolds**0.687
    return 0.44 * reynolds / 12.0


def torque_slope(law: str, reynolds: float) -> float:
    """d(h·Re_R)/dRe_R of the torque law: ∂T/∂Ω over its Stokes value."""
    if law == "stokes" or reynolds <= 32.0:
        return 1.0
    return (19.35 * math.sqrt(reynolds) + 128.4) / (64.0 * math.pi)


def settling_speed(s: Species, density: float, viscosity: float, law: str, gravity: float,
                   buoyancy: bool) -> float:
    """Terminal speed of ``s`` falling in the fluid under ``gravity`` [m/s] (bisection
    on m g' = 3π μ d f(Re) v)."""
    from .fluid_forces import schiller_naumann_drag_factor
    g = gravity * (1.0 - density / s.density if buoyancy else 1.0)
    weight = abs(g) * s.density * math.pi * s.diameter**3 / 6.0
    if weight == 0.0:
        return 0.0

    def drag(v):
        f = 1.0 if law == "stokes" else schiller_naumann_drag_factor(density * s.diameter * v / viscosity)
        return 3.0 * math.pi * viscosity * s.diameter * f * v

    lo, hi = 0.0, weight / (3.0 * math.pi * viscosity * s.diameter)     # the Stokes speed is the fastest
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if drag(mid) < weight else (lo, mid)
    return hi


def fluid_modes(species: list[Species], density: float, viscosity: float, drag: str, torque: str,
                slip: float, spin: float) -> list[FluidMode]:
    """The response times of drag (and damping torque, unless ``torque`` is "none") of
    every species at the slip speed ``slip`` [m/s] and relative spin ``spin`` [rad/s]
    (plus the spin a slip can give it, slip/r) that the case can reach."""
    modes = []
    for s in species:
        d = s.diameter
        re = density * d * slip / viscosity
        tau = s.density * d * d / (18.0 * viscosity)
        modes.append(FluidMode(f"drag on {s.name}", tau / drag_slope(drag, re), re))
        if torque != "none":
            re_r = density * d * d * (spin + slip / s.radius) / viscosity
            tau_r = s.density * d * d / (60.0 * viscosity)
            modes.append(FluidMode(f"damping torque on {s.name}", tau_r / torque_slope(torque, re_r), re_r))
    return modes


def check_fluid_time_step(modes: list[FluidMode], dt: float, interval: int) -> FluidMode:
    """Raise :class:`FluidTimeStepError` if holding the fluid force over ``interval``
    steps of ``dt`` is unstable for any mode; warn where fewer than
    :data:`MIN_INTERVALS_PER_RESPONSE` holds fit in a response time.  Returns the
    fastest mode."""
    worst = min(modes, key=lambda m: m.response_time)
    if not 0.0 < worst.response_time < math.inf:
        raise FluidTimeStepError(f"the {worst.label} has no finite response time ({worst.response_time:.3g} s at "
                                 f"Re = {worst.reynolds:.3g}); allowed: a fluid and species for which it is a finite "
                                 f"number > 0", "fluid")
    hold = interval * dt
    where = f"the {worst.label} (response time {worst.response_time:.3g} s at Re = {worst.reynolds:.3g})"
    if dt >= worst.critical_hold:
        raise FluidTimeStepError(
            f"time step {dt:.3g} s is at or beyond the stability limit of {where}: the fluid force held over a "
            f"step must be shorter than twice the response time; largest allowed step: {worst.critical_hold:.3g} s")
    if hold >= worst.critical_hold:
        largest = math.ceil(worst.critical_hold / dt) - 1
        raise FluidTimeStepError(
            f"{interval} steps of {dt:.3g} s ({hold:.3g} s) are at or beyond the stability limit of {where}: "
            f"the fluid force must be held for less than twice the response time; largest allowed interval: "
            f"{largest} steps", "fluid.interval")
    if hold * MIN_INTERVALS_PER_RESPONSE > worst.response_time:
        warnings.warn(_accuracy_note(worst, hold), CouplingAccuracyWarning, stacklevel=3)
    return worst


def _accuracy_note(mode: FluidMode, hold: float) -> str:
    ratio = hold / mode.response_time
    head = (f"the fluid force is held for {hold:.3g} s, {ratio:.2f} of the response time of the {mode.label} "
            f"({mode.response_time:.3g} s; at most {1 / MIN_INTERVALS_PER_RESPONSE:g} recommended)")
    if ratio >= 1.0:
        return (f"{head}: its slip overshoots, changing sign every hold and shrinking by {abs(1 - ratio):.2f} "
                f"per hold instead of {math.exp(-ratio):.2f}")
    effective = -hold / math.log(1.0 - ratio)
    return (f"{head}: the slip relaxes with a response time of {effective:.3g} s instead of "
            f"{mode.response_time:.3g} s ({100 * (effective / mode.response_time - 1):+.0f} %)")
