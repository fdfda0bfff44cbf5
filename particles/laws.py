"""The contact laws by name, the choice of law per species pair and for walls, and the
Hertz–Mindlin law's damping calibration.

A law is chosen when the engine is built: every species pair and every species against
a wall gets a registry code in the ``LawTable`` the kernels read.  The table's ``kind``
says whether one law acts throughout (``bundles.LinearOnly``, ``HertzMindlinOnly``) or
several (``PerPairLaws``), and the per-contact dispatch (``contact.contact_law``) is
compiled for that kind: a run of one law has that law's kernel alone, without a branch
(a branch per contact on the pair's code cost the linear drum 6 %).  Case validation
reads the same registry, so a case naming a law that is not here is refused with the
list of those that are.

The Hertz–Mindlin law (``"hertz-mindlin"``), for a contact of overlap δ between bodies of
effective radius R*, mass m*, Young's modulus E* and shear modulus G*::

    normal       f_n = K_n δ^{3/2} + C_n δ^{1/4} δ',     K_n = (4/3) E* √R*
    tangential   F_t = −K_t √δ ξ − C_t δ^{1/4} v_t,      K_t = 8 G* √R*  (Mindlin, no slip)

with the tangential spring ξ kept on the current tangent plane and limited by Coulomb's
|F_t| ≤ μ f_n exactly as in the linear law (the same kernel with the stiffnesses and
dampings of the current overlap), and f_n clipped at zero.

*Damping.*  Written with δ = δ₀ x, t = (δ₀/v) τ and δ₀ = (m* v²/K_n)^{2/5}, a head-on
collision at speed v is x'' = −x^{3/2} − c x^{1/4} x' with c = C_n/√(m* K_n): the
speed drops out, so with C_n = c √(m* K_n) the restitution is the same at every
impact speed (the δ^{1/4} form of Tsuji et al. 1992).  :func:`hertz_collision`
integrates that equation once, with the force clipped at zero as in the kernel, and
:func:`hertz_damping` solves it for the c that restores e exactly.  LIGGGHTS's
``hertz`` uses the same form with the linear oscillator's coefficient,
c = √5 (−ln e)/√(ln² e + π²) (:func:`liggghts_damping`), which restores e only while the
force may turn attractive: clipped, it restores 0.781 for 0.77 (``docs/hertz_mindlin.md``).  The tangential
damping has the same ratio to its stiffness as LIGGGHTS's: C_t = C_n √(2 K_t/(3 K_n)).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

LINEAR = 0
HERTZ_MINDLIN = 1


@dataclass(frozen=True)
class ContactLaw:
    name: str
    code: int
    summary: str


LAWS = {
    "linear": ContactLaw(
        "linear", LINEAR,
        "linear spring-dashpot normal force with Coulomb-limited tangential spring (Cundall-Strack); "
        "the paper's law"),
    "hertz-mindlin": ContactLaw(
        "hertz-mindlin", HERTZ_MINDLIN,
        "Hertz normal force and Mindlin's no-slip tangential stiffness from Young's modulus and Poisson's "
        "ratio, damped to restore the restitution at every impact speed, Coulomb-limited"),
}

#: the law of every built-in case (the paper's)
DEFAULT_LAW = "linear"
#: the smallest restitution the Hertz damping is solved for (c ≈ 10.7 there)
HERTZ_MIN_RESTITUTION = 0.01


def law_named(name: str) -> ContactLaw:
    """The law registered as ``name``; a ValueError naming the known ones otherwise."""
    try:
        return LAWS[name]
    except (KeyError, TypeError):
        raise ValueError(f"contact law {name!r} is unknown; allowed: {', '.join(sorted(LAWS))}") from None


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def check_elastic_constants(where: str, youngs_modulus, poisson_ratio):
    """A ValueError naming the bad one unless E > 0 and −1 < ν ≤ 0.5."""
    if not (_finite(youngs_modulus) and youngs_modulus > 0):
        raise ValueError(f"{where}: youngs_modulus = {youngs_modulus!r} is invalid; allowed: a finite number > 0 (Pa)")
    if not (_finite(poisson_ratio) and -1.0 < poisson_ratio <= 0.5):
        raise ValueError(f"{where}: poisson_ratio = {poisson_ratio!r} is invalid; allowed: -1 < nu <= 0.5")


@dataclass(frozen=True)
class WallMaterial:
    """The walls' elastic constants, for a Hertz–Mindlin wall law."""

    youngs_modulus: float
    poisson_ratio: float

    def __post_init__(self):
        check_elastic_constants("wall material", self.youngs_modulus, self.poisson_ratio)


@dataclass(frozen=True)
class ContactLaws:
    """Which law acts where.

    law : every species pair's law unless ``pair_laws`` names the pair
    wall_law : the particle–wall law (default: ``law``)
    pair_laws : ((species a, species b, law), ...) per pair
    wall_material : the walls' E and ν (needed by a Hertz–Mindlin wall law)
    impact_speed : the largest impact speed [m/s] the time-step check assumes for the
        Hertz contact, whose duration depends on it (default: estimated from the run)
    """

    law: str = DEFAULT_LAW
    wall_law: str | None = None
    pair_laws: tuple = ()
    wall_material: WallMaterial | None = None
    impact_speed: float | None = None

    def __post_init__(self):
        law_named(self.law)
        if self.wall_law is not None:
            law_named(self.wall_law)
        for entry in self.pair_laws:
            if not (isinstance(entry, tuple) and len(entry) == 3 and all(isinstance(x, str) for x in entry)):
                raise ValueError(f"pair_laws entry {entry!r} is invalid; allowed: (species, species, law) names")
            law_named(entry[2])
        if self.impact_speed is not None and not (_finite(self.impact_speed) and self.impact_speed > 0):
            raise ValueError(f"impact_speed = {self.impact_speed!r} is invalid; allowed: a finite number > 0 (m/s)")

    @property
    def walls(self) -> str:
        return self.law if self.wall_law is None else self.wall_law

    def pair(self, a: str, b: str) -> str:
        """The law of the species pair (a, b)."""
        for x, y, law in self.pair_laws:
            if {x, y} == {a, b} and (x == y) == (a == b):
                return law
        return self.law


def contact_laws(laws) -> ContactLaws:
    """``laws`` as a :class:`ContactLaws` (a law's name means that law everywhere)."""
    if isinstance(laws, ContactLaws):
        return laws
    return ContactLaws(law=law_named(laws).name)


# ---------------------------------------------------------------- Hertz damping


@dataclass(frozen=True)
class HertzCollision:
    """A head-on Hertz collision in units of δ₀ = (m* v²/K_n)^{2/5} and δ₀/v."""

    restitution: float
    duration: float
    peak_overlap: float


@lru_cache(maxsize=256)
def hertz_collision(damping: float, clipped: bool = True) -> HertzCollision:
    """Integrate x'' = −max(0, x^{3/2} + c x^{1/4} x') from x = 0, x' = 1 until the
    bodies part (the force reaches zero on unloading, or without the clip x returns
    to 0).  Elastic (c = 0): e = 1, duration 3.2181, peak (5/4)^{2/5}."""
    from scipy.integrate import solve_ivp

    c = float(damping)

    def rhs(t, y):
        x = max(y[0], 0.0)
        f = x**1.5 + c * x**0.25 * y[1]
        return [y[1], -(max(f, 0.0) if clipped else f)]

    def unloaded(t, y):            # f / x^{1/4}: crosses zero where the clipped force ends
        return max(y[0], 0.0)**1.25 + c * y[1]

    def parted(t, y):
        return y[0]

    def receding(t, y):
        return y[1]

    for event in (unloaded, parted):
        event.terminal, event.direction = True, -1
    # start a hair inside the contact: the δ^{1/4} damping is not Lipschitz at δ = 0
    # (its effect over the first 1e-9 is below 1e-11)
    t0 = 1e-9
    sol = solve_ivp(rhs, (t0, 1e3), [t0, 1.0], method="DOP853", rtol=1e-12, atol=1e-15,
                    events=[unloaded if clipped else parted, parted, receding])
    peak = float(sol.y_events[2][0][0]) if len(sol.t_events[2]) else float("nan")
    return HertzCollision(-float(sol.y[1, -1]), float(sol.t[-1]), peak)


@lru_cache(maxsize=256)
def hertz_damping(restitution: float) -> float:
    """The c of the Hertz contact's damping C_n = c √(m* K_n) that restores e exactly
    (with the force clipped at zero, as the kernel has it)."""
    if not (_finite(restitution) and HERTZ_MIN_RESTITUTION <= restitution <= 1.0):
        raise ValueError(f"restitution = {restitution!r} is invalid for the hertz-mindlin law; allowed: "
                         f"{HERTZ_MIN_RESTITUTION} <= e <= 1")
    if restitution == 1.0:
        return 0.0
    from scipy.optimize import brentq
    return brentq(lambda c: hertz_collision(c).restitution - restitution, 0.0, 30.0, xtol=1e-13, rtol=1e-13)


def liggghts_damping(restitution: float) -> float:
    """The c that LIGGGHTS's ``hertz`` model uses for e: 2√(5/6) β √(S_n m*) with
    S_n = (3/2) K_n √δ and β = ln e/√(ln² e + π²), i.e. c = √5 (−ln e)/√(ln² e + π²)."""
    log_e = math.log(restitution)
    return math.sqrt(5.0) * -log_e / math.sqrt(log_e * log_e + math.pi * math.pi)
