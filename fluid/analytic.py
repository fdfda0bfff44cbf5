"""Analytic flows: fluid velocity u_f(x) and vorticity ω_f = ∇ × u_f in closed form.

Every flow is a small frozen object with

* ``velocity(x)`` — u_f at points ``x`` of shape (..., 3), returned with the same shape;
* ``vorticity(x)`` — the analytic ω_f = ∇ × u_f at the same points.

They are exact steady solutions of the incompressible Navier–Stokes equations (the
pressure absorbs the centripetal parts), so they double as test references for the
finite-element solvers in :mod:`fluid.fem`, and any of them can be handed to those
solvers as an inlet profile.  :func:`velocity_at_nodes` evaluates any flow object on
every block of a grid.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["UniformFlow", "SolidBodyRotation", "CouetteFlow", "PoiseuilleFlow",
           "LinearShearFlow", "velocity_at_nodes", "vorticity_at_nodes"]

_RADIUS_SLACK = 1e-9  # relative slack for points on a bounding cylinder


def _points(x) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.shape[-1:] != (3,):
        raise ValueError(f"points must have shape (..., 3); got {x.shape}")
    return x


def _vector(name: str, value, *, unit: bool = False, nonzero: bool = False) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} = {value!r} is invalid; allowed: three finite numbers")
    norm = float(np.linalg.norm(v))
    if (unit or nonzero) and norm == 0.0:
        raise ValueError(f"{name} = {value!r} is invalid; allowed: a non-zero vector")
    v = v / norm if unit else v
    v.setflags(write=False)
    return v


def _scalar(name: str, value, *, positive: bool = False, nonnegative: bool = False) -> float:
    ok = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool) \
        and np.isfinite(value)
    if ok and positive:
        ok = value > 0
    if ok and nonnegative:
        ok = value >= 0
    if not ok:
        allowed = "a finite number" + (" > 0" if positive else " >= 0" if nonnegative else "")
        raise ValueError(f"{name} = {value!r} is invalid; allowed: {allowed}")
    return float(value)


def _axial_split(x: np.ndarray, origin: np.ndarray, axis: np.ndarray):
    """Offset from the axis, x⊥ = (x − o) − ((x − o)·ê) ê, and its length r."""
    rel = x - origin
    perpendicular = rel - (rel @ axis)[..., None] * axis
    return perpendicular, np.linalg.norm(perpendicular, axis=-1)


@dataclass(frozen=True)
class UniformFlow:
    """u_f = U (constant), ω_f = 0."""

    velocity_vector: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "velocity_vector", _vector("velocity_vector", self.velocity_vector))

    def velocity(self, x) -> np.ndarray:
        x = _points(x)
        return np.broadcast_to(self.velocity_vector, x.shape).copy()

    def vorticity(self, x) -> np.ndarray:
        return np.zeros_like(_points(x))


@dataclass(frozen=True)
class SolidBodyRotation:
    """u_f = Ω × (x − o), ω_f = 2Ω: fluid turning rigidly about the axis through o."""

    angular_velocity: np.ndarray
    origin: np.ndarray = (0.0, 0.0, 0.0)

    def __post_init__(self):
        object.__setattr__(self, "angular_velocity", _vector("angular_velocity", self.angular_velocity))
        object.__setattr__(self, "origin", _vector("origin", self.origin))

    def velocity(self, x) -> np.ndarray:
        x = _points(x)
        return np.cross(np.broadcast_to(self.angular_velocity, x.shape), x - self.origin)

    def vorticity(self, x) -> np.ndarray:
        x = _points(x)
        return np.broadcast_to(2.0 * self.angular_velocity, x.shape).copy()


@dataclass(frozen=True, kw_only=True)
class _AboutAnAxis:
    """A flow symmetric about the axis ê (``axis``, made a unit vector) through o
    (``origin``); both keyword-only, after the flow's own fields."""

    axis: np.ndarray = (0.0, 0.0, 1.0)
    origin: np.ndarray = (0.0, 0.0, 0.0)

    def __post_init__(self):
        object.__setattr__(self, "axis", _vector("axis", self.axis, unit=True))
        object.__setattr__(self, "origin", _vector("origin", self.origin))

    def _about_axis(self, x):
        """(x⊥, r) of points x about the axis."""
        return _axial_split(_points(x), self.origin, self.axis)


@dataclass(frozen=True)
class CouetteFlow(_AboutAnAxis):
    """Circular Couette flow between coaxial cylinders.

    Cylinders of radii R₁ (``inner_radius``, may be 0 for no inner cylinder) and
    R₂ (``outer_radius``) turning at Ω₁, Ω₂ [rad/s] about the axis ê through o:

        u_θ(r) = A r + B / r,   A = (Ω₂R₂² − Ω₁R₁²)/(R₂² − R₁²),
                                B = (Ω₁ − Ω₂) R₁²R₂²/(R₂² − R₁²),
        ω_f = 2A ê   (the B/r part is irrotational).

    Points outside R₁ ≤ r ≤ R₂ raise a ValueError.
    """

    inner_radius: float
    outer_radius: float
    inner_angular_velocity: float
    outer_angular_velocity: float

    def __post_init__(self):
        _scalar("inner_radius", self.inner_radius, nonnegative=True)
        _scalar("outer_radius", self.outer_radius, positive=True)
        if not self.outer_radius > self.inner_radius:
            raise ValueError(f"outer_radius = {self.outer_radius!r} is invalid; "
                             f"allowed: > inner_radius = {self.inner_radius!r}")
        _scalar("inner_angular_velocity", self.inner_angular_velocity)
        _scalar("outer_angular_velocity", self.outer_angular_velocity)
        super().__post_init__()

    @property
    def coefficients(self) -> tuple[float, float]:
        """(A, B) of u_θ = A r + B/r."""
        r1, r2 = self.inner_radius, self.outer_radius
        w1, w2 = self.inner_angular_velocity, self.outer_angular_velocity
        a = (w2 * r2**2 - w1 * r1**2) / (r2**2 - r1**2)
        b = (w1 - w2) * r1**2 * r2**2 / (r2**2 - r1**2)
        return a, b

    def _radius_checked(self, x):
        perpendicular, r = self._about_axis(x)
        lo = self.inner_radius * (1.0 - _RADIUS_SLACK)
        hi = self.outer_radius * (1.0 + _RADIUS_SLACK)
        if r.size and (r.min() < lo or r.max() > hi):
            raise ValueError(f"Couette flow is defined for {self.inner_radius} <= r <= "
                             f"{self.outer_radius}; got points at r in [{r.min():.6g}, {r.max():.6g}]")
        return perpendicular, r

    def velocity(self, x) -> np.ndarray:
        perpendicular, r = self._radius_checked(x)
        a, b = self.coefficients
        with np.errstate(divide="ignore", invalid="ignore"):
            angular_rate = a + np.where(r > 0, b / r**2, 0.0)   # u_θ / r
        return angular_rate[..., None] * np.cross(self.axis, perpendicular)

    def vorticity(self, x) -> np.ndarray:
        perpendicular, _ = self._radius_checked(x)
        a, _ = self.coefficients
        return np.broadcast_to(2.0 * a * self.axis, perpendicular.shape).copy()


@dataclass(frozen=True)
class PoiseuilleFlow(_AboutAnAxis):
    """Fully developed laminar flow in a straight pipe of radius R along ê through o.

        u_f = U_max (1 − r²/R²) ê,   U_max = 2 Ū (Ū the mean velocity),
        ω_f = −(2 U_max / R²) x⊥ × ê.

    Points with r > R raise a ValueError.
    """

    radius: float
    mean_velocity: float

    def __post_init__(self):
        _scalar("radius", self.radius, positive=True)
        _scalar("mean_velocity", self.mean_velocity)
        super().__post_init__()

    @property
    def centreline_velocity(self) -> float:
        """U_max = 2 Ū."""
        return 2.0 * self.mean_velocity

    def _radius_checked(self, x):
        perpendicular, r = self._about_axis(x)
        if r.size and r.max() > self.radius * (1.0 + _RADIUS_SLACK):
            raise ValueError(f"Poiseuille flow is defined for r <= {self.radius}; "
                             f"got a point at r = {r.max():.6g}")
        return perpendicular, r

    def velocity(self, x) -> np.ndarray:
        _, r = self._radius_checked(x)
        speed = self.centreline_velocity * np.clip(1.0 - (r / self.radius) ** 2, 0.0, None)
        return speed[..., None] * self.axis

    def vorticity(self, x) -> np.ndarray:
        perpendicular, _ = self._radius_checked(x)
        return -(2.0 * self.centreline_velocity / self.radius**2) * np.cross(perpendicular, self.axis)


@dataclass(frozen=True)
class LinearShearFlow:
    """Simple shear: u_f = γ̇ ((x − o)·ĝ) ê, ω_f = γ̇ ĝ × ê.

    ``flow_direction`` ê and ``gradient_direction`` ĝ must be perpendicular.
    """

    shear_rate: float
    flow_direction: np.ndarray = (1.0, 0.0, 0.0)
    gradient_direction: np.ndarray = (0.0, 1.0, 0.0)
    origin: np.ndarray = (0.0, 0.0, 0.0)

    def __post_init__(self):
        _scalar("shear_rate", self.shear_rate)
        e = _vector("flow_direction", self.flow_direction, unit=True)
        g = _vector("gradient_direction", self.gradient_direction, unit=True)
        if abs(float(e @ g)) > 1e-12:
            raise ValueError(f"gradient_direction = {self.gradient_direction!r} is invalid; "
                             f"allowed: perpendicular to flow_direction = {self.flow_direction!r}")
        object.__setattr__(self, "flow_direction", e)
        object.__setattr__(self, "gradient_direction", g)
        object.__setattr__(self, "origin", _vector("origin", self.origin))

    def velocity(self, x) -> np.ndarray:
        x = _points(x)
        return (self.shear_rate * ((x - self.origin) @ self.gradient_direction))[..., None] \
            * self.flow_direction

    def vorticity(self, x) -> np.ndarray:
        x = _points(x)
        omega = self.shear_rate * np.cross(self.gradient_direction, self.flow_direction)
        return np.broadcast_to(omega, x.shape).copy()


def velocity_at_nodes(flow, grid) -> dict[str, np.ndarray]:
    """u_f of any flow object (``flow.velocity(x)``) at every block's nodes.

    Returns block name -> (ni, nj, nk, 3) float64, C-contiguous.
    """
    return {block.name: np.ascontiguousarray(flow.velocity(block.nodes), dtype=np.float64)
            for block in grid.blocks}


def vorticity_at_nodes(flow, grid) -> dict[str, np.ndarray]:
    """Analytic ω_f of a flow at every block's nodes (block name -> (ni, nj, nk, 3))."""
    return {block.name: np.ascontiguousarray(flow.vorticity(block.nodes), dtype=np.float64)
            for block in grid.blocks}
