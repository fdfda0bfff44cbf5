"""The grip calibration of the paper's drum: what the paper leaves open, swept over seeds.

The paper fixes k_n, μ = 0.4 (between particles and between particles and walls), e,
Δt and the geometry (SPEC §4, §6.2).  It leaves open the tangential stiffness k_t and
whether the contacts resist rolling; its k_n stands for a rubber-like material with
E = 1.5 MPa and ν = 0.46, which gives k_t from ν: Mindlin's 2(1−ν)/(2−ν) k_n = 0.70 k_n,
or k_n/(2(1+ν)) = 0.34 k_n as some codes take it, rather than bfcdem's default 2/7 k_n.

The screen runs case-1 for :data:`SCREEN_SECONDS` with :data:`SCREEN_SEEDS` seeds at
every point of :data:`POINTS`.  Points first vary only what the paper leaves open (k_t,
rolling resistance μ_r) at its own wall friction 0.4; a second group also raises the
wall friction, a departure from the paper's stated value that the page names as such.
A point is judged by its regime first (does the bed circulate: the wall layer riding
with the wall, the bed carried up the rising side), and only then by its mixing.
"""
from __future__ import annotations

from dataclasses import dataclass

KT_RATIOS = {"2/7": 2.0 / 7.0, "nu-simple": 1.0 / (2.0 * (1.0 + 0.46)), "mindlin": 2.0 * (1 - 0.46) / (2 - 0.46)}
SCREEN_SECONDS = 10.0
SCREEN_SEEDS = 3
SCREEN_AVERAGE_FROM = 2.0


@dataclass(frozen=True)
class Point:
    """One set of the open contact parameters."""

    kt: str                 # a key of KT_RATIOS
    wall_friction: float    # particle-wall Coulomb coefficient (the paper: 0.4)
    rolling: float          # rolling resistance mu_r, particle-particle and particle-wall

    @property
    def name(self) -> str:
        return f"kt-{self.kt.replace('/', '_')}-muw-{self.wall_friction:g}-mur-{self.rolling:g}"

    @property
    def paper_values_only(self) -> bool:
        """True when only what the paper leaves open differs from it."""
        return self.wall_friction == 0.4

    def changes(self, data: dict) -> dict:
        """The case-data overrides of this point for the case ``data``."""
        out = {}
        for k, sp in enumerate(data["species"]):
            out[f"species.{k}.tangential_stiffness"] = KT_RATIOS[self.kt] * sp["normal_stiffness"]
            out[f"species.{k}.wall_friction"] = self.wall_friction
            out[f"species.{k}.rolling_friction"] = self.rolling
            out[f"species.{k}.wall_rolling_friction"] = self.rolling
        return out


POINTS = tuple(
    [Point(kt, 0.4, mr) for kt in KT_RATIOS for mr in (0.0, 0.05, 0.1)]
    + [Point("mindlin", mw, mr) for mw in (0.6, 0.8) for mr in (0.0, 0.05, 0.1)]
    # a second stage: none of the above rides with the wall, so the grip is pushed on
    # to where rolling resistance stands in for the shape and roughness of real beads
    + [Point("mindlin", mw, mr) for mw, mr in ((0.8, 0.2), (0.8, 0.4), (1.0, 0.1), (1.0, 0.4))])


def screen_changes(data: dict, point: Point) -> dict:
    """A point's overrides, shortened to the screen's length and averaging window."""
    out = point.changes(data)
    out.update({"time.duration": SCREEN_SECONDS, "output.snapshot_interval": None, "output.snapshots": 1,
                "analysis.average_from": SCREEN_AVERAGE_FROM,
                "analysis.snapshot_times": [0.0, SCREEN_AVERAGE_FROM, SCREEN_SECONDS]})
    return out


#: the bed circulates when most of its wall layer rides with the wall (rather than the
#: wall sliding under a still bed): the ensemble-mean riding fraction at least this
CIRCULATING_RIDING_FRACTION = 0.5


def circulates(pooled: dict) -> bool | None:
    """Whether a pooled summary shows the circulating regime (None without the numbers)."""
    riding = pooled.get("regime", {}).get("wall_layer", {}).get("riding_fraction")
    if not riding or riding.get("mean") is None:
        return None
    return riding["mean"] >= CIRCULATING_RIDING_FRACTION


def point_of(name: str) -> Point | None:
    return next((p for p in POINTS if p.name == name), None)


def block_angle(wall_friction: float, froude: float) -> float:
    """The highest angle from the bottom [degrees] at which a turning wall of friction
    ``wall_friction`` holds a particle, or a bed that moves as one block, before it slides
    back: m g sin θ = μ_w m (g cos θ + Ω² R), with ``froude`` = Ω² R / g.  (A sheet of
    particles pressed together along the curved wall presses on it harder and can sit
    higher, so this bounds a block, not a sheet.)"""
    import math
    # sin θ − μ cos θ = √(1 + μ²) sin(θ − atan μ) = μ Fr
    mu = wall_friction
    return math.degrees(math.atan(mu) + math.asin(mu * froude / math.sqrt(1.0 + mu * mu)))
