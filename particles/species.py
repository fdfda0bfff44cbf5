"""Particle species and the per-pair contact coefficients derived from them.

A :class:`Species` is one kind of sphere (diameter, density, restitution, friction,
stiffness).  :func:`contact_tables` turns a list of species into the dense
species-pair tables the numba kernels read: stiffness, damping, friction.

Choices where the paper is silent (SPEC §7):

* Damping from restitution (the paper's Saeki et al. relation is the standard one of
  the linear spring–dashpot): c_n = 2 ζ √(m* k_n), m* = m_i m_j / (m_i + m_j) (m for a
  wall).  The normal force is clipped at zero (no attraction near separation), and ζ
  is the root of that model's closed form, so a collision restores exactly e (see
  :func:`damping_ratio`; the textbook ζ = −ln e / √(π² + ln² e) would overshoot e).
* Tangential stiffness k_t = 2/7 k_n by default: for homogeneous spheres this makes
  the tangential oscillation of a contact as fast as the normal one, so the time step
  set by the normal contact also resolves the tangential one.
* Tangential damping c_t = c_n (as LIGGGHTS's ``hooke/stiffness``).
* Mixed pairs: k_n and k_t by the harmonic mean (equal species give their own value),
  ln e by the arithmetic mean (so e by the geometric mean), μ and μ_r by the arithmetic
  mean.
* Rolling resistance μ_r (not in the paper, off by default): a constant torque
  μ_r R* F_n against the relative rolling (see :func:`particles.contact.rolling_torque`).

With the Hertz–Mindlin law (``particles.laws``) a species gives Young's modulus E and
Poisson's ratio ν instead of stiffnesses; a pair's 1/E* = (1 − ν_a²)/E_a + (1 − ν_b²)/E_b,
1/G* = 2(2 − ν_a)(1 + ν_a)/E_a + 2(2 − ν_b)(1 + ν_b)/E_b, R* = r_a r_b/(r_a + r_b) (r for a
wall, which takes its E and ν from the ``WallMaterial``), and the damping is solved
from e as the law's notes say.  A species may carry both sets, for runs of either law.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .bundles import HertzMindlinOnly, LawTable, LinearOnly, PerPairLaws
from .laws import DEFAULT_LAW, HERTZ_MINDLIN, LINEAR, check_elastic_constants, contact_laws, hertz_damping, law_named

#: the masses a species may have [kg] (far beyond any grain; pairs of them still multiply finitely)
MASS_RANGE = (1e-150, 1e150)
#: the smallest restitution the clipped contact's damping ratio is solved for
MIN_RESTITUTION = 1e-6
#: k_t / k_n when a species does not set ``tangential_stiffness``.
DEFAULT_TANGENTIAL_RATIO = 2.0 / 7.0


def _check(name: str, field_name: str, value, ok: bool, allowed: str):
    if not ok:
        raise ValueError(f"species {name!r}: {field_name} = {value!r} is invalid; allowed: {allowed}")


def _positive_finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


@dataclass(frozen=True)
class Species:
    """One kind of sphere.

    diameter d [m], density ρ_p [kg/m³], restitution e (0, 1], friction μ ≥ 0,
    normal stiffness k_n [N/m], tangential stiffness k_t [N/m] (default 2/7 k_n), for
    the linear law; Young's modulus E [Pa] and Poisson's ratio ν for the Hertz–Mindlin
    law (a species gives one set or both).
    ``wall_restitution`` and ``wall_friction`` apply to particle–wall contacts and
    default to the particle–particle values.  ``rolling_friction`` μ_r ≥ 0 (default 0,
    as the paper's model) is the coefficient of rolling resistance, a torque
    μ_r R* F_n; ``wall_rolling_friction`` its particle–wall value (default μ_r).
    """

    name: str
    diameter: float
    density: float
    restitution: float
    friction: float
    normal_stiffness: float | None = None
    tangential_stiffness: float | None = None
    wall_restitution: float | None = None
    wall_friction: float | None = None
    rolling_friction: float = 0.0
    wall_rolling_friction: float | None = None
    youngs_modulus: float | None = None
    poisson_ratio: float | None = None
    extra: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        n = self.name
        _check(n, "diameter", self.diameter, _positive_finite(self.diameter), "a finite number > 0 (metres)")
        _check(n, "density", self.density, _positive_finite(self.density), "a finite number > 0 (kg/m^3)")
        for key in ("restitution", "wall_restitution"):
            v = getattr(self, key)
            if v is None and key != "restitution":
                continue
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and 0.0 < v <= 1.0
            _check(n, key, v, ok, "0 < e <= 1")
            # below that the clipped contact needs a damping ratio beyond 500 (damping_ratio)
            _check(n, key, v, v >= MIN_RESTITUTION, f"e >= {MIN_RESTITUTION:g} (a damping ratio of at most 500)")
        for key in ("friction", "wall_friction", "rolling_friction", "wall_rolling_friction"):
            v = getattr(self, key)
            if v is None and key not in ("friction", "rolling_friction"):
                continue
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0.0
            _check(n, key, v, ok, "a finite number >= 0")
        if self.normal_stiffness is not None:
            _check(n, "normal_stiffness", self.normal_stiffness, _positive_finite(self.normal_stiffness),
                   "a finite number > 0 (N/m)")
        if self.youngs_modulus is not None or self.poisson_ratio is not None:
            check_elastic_constants(f"species {n!r}", self.youngs_modulus, self.poisson_ratio)
        if self.normal_stiffness is None and self.youngs_modulus is None:
            raise ValueError(f"species {n!r}: no stiffness; allowed: normal_stiffness (the linear law) or "
                             "youngs_modulus and poisson_ratio (the hertz-mindlin law), or both")
        if self.tangential_stiffness is not None:
            _check(n, "tangential_stiffness", self.tangential_stiffness,
                   _positive_finite(self.tangential_stiffness), "a finite number > 0 (N/m)")
        # the contact tables multiply masses: their products must stay finite and non-zero
        if not (MASS_RANGE[0] < self.mass < MASS_RANGE[1] and _positive_finite(self.moment_of_inertia)):
            raise ValueError(f"species {n!r}: diameter = {self.diameter!r} m and density = {self.density!r} kg/m^3 "
                             f"give a mass of {self.mass:.3g} kg and a moment of inertia of "
                             f"{self.moment_of_inertia:.3g} kg m^2; allowed: a mass between {MASS_RANGE[0]:g} and "
                             f"{MASS_RANGE[1]:g} kg and a finite moment of inertia > 0")

    @property
    def radius(self) -> float:
        return 0.5 * self.diameter

    @property
    def mass(self) -> float:
        return self.density * math.pi / 6.0 * self.diameter**3

    @property
    def moment_of_inertia(self) -> float:
        """I = (2/5) m r² of a homogeneous sphere."""
        return 0.4 * self.mass * self.radius**2

    @property
    def kt(self) -> float | None:
        if self.tangential_stiffness is not None or self.normal_stiffness is None:
            return self.tangential_stiffness
        return DEFAULT_TANGENTIAL_RATIO * self.normal_stiffness

    @property
    def e_wall(self) -> float:
        return self.wall_restitution if self.wall_restitution is not None else self.restitution

    @property
    def mu_wall(self) -> float:
        return self.wall_friction if self.wall_friction is not None else self.friction

    @property
    def mu_roll_wall(self) -> float:
        return self.wall_rolling_friction if self.wall_rolling_friction is not None else self.rolling_friction


def clipped_collision(damping: float) -> tuple[float, float]:
    """Restitution and duration (in units of 1/ω₀) of the non-cohesive linear contact.

    The normal force max(0, k_n δ + c_n δ̇) of a head-on collision with damping
    ratio ζ = c_n / (2√(m* k_n)) ends when k_n δ + c_n δ̇ reaches 0 on unloading
    (the spheres then separate freely).  Closed form of the damped oscillator
    δ(t) = (v₀/ω_d) e^{−ζω₀t} sin ω_d t, solved for that instant.
    """
    z = float(damping)
    if z < 1.0 - 1e-9:
        wd = math.sqrt(1.0 - z * z)
        theta = math.pi - math.atan2(2.0 * z * wd, 1.0 - 2.0 * z * z)
        t = theta / wd
        e = -math.exp(-z * t) * (math.cos(theta) - z / wd * math.sin(theta))
    elif z > 1.0 + 1e-9:
        g = math.sqrt(z * z - 1.0)
        t = 2.0 * math.log(z + g) / g   # atanh(2ζγ/(2ζ²−1)) / γ, rewritten stably
        e = -math.exp(-z * t) * (math.cosh(g * t) - z / g * math.sinh(g * t))
    else:
        t = 2.0
        e = math.exp(-2.0)
    return e, t


def damping_ratio(restitution: float) -> float:
    """ζ such that the non-cohesive linear contact restores exactly e.

    The textbook ζ = −ln e / √(π² + ln² e) holds when the normal force may turn
    attractive near separation.  bfcdem clips the normal force at zero (dry grains
    do not pull), which with the textbook ζ would give a larger restitution than asked
    (0.781 for e = 0.77, 0.550 for e = 0.5, 0.397 for e = 0.3); the ζ returned here is the root of the
    clipped model's own closed form (:func:`clipped_collision`), so collisions
    reproduce e itself.
    """
    if not 0.0 < restitution <= 1.0:
        raise ValueError(f"restitution = {restitution!r} is invalid; allowed: 0 < e <= 1")
    if restitution == 1.0:
        return 0.0
    from scipy.optimize import brentq
    return brentq(lambda z: clipped_collision(z)[0] - restitution, 0.0, 1e3, xtol=1e-15, rtol=1e-15)


def _harmonic(a: float, b: float) -> float:
    return 2.0 * a * b / (a + b)


@dataclass(frozen=True)
class ContactTables:
    """Dense coefficient tables, float64, C-contiguous: (S, S) per species pair and
    (S,) per species against the walls (the ``wall_`` ones).

    ``law`` holds each kind's law code (``particles.laws``), which says what its
    coefficients are: for the linear law k_n, k_t [N/m] and c_n, c_t [N s/m]; for the
    Hertz–Mindlin law K_n, K_t [N/m^{3/2}] and C_n, C_t [N s/m^{5/4}], the contact's
    stiffness and damping being K √δ and C δ^{1/4} at overlap δ.
    """

    law: np.ndarray
    kn: np.ndarray
    kt: np.ndarray
    cn: np.ndarray
    ct: np.ndarray
    mu: np.ndarray
    mu_roll: np.ndarray
    restitution: np.ndarray
    effective_mass: np.ndarray
    wall_law: np.ndarray
    wall_kn: np.ndarray
    wall_kt: np.ndarray
    wall_cn: np.ndarray
    wall_ct: np.ndarray
    wall_mu: np.ndarray
    wall_mu_roll: np.ndarray
    wall_restitution: np.ndarray
    wall_effective_mass: np.ndarray

    def law_tables(self):
        """(particle–particle, particle–wall) ``LawTable`` bundles for the kernels."""
        return (LawTable(law_kind(self.law), self.law, self.kn, self.kt, self.cn, self.ct, self.mu, self.mu_roll),
                LawTable(law_kind(self.wall_law), self.wall_law, self.wall_kn, self.wall_kt, self.wall_cn,
                         self.wall_ct, self.wall_mu, self.wall_mu_roll))

    def largest_force(self, overlap: float) -> float:
        """The largest elastic normal force of any contact kind at ``overlap`` [N]."""
        kinds = [(self.law, self.kn), (self.wall_law, self.wall_kn)]
        return max(float(np.max(elastic_force(law, k, overlap), initial=0.0)) for law, k in kinds)


def law_kind(codes: np.ndarray):
    """The kind of a table of law codes: one law throughout, or several."""
    used = set(np.unique(codes).tolist())
    if used == {HERTZ_MINDLIN}:
        return HertzMindlinOnly(HERTZ_MINDLIN)
    if used <= {LINEAR}:
        return LinearOnly(LINEAR)
    return PerPairLaws(-1)


def elastic_force(law, stiffness, overlap):
    """The elastic normal force of contacts of law codes ``law`` (arrays alike)."""
    overlap = np.asarray(overlap, dtype=np.float64)
    return np.where(law == HERTZ_MINDLIN, stiffness * overlap**1.5, stiffness * overlap)


def elastic_energy(law, stiffness, overlap):
    """The energy stored in normal springs: ½ k_n δ² (linear), (2/5) K_n δ^{5/2} (Hertz)."""
    overlap = np.asarray(overlap, dtype=np.float64)
    return np.where(law == HERTZ_MINDLIN, 0.4 * stiffness * overlap**2.5, 0.5 * stiffness * overlap**2)


@dataclass(frozen=True)
class Elastic:
    """The effective elastic constants of a contact: E*, G* [Pa] and R* [m]."""

    youngs: float
    shear: float
    radius: float


def _compliances(where: str, youngs_modulus, poisson_ratio) -> tuple[float, float]:
    """((1 − ν²)/E, 2(2 − ν)(1 + ν)/E): one body's shares of 1/E* and 1/G*."""
    if youngs_modulus is None or poisson_ratio is None:
        raise ValueError(f"{where}: youngs_modulus and poisson_ratio are needed by the hertz-mindlin law; allowed: "
                         "both given, or the linear law for its contacts")
    nu = poisson_ratio
    return (1.0 - nu * nu) / youngs_modulus, 2.0 * (2.0 - nu) * (1.0 + nu) / youngs_modulus


def _hertz_mindlin(where: str, elastic: Elastic, mass: float, restitution: float):
    """(K_n, K_t, C_n, C_t) of a Hertz–Mindlin contact (``particles.laws``)."""
    k_n = 4.0 / 3.0 * elastic.youngs * math.sqrt(elastic.radius)
    k_t = 8.0 * elastic.shear * math.sqrt(elastic.radius)
    try:
        c_n = hertz_damping(restitution) * math.sqrt(mass * k_n)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    return k_n, k_t, c_n, c_n * math.sqrt(2.0 * k_t / (3.0 * k_n))


def _linear(where: str, kn: float | None, kt: float | None, mass: float, restitution: float):
    """(k_n, k_t, c_n, c_t) of a linear contact (``species`` module notes)."""
    if kn is None:
        raise ValueError(f"{where}: normal_stiffness is needed by the linear law; allowed: a normal_stiffness, "
                         "or the hertz-mindlin law for its contacts")
    c_n = 2.0 * damping_ratio(restitution) * math.sqrt(mass * kn)
    return kn, kt, c_n, c_n


def _pair_coefficients(sa: Species, sb: Species, law: int, mass: float, restitution: float):
    where = f"species pair {sa.name!r}-{sb.name!r}"
    if law == HERTZ_MINDLIN:
        ya, ga = _compliances(f"species {sa.name!r}", sa.youngs_modulus, sa.poisson_ratio)
        yb, gb = _compliances(f"species {sb.name!r}", sb.youngs_modulus, sb.poisson_ratio)
        elastic = Elastic(1.0 / (ya + yb), 1.0 / (ga + gb), sa.radius * sb.radius / (sa.radius + sb.radius))
        return _hertz_mindlin(where, elastic, mass, restitution)
    for s in (sa, sb):
        if s.normal_stiffness is None:
            raise ValueError(f"{where}: species {s.name!r} has no normal_stiffness, which the linear law needs; "
                             "allowed: a normal_stiffness, or the hertz-mindlin law for the pair")
    return _linear(where, _harmonic(sa.normal_stiffness, sb.normal_stiffness), _harmonic(sa.kt, sb.kt),
                   mass, restitution)


def _wall_coefficients(s: Species, law: int, material):
    if law == HERTZ_MINDLIN:
        if material is None:
            raise ValueError(f"species {s.name!r} against the walls: the hertz-mindlin wall law needs the walls' "
                             "material; allowed: a wall_material with youngs_modulus and poisson_ratio")
        ya, ga = _compliances(f"species {s.name!r}", s.youngs_modulus, s.poisson_ratio)
        yw, gw = _compliances("wall material", material.youngs_modulus, material.poisson_ratio)
        return _hertz_mindlin(f"species {s.name!r} against the walls",
                              Elastic(1.0 / (ya + yw), 1.0 / (ga + gw), s.radius), s.mass, s.e_wall)
    return _linear(f"species {s.name!r} against the walls", s.normal_stiffness, s.kt, s.mass, s.e_wall)


def contact_tables(species: list[Species], laws=DEFAULT_LAW, walls: bool = True) -> ContactTables:
    """Build the per-pair coefficient tables the contact kernels read, for the laws
    ``laws`` (a ``particles.laws.ContactLaws`` or one law's name); without ``walls``
    the wall tables are not derived (a wall law's needs are not checked)."""
    laws = contact_laws(laws)
    if not species:
        raise ValueError("at least one species is needed")
    names = [s.name for s in species]
    if len(set(names)) != len(names):
        raise ValueError(f"species names must be unique; got {names}")
    for a, b, _ in laws.pair_laws:
        for x in (a, b):
            if x not in names:
                raise ValueError(f"pair_laws: species {x!r} is unknown; allowed: {', '.join(names)}")
    S = len(species)
    law = np.empty((S, S), np.int64)
    kn, kt, cn, ct, mu, e, meff, mur = (np.empty((S, S)) for _ in range(8))
    for a, sa in enumerate(species):
        for b, sb in enumerate(species):
            law[a, b] = law_named(laws.pair(sa.name, sb.name)).code
            e[a, b] = math.exp(0.5 * (math.log(sa.restitution) + math.log(sb.restitution)))
            mu[a, b] = 0.5 * (sa.friction + sb.friction)
            mur[a, b] = 0.5 * (sa.rolling_friction + sb.rolling_friction)
            meff[a, b] = sa.mass * sb.mass / (sa.mass + sb.mass)
            kn[a, b], kt[a, b], cn[a, b], ct[a, b] = _pair_coefficients(sa, sb, law[a, b], meff[a, b], e[a, b])
    wall_code = law_named(laws.walls).code
    wlaw = np.full(S, wall_code, np.int64)
    wall = np.zeros((4, S))
    if walls:
        for a, s in enumerate(species):
            wall[:, a] = _wall_coefficients(s, wall_code, laws.wall_material)
    c = np.ascontiguousarray
    return ContactTables(
        law=c(law), kn=c(kn), kt=c(kt), cn=c(cn), ct=c(ct), mu=c(mu), mu_roll=c(mur), restitution=c(e),
        effective_mass=c(meff), wall_law=c(wlaw), wall_kn=c(wall[0]), wall_kt=c(wall[1]), wall_cn=c(wall[2]),
        wall_ct=c(wall[3]), wall_mu=c(np.array([s.mu_wall for s in species])),
        wall_mu_roll=c(np.array([s.mu_roll_wall for s in species])),
        wall_restitution=c(np.array([s.e_wall for s in species])),
        wall_effective_mass=c(np.array([s.mass for s in species])))
