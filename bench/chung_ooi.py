"""Chung & Ooi's (2011) test 4 over the whole range of incident angles, with both laws.

A sphere (r = 2.5 mm, alumina or aluminium alloy, μ = 0.092, e = 0.98) hits a rigid plane
at 3.9 m/s and angle θ from the normal.  For each angle: the tangential restitution
e_t = v_t'/v_t, the spin after impact ω' and the rebound angle of the contact patch,
tan θ' = (v_t' − r ω')/v_n' (the quantities of their figures), under the Hertz–Mindlin
law and under the linear law with k_t = 2/7 k_n whose k_n gives the Hertz contact's
duration at that normal speed.  Beside them the rigid-body values: sliding throughout
above tan θ > 7/2 μ (1 + e), e_t = 1 − μ (1 + e)/tan θ; rolling off below, e_t = 5/7.

    python bench/chung_ooi.py

Writes bench/results/chung_ooi_test4.csv and prints the table of docs/hertz_mindlin.md.
"""
from __future__ import annotations

import csv
import math
import os
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")


from particles.dem import DEM
from particles.laws import ContactLaws, WallMaterial
from particles.species import Species
from particles.state import ParticleState
from particles.walls import Plane

RESULTS = Path(__file__).resolve().parent / "results"
MATERIALS = {"alumina": (3.8e11, 0.23, 4000.0), "aluminium alloy": (7.0e10, 0.33, 2700.0)}
RADIUS, SPEED, FRICTION, RESTITUTION = 0.0025, 3.9, 0.092, 0.98
#: the plane: 1000 times stiffer than the sphere, as rigid
RIGID = 1000.0
ANGLES = (1, 2, 5, 10, 15, 20, 25, 30, 35, 40, 45, 50, 60, 70, 80, 85)
STEPS_PER_CONTACT = 2000


def hertz_duration(mass, E, nu, speed):
    e_star = 1.0 / ((1 - nu * nu) / E + (1 - nu * nu) / (RIGID * E))
    return 2.868 * (mass * mass / (RADIUS * e_star * e_star * speed)) ** 0.2


def impact(material: str, law: str, angle: float) -> tuple[float, float, float]:
    """(e_t, ω' [rad/s], rebound angle [degrees]) of one impact."""
    E, nu, rho = MATERIALS[material]
    vn, vt = SPEED * math.cos(math.radians(angle)), SPEED * math.sin(math.radians(angle))
    mass = rho * math.pi / 6.0 * (2 * RADIUS) ** 3
    duration = hertz_duration(mass, E, nu, vn)
    if law == "hertz-mindlin":
        s = Species("s", 2 * RADIUS, rho, RESTITUTION, FRICTION, youngs_modulus=E, poisson_ratio=nu)
        laws = ContactLaws(law, wall_material=WallMaterial(RIGID * E, nu))
    else:
        s = Species("s", 2 * RADIUS, rho, RESTITUTION, FRICTION, mass * (math.pi / duration) ** 2)
        laws = law
    dt = duration / STEPS_PER_CONTACT
    st = ParticleState.from_species([s], [0], [[0, 0, RADIUS + 0.37 * dt * vn]], velocity=[[vt, 0, -vn]])
    dem = DEM([s], st, walls=[Plane((0, 0, 0), (0, 0, 1))], dt=dt, gravity=(0, 0, 0), law=laws)
    dem.step(int(1.5 * STEPS_PER_CONTACT))
    v, w = dem.synchronized_velocities()
    e_t = v[0, 0] / vt
    rebound = math.degrees(math.atan2(v[0, 0] - RADIUS * w[0, 1], v[0, 2]))
    return e_t, float(w[0, 1]), rebound


def rigid_body(angle: float) -> float:
    t = math.tan(math.radians(angle))
    if t > 3.5 * FRICTION * (1 + RESTITUTION):
        return 1.0 - FRICTION * (1 + RESTITUTION) / t
    return 5.0 / 7.0


def main():
    rows = []
    for material in MATERIALS:
        for angle in ANGLES:
            row = dict(material=material, angle=angle, rigid_body_e_t=round(rigid_body(angle), 4))
            for law in ("hertz-mindlin", "linear"):
                e_t, spin, rebound = impact(material, law, angle)
                key = "hm" if law == "hertz-mindlin" else "linear"
                row.update({f"{key}_e_t": round(e_t, 4), f"{key}_spin": round(spin, 2),
                            f"{key}_rebound_deg": round(rebound, 2)})
            rows.append(row)
    RESULTS.mkdir(exist_ok=True)
    out = RESULTS / "chung_ooi_test4.csv"
    with open(out, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print("| material | θ (°) | e_t Hertz–Mindlin | e_t linear | e_t rigid body | ω' HM (rad/s) | ω' linear "
          "| rebound HM (°) | rebound linear (°) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['material']} | {r['angle']} | {r['hm_e_t']:.3f} | {r['linear_e_t']:.3f} | "
              f"{r['rigid_body_e_t']:.3f} | {r['hm_spin']:.0f} | {r['linear_spin']:.0f} | "
              f"{r['hm_rebound_deg']:.1f} | {r['linear_rebound_deg']:.1f} |")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
