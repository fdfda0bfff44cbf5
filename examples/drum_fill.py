"""Fill a small turning drum with nylon spheres and measure the slope of the bed.

The drum (40 mm across, 24 mm long, axis horizontal along x) is filled with 1,200
spheres of 2 mm by the lattice fill that the case files use (``fill_drum``); it turns at
π rad/s from the start, and the spheres settle and are carried up its rising side.  At
this Froude number, Fr = ω² R / g ≈ 0.02, the bed rolls: a flat surface at the dynamic
angle of repose, which ``coupling.angle_of_repose`` measures on position samples taken
after the first quarter turn, as ``bfcdem analyse`` does for a case.  The spheres are
soft (k_n = 2 kN/m) so that a step of 10 µs resolves a contact in 10 steps.

Run it as ``python examples/drum_fill.py``; it prints the spheres inside the drum, the
mean bed angle and its spread over the frames (about 25 s on one core).
"""
import math

import numpy as np

from coupling import Drum, Samples, Simulation, Species, angle_of_repose, drum_geometry, fill_drum

NYLON = Species("nylon", diameter=2.0e-3, density=1140.0, restitution=0.77, friction=0.4,
                normal_stiffness=2.0e3)
DRUM = Drum(diameter=0.040, length=0.024, angular_velocity=math.pi)
COUNT = 1200
GRAVITY = (0.0, 0.0, -9.81)
TIME_STEP = 1.0e-5              # about 10 steps per contact (it lasts 0.1 ms)
DURATION = 1.5                  # three quarters of a revolution
#: the bed has settled and rolls steadily from here on (a quarter of a revolution)
STEADY = 0.5
SAMPLE_EVERY = 0.05


def main() -> dict:
    """Fill, run and analyse; returns the count inside the drum and the bed angles [deg]."""
    sim = Simulation([NYLON], walls=[DRUM], dt=TIME_STEP, gravity=GRAVITY)
    sim.add_state(fill_drum(DRUM, [NYLON], [COUNT], seed=1))
    frames = []
    sim.every(round(SAMPLE_EVERY / TIME_STEP),
              lambda s: frames.append((s.time, s.state())) if s.time >= STEADY - 1e-9 else None)
    sim.run(duration=DURATION)
    first = frames[0][1]
    samples = Samples(time=np.array([t for t, _ in frames]), ids=first["ids"], species=first["species"],
                      radius=first["radius"], position=np.stack([st["position"] for _, st in frames]),
                      velocity=np.stack([st["velocity"] for _, st in frames]), species_names=[NYLON.name],
                      drum=drum_geometry(DRUM), gravity=np.array(GRAVITY), interval=SAMPLE_EVERY)
    _, angles = angle_of_repose(samples)
    final = sim.state()
    x, r = final["position"], final["radius"]
    # how far each sphere reaches into the side wall or an end wall (< 0: clear of it)
    into_wall = np.maximum(np.hypot(x[:, 1], x[:, 2]) + r - 0.5 * DRUM.diameter,
                           np.abs(x[:, 0]) + r - 0.5 * DRUM.length)
    return {"particles": sim.n_particles, "inside": int(DRUM.contains(x, np.zeros(len(r))).sum()),
            "deepest wall overlap": float(into_wall.max() / NYLON.diameter), "angles": angles,
            "mean angle": float(np.nanmean(angles)), "angle spread": float(np.nanstd(angles))}


if __name__ == "__main__":
    result = main()
    print(f"{result['inside']} of {result['particles']} particles inside the drum (the deepest reaches "
          f"{result['deepest wall overlap']:.2%} of a diameter into a wall); bed angle "
          f"{result['mean angle']:.1f} deg (spread {result['angle spread']:.1f} deg over "
          f"{len(result['angles'])} frames)")
