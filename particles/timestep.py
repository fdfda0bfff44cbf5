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

from .species import ContactTables, Species, clipped_collision

MIN_STEPS_PER_CONTACT = 10.0


class TimeStepError(ValueError):
    pass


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


def contact_modes(species: list[Species], tables: ContactTables, walls: bool = True) -> list[ContactMode]:
    modes = []
    S = len(species)
    for a in range(S):
        for b in range(a, S):
            m = tables.effective_mass[a, b]
            label = f"{species[a].name}-{species[b].name}"
            kn, cn = tables.kn[a, b], tables.cn[a, b]
            kt, ct = tables.kt[a, b], tables.ct[a, b]
            modes.append(ContactMode(label + " normal", math.sqrt(kn / m), cn / (2 * math.sqrt(kn * m)),
                                     kn, m, tables.restitution[a, b]))
            mt = 2.0 / 7.0 * m
            modes.append(ContactMode(label + " tangential", math.sqrt(kt / mt), ct / (2 * math.sqrt(kt * mt)),
                                     kt, mt, tables.restitution[a, b]))
        if walls:
            m = tables.wall_effective_mass[a]
            kn, cn = tables.wall_kn[a], tables.wall_cn[a]
            kt, ct = tables.wall_kt[a], tables.wall_ct[a]
            label = f"{species[a].name}-wall"
            modes.append(ContactMode(label + " normal", math.sqrt(kn / m), cn / (2 * math.sqrt(kn * m)),
                                     kn, m, tables.wall_restitution[a]))
            mt = 2.0 / 7.0 * m
            modes.append(ContactMode(label + " tangential", math.sqrt(kt / mt), ct / (2 * math.sqrt(kt * mt)),
                                     kt, mt, tables.wall_restitution[a]))
    return modes


def contact_duration(mode: ContactMode) -> float:
    """Duration of a head-on collision of the clipped linear contact [s]."""
    return clipped_collision(mode.damping)[1] / mode.omega


def discrete_restitution(omega: float, damping: float, dt: float, phases: int = 32):
    """(mean, lowest, highest) restitution the kick–drift–kick scheme gives for a
    head-on linear contact, over where in a step the contact begins."""
    values = []
    for ph in range(phases):
        v0 = 1.0
        delta = (ph + 0.5) / phases * v0 * dt     # first position inside the contact
        v = v0                                     # approach speed (δ' > 0), half-step
        for _ in range(100000):
            f = omega * omega * delta + 2.0 * damping * omega * v
            v -= dt * max(f, 0.0)
            delta += dt * v
            if delta <= 0.0:
                break
        values.append(-v / v0)
    return sum(values) / phases, min(values), max(values)


def check_time_step(species: list[Species], tables: ContactTables, dt: float, walls: bool = True):
    """Raise :class:`TimeStepError` if ``dt`` is unstable; warn if contacts are underresolved.

    Returns the list of contact modes with their limits (for reports)."""
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise TimeStepError(f"time step = {dt!r} is invalid; allowed: a finite number > 0 (seconds)")
    modes = contact_modes(species, tables, walls)
    worst = min(modes, key=lambda m: m.critical_step)
    if dt >= worst.critical_step:
        raise TimeStepError(
            f"time step {dt:.3g} s is at or beyond the stability limit of the {worst.label} contact "
            f"(omega*dt = {worst.omega * dt:.3g}, limit {worst.omega * worst.critical_step:.3g}); "
            f"largest allowed step: {worst.critical_step:.3g} s")
    for m in modes:
        if not m.label.endswith("normal"):
            continue
        steps = contact_duration(m) / dt
        if steps < MIN_STEPS_PER_CONTACT:
            mean, low, high = discrete_restitution(m.omega, m.damping, dt)
            warnings.warn(
                f"only {steps:.1f} steps per {m.label.removesuffix(' normal')} contact "
                f"(at least {MIN_STEPS_PER_CONTACT:g} recommended): the restitution of a collision "
                f"will be between {low:.3f} and {high:.3f} ({100 * (low / m.restitution - 1):+.0f} % to "
                f"{100 * (high / m.restitution - 1):+.0f} %, mean {mean:.3f}) instead of {m.restitution:.3f}",
                ContactResolutionWarning, stacklevel=3)
    return modes
